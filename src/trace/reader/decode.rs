//! Tier 2 of reading: one chunk unpacked and decoded on its own — its channels, its blobs
//! checked against their ids (frames only in a verified read), and every other message
//! kept as bytes for the assembly, which needs the read's state to decode them. Chunks
//! decode in parallel; nothing here depends on another chunk but the header's camera.

use super::layout::{file_chunk, ChunkLoc};
use super::{Blob, ReadError, FRAME_KINDS, FRAME_TOPICS, SEMANTIC_KIND};
use crate::trace::chunks::{self, ChunkError, Records, Unpacker};
use crate::trace::schema::{Header, RunMeta};
use crate::trace::{TOPIC_BLOB, TOPIC_HEADER};
use mcap::records::op;
use std::collections::BTreeMap;

/// A blob message read in place: the bytes borrow the unpacked chunk.
#[derive(serde::Deserialize)]
pub(super) struct BlobView<'a> {
    pub sha256: &'a str,
    pub kind: &'a str,
    #[serde(with = "serde_bytes", borrow)]
    pub bytes: &'a [u8],
}

/// What decoding a chunk on its own needs: the read's options and what it knows so far.
pub(super) struct Decoding {
    pub check_crc: bool,
    pub verify_frames: bool,
    pub keeping: bool,
    /// The header's camera size (for image hashes), once read.
    pub camera: Option<(u32, u32)>,
    pub topics: BTreeMap<u16, String>,
}

/// One chunk's contents, decoded on its own, for the read to take in order.
pub(super) enum Item {
    Channel(u16, String),
    /// A message whose handling needs the read's state (all but blobs).
    Message {
        channel_id: u16,
        sequence: u32,
        data: Vec<u8>,
    },
    /// A blob, checked already.
    Blob {
        channel_id: u16,
        sequence: u32,
        checked: Result<Checked, ReadError>,
    },
    /// A record that does not parse (reading goes on: the read keeps the first).
    Fail(ReadError),
    /// The chunk cannot be unpacked: reading stops here.
    Damage(ChunkError),
}

/// A blob that passed its checks: its id, what is kept of it, its image hash (an RGB frame
/// in a verified read).
pub(super) struct Checked {
    pub id: String,
    pub blob: Blob,
    pub image: Option<String>,
}

/// A blob's checks: answers (and every frame in a verified read) must hash to their id.
pub(super) fn check_blob(b: &BlobView<'_>, ctx: &Decoding) -> Result<Checked, ReadError> {
    let frame = FRAME_KINDS.contains(&b.kind);
    if (!frame || ctx.verify_frames) && crate::math::sha256_hex(b.bytes) != b.sha256 {
        return Err(ReadError::BlobHash { id: b.sha256.to_string() });
    }
    let image = match ctx.camera {
        Some((w, h)) if ctx.verify_frames && b.kind == "rgb_u8" => Some(hex::encode(crate::oracle::frame::image_sha256(w, h, b.bytes))),
        _ => None,
    };
    let keep = !frame || (ctx.keeping && b.kind != SEMANTIC_KIND);
    Ok(Checked {
        id: b.sha256.to_string(),
        blob: Blob { kind: b.kind.to_string(), len: b.bytes.len(), bytes: keep.then(|| b.bytes.to_vec()) },
        image,
    })
}

/// Unpacks one chunk and decodes what can be decoded on its own: channels, blobs (checked),
/// and every other message as its bytes.
pub(super) fn decode_chunk<M: RunMeta>(buf: &[u8], loc: &ChunkLoc, ctx: &Decoding, scratch: &mut Vec<u8>, z: &mut Unpacker) -> Vec<Item> {
    if let Err(e) = file_chunk(buf, loc).and_then(|c| c.unpack(scratch, z, ctx.check_crc)) {
        return vec![Item::Damage(e)];
    }
    // The channels known so far and those this chunk defines; the camera for image hashes
    // from the read so far or from this chunk's header (the first chunk holds it).
    let mut topics = ctx.topics.clone();
    for rec in Records::inner(scratch).map_while(Result::ok).filter(|r| r.op == op::CHANNEL) {
        if let Ok((id, topic)) = chunks::channel(rec) {
            topics.entry(id).or_insert(topic);
        }
    }
    let camera = ctx.camera.or_else(|| {
        let m = Records::inner(scratch)
            .map_while(Result::ok)
            .filter(|r| r.op == op::MESSAGE)
            .filter_map(|r| chunks::message(r).ok())
            .find(|m| topics.get(&m.channel_id).is_some_and(|t| t == TOPIC_HEADER))?;
        let h = rmp_serde::from_slice::<Header<M>>(m.data).ok()?;
        Some(M::camera_size(&h.config))
    });
    let ctx = &Decoding { camera, topics: BTreeMap::new(), ..*ctx };
    let mut items = Vec::new();
    for rec in Records::inner(scratch) {
        let rec = match rec {
            Ok(rec) => rec,
            Err(e) => {
                items.push(Item::Fail(ReadError::InsideChunk { at: loc.offset, source: e }));
                break;
            }
        };
        match rec.op {
            op::CHANNEL => match chunks::channel(rec) {
                Ok((id, topic)) => items.push(Item::Channel(id, topic)),
                Err(e) => items.push(Item::Fail(e.into())),
            },
            op::MESSAGE => match chunks::message(rec) {
                Ok(m) => {
                    let blob_topic = topics.get(&m.channel_id).is_some_and(|t| t == TOPIC_BLOB || FRAME_TOPICS.contains(&t.as_str()));
                    // A blob that does not decode is left to the read, which reports it.
                    match blob_topic.then(|| rmp_serde::from_slice::<BlobView>(m.data).ok()).flatten() {
                        Some(b) => items.push(Item::Blob { channel_id: m.channel_id, sequence: m.sequence, checked: check_blob(&b, ctx) }),
                        None => items.push(Item::Message { channel_id: m.channel_id, sequence: m.sequence, data: m.data.to_vec() }),
                    }
                }
                Err(e) => items.push(Item::Fail(e.into())),
            },
            _ => {}
        }
    }
    items
}
