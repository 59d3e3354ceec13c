//! Reading a trace back. A truncated file yields every message of its complete chunks and
//! is reported as partial; a corrupted chunk fails its CRC and is reported as such.
//!
//! What is checked, and when:
//! - every byte of the file: the data section's CRC (one pass over the compressed file);
//!   when it does not match, every unpacked chunk's CRC too, and the file is read up to
//!   the damage and reported as damaged;
//! - every answer blob (VLM replies, detections, masks, …) is hashed against its id at
//!   read: a replay serves exactly what was recorded;
//! - sensor frames ([`FRAME_KINDS`]) are hashed only by a verified read
//!   ([`ReadOptions::verified`], which `histnav inspect` uses). A replay relies on the
//!   CRCs for them, and the per-step state hash chain commits to everything a frame
//!   changed in the maps, so a frame that replays differently diverges by name.
//!
//! Memory stays bounded whatever the episode's length. Frames are most of an episode's
//! bytes (1.5 GB unpacked for 500 steps at 640×480). In a version-2 trace they lie in
//! chunks of their own, which a replay read does not unpack: [`FrameCursor`] unpacks the
//! chunk that holds a frame when a replay asks for it (found by the frame's first-use
//! step, its log time). A version-1 trace mixes frames with the rest; its frames are kept
//! while all of them fit [`ReadOptions::frame_budget`] (semantic frames never: no replay
//! reads them), and streamed otherwise.
//!
//! The chunks a read unpacks are unpacked and their blobs checked in parallel (the first,
//! which holds the header, alone), then taken in file order: the result is the sequential
//! one whatever the thread count.

use crate::core::agent::StepRecord;
use crate::trace::chunks::{self, Chunk, RawRecord, Records, Unpacker};
use crate::trace::schema::*;
use crate::trace::*;
use mcap::records::op;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::sync::Arc;

/// Blob kinds that hold sensor frames.
pub const FRAME_KINDS: [&str; 3] = ["rgb_u8", "depth_f32le", SEMANTIC_KIND];

/// The topics frames are written to (version 2).
const FRAME_TOPICS: [&str; 3] = [TOPIC_FRAME_RGB, TOPIC_FRAME_DEPTH, TOPIC_FRAME_SEMANTIC];

/// Semantic frames are never kept: only simulated oracles read them, and a replay answers
/// from the trace (a recovered copy streams them back).
const SEMANTIC_KIND: &str = "semantic_u32le";

/// Frames of a version-1 trace are kept in memory while all its chunks unpack to at most
/// this many bytes (a 500-step episode at 160×120 does, with room); beyond, they stream.
pub const FRAME_BUDGET_BYTES: usize = 128 << 20;

/// How a trace is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadOptions {
    /// Hash every frame against its id too (and unpack every chunk to do it).
    pub verify_frames: bool,
    /// Frames of a version-1 trace are kept when its chunks unpack to at most this.
    pub frame_budget: usize,
}

impl Default for ReadOptions {
    /// What a replay needs: answers verified, frames left in the file.
    fn default() -> Self {
        ReadOptions { verify_frames: false, frame_budget: FRAME_BUDGET_BYTES }
    }
}

impl ReadOptions {
    /// Every blob hashed against its id, every chunk unpacked (`histnav inspect`).
    pub fn verified() -> Self {
        ReadOptions { verify_frames: true, ..Self::default() }
    }
}

/// A blob read (verified, for answers): its kind and size, and its bytes unless it is a
/// frame left in the file.
#[derive(Debug, Clone)]
pub struct Blob {
    pub kind: String,
    pub len: usize,
    bytes: Option<Vec<u8>>,
}

/// The trace file's bytes (compressed, as on disk), shared by the trace and its cursors.
#[derive(Clone)]
pub struct FileBytes(Arc<Vec<u8>>);

impl std::fmt::Debug for FileBytes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "FileBytes({} bytes)", self.0.len())
    }
}

/// A blob message read in place: the bytes borrow the unpacked chunk.
#[derive(serde::Deserialize)]
struct BlobView<'a> {
    sha256: &'a str,
    kind: &'a str,
    #[serde(with = "serde_bytes", borrow)]
    bytes: &'a [u8],
}

/// Where a chunk lies in the file, the log times it spans, and (from the message-index
/// records after it) which channels it holds.
#[derive(Debug, Clone)]
struct ChunkLoc {
    offset: usize,
    start_time: u64,
    end_time: u64,
    /// Its size unpacked (from its header).
    unpacked: u64,
    /// Empty when the file holds no index for it (then it may hold anything).
    channels: Vec<u16>,
}

#[derive(Debug, Clone)]
pub struct Trace {
    pub path: String,
    pub header: Header,
    pub observations: Vec<ObservationMsg>,
    pub actions: Vec<ActionMsg>,
    pub oracles: Vec<OracleMsg>,
    pub steps: Vec<StepRecord>,
    /// Every blob read, by id: all answers (a blob that failed verification is left out),
    /// and the frames of every chunk the read unpacked.
    pub blobs: BTreeMap<String, Blob>,
    pub footer: Option<Footer>,
    /// Why reading stopped early (truncation, CRC failure), if it did.
    pub damage: Option<String>,
    /// Messages per topic (of chunks left packed, as their index counts them).
    pub channel_counts: BTreeMap<String, u64>,
    pub file_bytes: u64,
    /// How it was read.
    pub options: ReadOptions,
    file: FileBytes,
    /// The data section matched its CRC (so unpacked chunks need not be checked again).
    intact: bool,
    chunks: Vec<ChunkLoc>,
    topics: BTreeMap<u16, String>,
}

impl Trace {
    /// Complete: a footer that says so, and nothing damaged.
    pub fn is_complete(&self) -> bool {
        self.damage.is_none() && self.footer.as_ref().is_some_and(|f| f.complete)
    }

    /// Whether any observation's RGB or depth frame is left in the file (read back by a
    /// [`FrameCursor`]) rather than kept.
    pub fn streams_frames(&self) -> bool {
        self.observations.iter().any(|o| self.blob(&o.rgb).is_none() || self.blob(&o.depth).is_none())
    }

    /// The bytes of a kept blob: every answer, and frames when kept. Read frames with a
    /// [`FrameCursor`], which serves both cases.
    pub fn blob(&self, id: &str) -> Option<&[u8]> {
        self.blobs.get(id)?.bytes.as_deref()
    }

    /// The trace format version its header states.
    pub fn format_version(&self) -> u32 {
        self.header.format_version
    }

    /// Why this trace cannot be replayed as a whole, in words.
    pub fn incompleteness(&self) -> Option<String> {
        if let Some(d) = &self.damage {
            return Some(format!(
                "the file is damaged ({d}); {} complete steps are readable — recover them with `histnav inspect --recover`",
                self.steps.len()
            ));
        }
        match &self.footer {
            None => Some(format!("the recording did not finish (no footer); {} complete steps are readable", self.steps.len())),
            Some(f) if !f.complete => Some(format!("the recording stopped early: {}", f.error.as_deref().unwrap_or("unknown error"))),
            _ => None,
        }
    }
}

fn bad(path: &str, message: impl Into<String>) -> TraceError {
    TraceError::Invalid { path: path.into(), message: message.into() }
}

/// Reads a trace as a replay needs it ([`ReadOptions::default`]).
pub fn read_trace(path: &Path) -> Result<Trace, TraceError> {
    read_trace_with(path, ReadOptions::default())
}

/// Reads a trace hashing every blob, frames included ([`ReadOptions::verified`]).
pub fn read_trace_verified(path: &Path) -> Result<Trace, TraceError> {
    read_trace_with(path, ReadOptions::verified())
}

pub fn read_trace_with(path: &Path, options: ReadOptions) -> Result<Trace, TraceError> {
    let p = path.display().to_string();
    let buf = std::fs::read(path).map_err(|source| TraceError::Io { path: p.clone(), source })?;
    parse_trace_with(&p, buf, options)
}

pub fn parse_trace(p: &str, buf: Vec<u8>) -> Result<Trace, TraceError> {
    parse_trace_with(p, buf, ReadOptions::default())
}

/// What the walk over the file's top-level records found.
#[derive(Default)]
struct Layout {
    chunks: Vec<ChunkLoc>,
    /// Channel records of the summary section (the writer repeats every channel there).
    summary_topics: BTreeMap<u16, String>,
    /// Whether the data section's CRC matched (None: no data-end record or no CRC).
    intact: Option<bool>,
    /// Why the walk stopped early.
    damage: Option<String>,
    /// Messages per channel, by chunk, from the message-index records.
    indexed: Vec<BTreeMap<u16, u64>>,
}

fn walk(buf: &[u8]) -> Result<Layout, String> {
    let mut l = Layout::default();
    let mut in_summary = false;
    for r in Records::file(buf)? {
        let r = match r {
            Ok(r) => r,
            Err(e) => {
                l.damage = Some(e);
                break;
            }
        };
        match r.op {
            op::CHUNK if !in_summary => match Chunk::parse(r) {
                Ok(c) => {
                    l.chunks.push(ChunkLoc {
                        offset: r.offset,
                        start_time: c.header.message_start_time,
                        end_time: c.header.message_end_time,
                        unpacked: c.header.uncompressed_size,
                        channels: Vec::new(),
                    });
                    l.indexed.push(BTreeMap::new());
                }
                Err(e) => {
                    l.damage = Some(e);
                    break;
                }
            },
            op::MESSAGE_INDEX if !in_summary => {
                if let (Some(c), Some(ix)) = (l.chunks.last_mut(), l.indexed.last_mut()) {
                    if let Some((id, n)) = chunks::message_index(r) {
                        c.channels.push(id);
                        ix.insert(id, n);
                    }
                }
            }
            op::CHANNEL if in_summary => {
                if let Ok((id, topic)) = chunks::channel(r) {
                    l.summary_topics.insert(id, topic);
                }
            }
            op::DATA_END => {
                in_summary = true;
                l.intact = chunks::data_section_intact(buf, r);
            }
            _ => {}
        }
    }
    Ok(l)
}

pub fn parse_trace_with(p: &str, buf: Vec<u8>, options: ReadOptions) -> Result<Trace, TraceError> {
    use rayon::prelude::*;
    let file = FileBytes(Arc::new(buf));
    let buf = file.0.as_slice();
    let layout = walk(buf).map_err(|message| TraceError::Unreadable { path: p.into(), message })?;
    // Frame chunks may be left packed only when the whole data section is known intact.
    let may_skip = !options.verify_frames && layout.intact == Some(true);
    let unpacked: u64 = layout.chunks.iter().map(|c| c.unpacked).sum();
    let keeping = unpacked <= options.frame_budget as u64;
    let mut r = Read { options, keeping, topics: layout.summary_topics.clone(), ..Read::default() };
    // A chunk left packed is counted from its index.
    let skip = |r: &mut Read, i: usize| {
        let loc = &layout.chunks[i];
        let frames_only =
            !loc.channels.is_empty() && loc.channels.iter().all(|id| r.topics.get(id).is_some_and(|t| FRAME_TOPICS.contains(&t.as_str())));
        if may_skip && frames_only {
            for (id, n) in &layout.indexed[i] {
                let topic = r.topics.get(id).cloned().unwrap_or_default();
                *r.channel_counts.entry(topic).or_insert(0) += n;
            }
        }
        may_skip && frames_only
    };
    // Chunk by chunk until the header is read (it opens the first chunk): a verified read
    // hashes RGB frames as request keys do, with the header's camera size.
    let (mut scratch, mut z) = (Vec::new(), Unpacker::default());
    let mut next = 0;
    while next < layout.chunks.len() && r.header.is_none() && r.damage.is_none() {
        if !skip(&mut r, next) {
            let items = decode_chunk(buf, &layout.chunks[next], &r.decoding(layout.intact), &mut scratch, &mut z);
            r.apply(items);
        }
        next += 1;
    }
    // Then the other chunks unpacked and their blobs checked in parallel, each into its
    // list of items, which are taken in file order: the result is the sequential one.
    let todo: Vec<usize> = (next..layout.chunks.len()).filter(|&i| !skip(&mut r, i)).collect();
    if r.damage.is_none() {
        let ctx = r.decoding(layout.intact);
        let parts: Vec<Vec<Item>> = todo
            .par_iter()
            .map_init(|| (Vec::new(), Unpacker::default()), |(scratch, z), &i| decode_chunk(buf, &layout.chunks[i], &ctx, scratch, z))
            .collect();
        for items in parts {
            r.apply(items);
            if r.damage.is_some() {
                break;
            }
        }
    }
    if r.damage.is_none() {
        r.damage = layout.damage.or(r.first_failure.take());
    }
    if r.damage.is_none() && layout.intact == Some(false) {
        // Every chunk passed its own CRC, so the damage lies between them (an index, an
        // attachment): nothing read is wrong, but the file is not as written.
        r.damage = Some("the data section fails its CRC outside every chunk: the file is corrupt".into());
    }
    let Some(header) = r.header else {
        return Err(match r.damage {
            Some(d) => TraceError::Unreadable { path: p.into(), message: format!("no readable header ({d})") },
            None => bad(p, "no header message: not a histnav trace"),
        });
    };
    if header.format_version > FORMAT_VERSION {
        return Err(TraceError::TooNew { path: p.into(), found: header.format_version, supported: FORMAT_VERSION });
    }
    Ok(Trace {
        path: p.into(),
        header,
        observations: r.observations,
        actions: r.actions,
        oracles: r.oracles,
        steps: r.steps,
        blobs: r.blobs,
        footer: r.footer,
        damage: r.damage,
        channel_counts: r.channel_counts,
        file_bytes: buf.len() as u64,
        options,
        intact: layout.intact == Some(true),
        chunks: layout.chunks,
        topics: r.topics,
        file: file.clone(),
    })
}

fn file_chunk<'a>(buf: &'a [u8], loc: &ChunkLoc) -> Result<Chunk<'a>, String> {
    let rec = Records::inner(&buf[loc.offset..]).next().ok_or("no chunk record")??;
    Chunk::parse(RawRecord { offset: loc.offset, ..rec })
}

/// What reading collects, message by message.
#[derive(Default)]
struct Read {
    options: ReadOptions,
    keeping: bool,
    topics: BTreeMap<u16, String>,
    header: Option<Header>,
    observations: Vec<ObservationMsg>,
    actions: Vec<ActionMsg>,
    oracles: Vec<OracleMsg>,
    steps: Vec<StepRecord>,
    blobs: BTreeMap<String, Blob>,
    footer: Option<Footer>,
    damage: Option<String>,
    /// The first message that failed to decode or verify, in stream order.
    first_failure: Option<String>,
    channel_counts: BTreeMap<String, u64>,
    /// A verified read: the image hash of every RGB frame, by blob id.
    image_sha256: BTreeMap<String, String>,
}

impl Read {
    fn fail(&mut self, e: String) {
        self.first_failure.get_or_insert(e);
    }

    /// What decoding a chunk needs to know of this read.
    fn decoding(&self, intact: Option<bool>) -> Decoding {
        Decoding {
            check_crc: intact != Some(true),
            verify_frames: self.options.verify_frames,
            keeping: self.keeping,
            camera: self.header.as_ref().map(|h| (h.config.camera.width, h.config.camera.height)),
            topics: self.topics.clone(),
        }
    }

    /// Takes one chunk's items, in order; a damaged chunk ends the read.
    fn apply(&mut self, items: Vec<Item>) {
        for item in items {
            match item {
                Item::Channel(id, topic) => {
                    self.topics.insert(id, topic);
                }
                Item::Message { channel_id, sequence, data } => {
                    self.message(chunks::RawMessage { channel_id, sequence, log_time: 0, data: &data })
                }
                Item::Blob { channel_id, sequence, checked } => {
                    let topic = self.topics.get(&channel_id).cloned().unwrap_or_default();
                    *self.channel_counts.entry(topic.clone()).or_insert(0) += 1;
                    let what = |what: &str, e: &dyn std::fmt::Display| format!("message {sequence} on {topic} ({what}) is corrupt: {e}");
                    self.take_blob(checked, &what);
                }
                Item::Fail(e) => self.fail(e),
                Item::Damage(e) => {
                    self.damage = Some(e);
                    return;
                }
            }
        }
    }

    fn take_blob(&mut self, checked: Result<Checked, String>, what: &dyn Fn(&str, &dyn std::fmt::Display) -> String) {
        match checked {
            Ok(c) => {
                if let Some(image) = c.image {
                    self.image_sha256.insert(c.id.clone(), image);
                }
                self.blobs.insert(c.id, c.blob);
            }
            Err(e) => self.fail(what("blob", &e)),
        }
    }

    fn message(&mut self, m: chunks::RawMessage<'_>) {
        let Some(topic) = self.topics.get(&m.channel_id).cloned() else {
            return self.fail(format!("message {} is on channel {}, which the file never defines", m.sequence, m.channel_id));
        };
        *self.channel_counts.entry(topic.clone()).or_insert(0) += 1;
        let what = |what: &str, e: &dyn std::fmt::Display| format!("message {} on {topic} ({what}) is corrupt: {e}", m.sequence);
        match topic.as_str() {
            TOPIC_HEADER => match rmp_serde::from_slice::<Header>(m.data) {
                Ok(h) => self.header = Some(h),
                Err(e) => self.fail(what("header", &e)),
            },
            TOPIC_OBSERVATION => match rmp_serde::from_slice::<ObservationMsg>(m.data) {
                Ok(v) => {
                    // A verified read checks the recorded image hash against the pixels.
                    let cam = self.header.as_ref().map(|h| (h.config.camera.width, h.config.camera.height));
                    if let (Some(rec), Some(found)) = (&v.image_sha256, self.image_sha256.get(&v.rgb)) {
                        if cam == Some((v.width, v.height)) && rec != found {
                            self.fail(what("observation", &format!("its image hash {rec} is not that of its RGB frame ({found})")));
                        }
                    }
                    self.observations.push(v)
                }
                Err(e) => self.fail(what("observation", &e)),
            },
            TOPIC_ACTION => match rmp_serde::from_slice(m.data) {
                Ok(v) => self.actions.push(v),
                Err(e) => self.fail(what("action", &e)),
            },
            TOPIC_ORACLE => match rmp_serde::from_slice(m.data) {
                Ok(v) => self.oracles.push(v),
                Err(e) => self.fail(what("oracle", &e)),
            },
            TOPIC_STEP => match rmp_serde::from_slice(m.data) {
                Ok(v) => self.steps.push(v),
                Err(e) => self.fail(what("step", &e)),
            },
            TOPIC_FOOTER => match rmp_serde::from_slice(m.data) {
                Ok(v) => self.footer = Some(v),
                Err(e) => self.fail(what("footer", &e)),
            },
            t if t == TOPIC_BLOB || FRAME_TOPICS.contains(&t) => match rmp_serde::from_slice::<BlobView>(m.data) {
                Ok(b) => {
                    let checked = check_blob(&b, &self.decoding(None));
                    self.take_blob(checked, &what);
                }
                Err(e) => self.fail(what("blob", &e)),
            },
            _ => {}
        }
    }
}

/// What decoding a chunk on its own needs: the read's options and what it knows so far.
struct Decoding {
    check_crc: bool,
    verify_frames: bool,
    keeping: bool,
    /// The header's camera size (for image hashes), once read.
    camera: Option<(u32, u32)>,
    topics: BTreeMap<u16, String>,
}

/// One chunk's contents, decoded on its own, for the read to take in order.
enum Item {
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
        checked: Result<Checked, String>,
    },
    /// A record that does not parse (reading goes on: see [`Read::fail`]).
    Fail(String),
    /// The chunk cannot be unpacked: reading stops here.
    Damage(String),
}

/// A blob that passed its checks: its id, what is kept of it, its image hash (an RGB frame
/// in a verified read).
struct Checked {
    id: String,
    blob: Blob,
    image: Option<String>,
}

/// A blob's checks: answers (and every frame in a verified read) must hash to their id.
fn check_blob(b: &BlobView<'_>, ctx: &Decoding) -> Result<Checked, String> {
    let frame = FRAME_KINDS.contains(&b.kind);
    if (!frame || ctx.verify_frames) && crate::math::sha256_hex(b.bytes) != b.sha256 {
        return Err(format!("blob {} does not hash to its id", b.sha256));
    }
    let image = match ctx.camera {
        Some((w, h)) if ctx.verify_frames && b.kind == "rgb_u8" => Some(hex::encode(crate::oracle::env::image_sha256(w, h, b.bytes))),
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
fn decode_chunk(buf: &[u8], loc: &ChunkLoc, ctx: &Decoding, scratch: &mut Vec<u8>, z: &mut Unpacker) -> Vec<Item> {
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
        let h = rmp_serde::from_slice::<Header>(m.data).ok()?;
        Some((h.config.camera.width, h.config.camera.height))
    });
    let ctx = &Decoding { camera, topics: BTreeMap::new(), ..*ctx };
    let mut items = Vec::new();
    for rec in Records::inner(scratch) {
        let rec = match rec {
            Ok(rec) => rec,
            Err(e) => {
                items.push(Item::Fail(format!("inside the chunk at byte {}: {e}", loc.offset)));
                break;
            }
        };
        match rec.op {
            op::CHANNEL => match chunks::channel(rec) {
                Ok((id, topic)) => items.push(Item::Channel(id, topic)),
                Err(e) => items.push(Item::Fail(e)),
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
                Err(e) => items.push(Item::Fail(e)),
            },
            _ => {}
        }
    }
    items
}

/// Reads a trace's frames back from its file as a replay (or a recovery) asks for them.
/// The chunk holding a frame is found by the frame's log time (the step it was first
/// used, when it was stored) and the chunk's time span, and unpacked (CRC-checked unless
/// the read matched the data section's CRC). The last two chunks unpacked are kept (RGB
/// and depth share one, semantics have their own), so frames asked in step order cost
/// one unpacking per chunk; any order works. A trace read verified has its frames hashed
/// here too.
pub struct FrameCursor<'t> {
    trace: &'t Trace,
    /// Per frame of an observation, the step of its first use.
    first_use: BTreeMap<&'t str, u32>,
    /// The channels that may hold the wanted frames.
    wanted: BTreeSet<u16>,
    /// Unpacked chunks by index into the trace's chunks, the most recent last.
    cache: Vec<(usize, Vec<u8>)>,
    z: Unpacker,
    unpacked: usize,
}

/// How many unpacked chunks a cursor keeps.
const CURSOR_CHUNKS: usize = 2;

impl<'t> FrameCursor<'t> {
    /// A cursor for the RGB and depth frames of every observation, and the semantic frames
    /// too with `semantics`.
    pub fn new(trace: &'t Trace, semantics: bool) -> Result<Self, TraceError> {
        let mut first_use = BTreeMap::new();
        for o in &trace.observations {
            let sem = if semantics { o.semantic.as_deref() } else { None };
            for id in [Some(o.rgb.as_str()), Some(o.depth.as_str()), sem].into_iter().flatten() {
                first_use.entry(id).or_insert(o.step);
            }
        }
        // Version 1 keeps frames among the answer blobs; version 2 on topics of their own.
        let mut topics = if trace.format_version() < 2 { vec![TOPIC_BLOB] } else { vec![TOPIC_FRAME_RGB, TOPIC_FRAME_DEPTH] };
        if semantics && trace.format_version() >= 2 {
            topics.push(TOPIC_FRAME_SEMANTIC);
        }
        let wanted = trace.topics.iter().filter(|(_, t)| topics.contains(&t.as_str())).map(|(&id, _)| id).collect();
        Ok(FrameCursor { trace, first_use, wanted, cache: Vec::new(), z: Unpacker::default(), unpacked: 0 })
    }

    /// The bytes of frame (or kept answer) `id`.
    pub fn fetch(&mut self, id: &str) -> Result<Vec<u8>, TraceError> {
        self.fetch_with(id, <[u8]>::to_vec)
    }

    /// `read` applied to the bytes of frame (or kept answer) `id`, in place.
    pub fn fetch_with<T>(&mut self, id: &str, read: impl FnOnce(&[u8]) -> T) -> Result<T, TraceError> {
        let FrameCursor { trace, first_use, wanted, cache, z, unpacked } = self;
        let trace: &Trace = trace;
        let fail = |m: String| TraceError::Invalid { path: trace.path.clone(), message: m };
        if let Some(b) = trace.blob(id) {
            return Ok(read(b));
        }
        let Some(&step) = first_use.get(id) else {
            return Err(fail(format!("blob {id} is missing from the trace")));
        };
        let locs = &trace.chunks;
        let holds = |i: &usize| locs[*i].channels.is_empty() || locs[*i].channels.iter().any(|ch| wanted.contains(ch));
        let spans = |i: &usize| locs[*i].start_time <= step as u64 && step as u64 <= locs[*i].end_time;
        // The kept chunks whose span holds the first use, then every other such chunk,
        // then (should a writer have logged the frame at another time) all the rest.
        let kept: Vec<usize> = cache.iter().rev().map(|(i, _)| *i).filter(|i| spans(i)).collect();
        let spanning = (0..locs.len()).filter(|i| holds(i) && spans(i) && !kept.contains(i));
        let others = (0..locs.len()).filter(|i| holds(i) && !spans(i));
        for i in kept.clone().into_iter().chain(spanning).chain(others) {
            let slot = match cache.iter().position(|(c, _)| *c == i) {
                Some(slot) => slot,
                None => {
                    let mut buf = if cache.len() >= CURSOR_CHUNKS { cache.remove(0).1 } else { Vec::new() };
                    file_chunk(&trace.file.0, &locs[i]).and_then(|c| c.unpack(&mut buf, z, !trace.intact)).map_err(&fail)?;
                    *unpacked += 1;
                    cache.push((i, buf));
                    cache.len() - 1
                }
            };
            for rec in Records::inner(&cache[slot].1) {
                let Ok(rec) = rec else { break };
                if rec.op != op::MESSAGE {
                    continue;
                }
                let Ok(m) = chunks::message(rec) else { continue };
                if !wanted.contains(&m.channel_id) {
                    continue;
                }
                let Ok(b) = rmp_serde::from_slice::<BlobView>(m.data) else { continue };
                if b.sha256 != id {
                    continue;
                }
                if trace.options.verify_frames && crate::math::sha256_hex(b.bytes) != id {
                    return Err(fail(format!("frame {id} does not hash to its id: the file is corrupt")));
                }
                return Ok(read(b.bytes));
            }
        }
        Err(fail(format!("frame {id} is missing from the trace")))
    }

    /// How many chunks this cursor has unpacked.
    pub fn unpacked(&self) -> usize {
        self.unpacked
    }
}
