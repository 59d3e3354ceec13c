//! Tier 4 of reading: frames read back from the compressed file on demand, for a replay
//! or a recovery, with bounded memory.

use super::decode::BlobView;
use super::layout::file_chunk;
use super::Trace;
use crate::trace::chunks::{self, Records, Unpacker};
use crate::trace::schema::RunMeta;
use crate::trace::{TraceError, TOPIC_BLOB, TOPIC_FRAME_DEPTH, TOPIC_FRAME_RGB, TOPIC_FRAME_SEMANTIC};
use mcap::records::op;
use std::collections::{BTreeMap, BTreeSet};

/// Reads a trace's frames back from its file as a replay (or a recovery) asks for them.
/// The chunk holding a frame is found by the frame's log time (the step it was first
/// used, when it was stored) and the chunk's time span, and unpacked (CRC-checked unless
/// the read matched the data section's CRC). The last two chunks unpacked are kept (RGB
/// and depth share one, semantics have their own), so frames asked in step order cost
/// one unpacking per chunk; any order works. A trace read verified has its frames hashed
/// here too.
pub struct FrameCursor<'t, M: RunMeta> {
    trace: &'t Trace<M>,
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

impl<'t, M: RunMeta> FrameCursor<'t, M> {
    /// A cursor for the RGB and depth frames of every observation, and the semantic frames
    /// too with `semantics`.
    pub fn new(trace: &'t Trace<M>, semantics: bool) -> Result<Self, TraceError> {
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
        let trace: &Trace<M> = trace;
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
                    file_chunk(&trace.file.0, &locs[i])
                        .and_then(|c| c.unpack(&mut buf, z, !trace.intact))
                        .map_err(|e| fail(e.to_string()))?;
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
