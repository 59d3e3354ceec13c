//! Tier 1 of reading: the walk over a file's top-level records — where its chunks lie,
//! which channels each holds (from the message indexes), the summary's channels, and
//! whether the data section matches its CRC. Nothing is unpacked here.

use crate::trace::chunks::{self, Chunk, ChunkError, RawRecord, Records};
use mcap::records::op;
use std::collections::BTreeMap;

/// Where a chunk lies in the file, the log times it spans, and (from the message-index
/// records after it) which channels it holds.
#[derive(Debug, Clone)]
pub(super) struct ChunkLoc {
    pub offset: usize,
    pub start_time: u64,
    pub end_time: u64,
    /// Its size unpacked (from its header).
    pub unpacked: u64,
    /// Empty when the file holds no index for it (then it may hold anything).
    pub channels: Vec<u16>,
}

/// What the walk over the file's top-level records found.
#[derive(Default)]
pub(super) struct Layout {
    pub chunks: Vec<ChunkLoc>,
    /// Channel records of the summary section (the writer repeats every channel there).
    pub summary_topics: BTreeMap<u16, String>,
    /// Whether the data section's CRC matched (None: no data-end record or no CRC).
    pub intact: Option<bool>,
    /// Why the walk stopped early.
    pub damage: Option<ChunkError>,
    /// Messages per channel, by chunk, from the message-index records.
    pub indexed: Vec<BTreeMap<u16, u64>>,
}

pub(super) fn walk(buf: &[u8]) -> Result<Layout, ChunkError> {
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
            op::FOOTER => {
                if let Some(Err(e)) = chunks::summary_intact(buf, r) {
                    l.damage.get_or_insert(e);
                }
            }
            _ => {}
        }
    }
    Ok(l)
}

pub(super) fn file_chunk<'a>(buf: &'a [u8], loc: &ChunkLoc) -> Result<Chunk<'a>, ChunkError> {
    // The walk found a chunk record here, so one is there to read again.
    let rec = Records::inner(&buf[loc.offset..]).next().unwrap_or(Err(ChunkError::TruncatedHeader { at: loc.offset }))?;
    Chunk::parse(RawRecord { offset: loc.offset, ..rec })
}
