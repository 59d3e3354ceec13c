//! Reading a trace back. A truncated file yields every message of its complete chunks and
//! is reported as partial; a corrupted chunk fails its CRC and is reported as such.
//!
//! Memory stays bounded whatever the episode's length: every blob is verified against its
//! id when the trace is read (in batches, on a second thread while the first decompresses
//! the file), and the small answer blobs (VLM replies, detections, masks, …) are kept.
//! Sensor frames ([`FRAME_KINDS`]) are most of an episode's bytes — 1.5 GB decompressed for
//! 500 steps at 640×480 — so RGB and depth are kept only while all frames fit in
//! [`FRAME_BUDGET_BYTES`] (semantic frames never: no replay reads them); a trace with more
//! leaves them in the (compressed) file, and [`FrameCursor`] reads them again, in order, as
//! a replay reaches them. Either way a replay sees the same bytes.

use crate::core::agent::StepRecord;
use crate::trace::schema::*;
use crate::trace::*;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// Blob kinds that hold sensor frames: verified at read, kept only within the budget.
pub const FRAME_KINDS: [&str; 3] = ["rgb_u8", "depth_f32le", SEMANTIC_KIND];

/// Semantic frames are never kept: only simulated oracles read them, and a replay answers
/// from the trace (a recovered copy streams them back).
const SEMANTIC_KIND: &str = "semantic_u32le";

/// Blobs are verified in batches of about this many bytes (hashing overlaps decompression;
/// bounded memory: one batch being verified, one queued, one being filled).
const VERIFY_BATCH_BYTES: usize = 8 << 20;

/// Frames are kept in memory while all of a trace's frames fit in this many bytes (a
/// 500-step episode at 160×120 does, with room); beyond it they are streamed.
pub const FRAME_BUDGET_BYTES: usize = 128 << 20;

/// A verified blob: its kind and size, and its bytes unless it is a sensor frame.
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

/// A blob message read in place: the bytes borrow the decompressed chunk.
#[derive(serde::Deserialize)]
struct BlobView<'a> {
    sha256: &'a str,
    kind: &'a str,
    #[serde(with = "serde_bytes", borrow)]
    bytes: &'a [u8],
}

#[derive(Debug, Clone)]
pub struct Trace {
    pub path: String,
    pub header: Header,
    pub observations: Vec<ObservationMsg>,
    pub actions: Vec<ActionMsg>,
    pub oracles: Vec<OracleMsg>,
    pub steps: Vec<StepRecord>,
    /// Every verified blob by id (a blob that failed verification is left out).
    pub blobs: BTreeMap<String, Blob>,
    pub footer: Option<Footer>,
    /// Why reading stopped early (truncation, CRC failure), if it did.
    pub damage: Option<String>,
    pub channel_counts: BTreeMap<String, u64>,
    pub file_bytes: u64,
    file: FileBytes,
}

impl Trace {
    /// Complete: a footer that says so, and nothing damaged.
    pub fn is_complete(&self) -> bool {
        self.damage.is_none() && self.footer.as_ref().is_some_and(|f| f.complete)
    }

    /// Whether the RGB and depth frames are streamed from the file (over
    /// [`FRAME_BUDGET_BYTES`]) rather than kept.
    pub fn streams_frames(&self) -> bool {
        self.blobs.values().any(|b| b.bytes.is_none() && b.kind != SEMANTIC_KIND)
    }

    /// The bytes of a kept blob: every answer, and frames when they fit the budget. Read
    /// frames with a [`FrameCursor`], which serves both cases.
    pub fn blob(&self, id: &str) -> Option<&[u8]> {
        self.blobs.get(id)?.bytes.as_deref()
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

pub fn read_trace(path: &Path) -> Result<Trace, TraceError> {
    read_trace_with_budget(path, FRAME_BUDGET_BYTES)
}

/// [`read_trace`] with another frame budget (0 streams every frame; tests use it to
/// exercise the streamed path on small traces).
pub fn read_trace_with_budget(path: &Path, frame_budget: usize) -> Result<Trace, TraceError> {
    let p = path.display().to_string();
    let buf = std::fs::read(path).map_err(|source| TraceError::Io { path: p.clone(), source })?;
    parse_trace_with_budget(&p, buf, frame_budget)
}

/// Verifies a batch of blob messages; keeps the verified ones (bytes only for answers, and
/// for RGB and depth frames while the budget keeps frames) and remembers the first failure in stream order.
fn verify_batch(
    batch: &mut Vec<(usize, mcap::Message<'static>)>,
    blobs: &mut BTreeMap<String, Blob>,
    frames: &mut FrameBudget,
    first_failure: &mut Option<(usize, String)>,
) {
    for (pos, m) in batch.drain(..) {
        let checked = rmp_serde::from_slice::<BlobView>(&m.data)
            .map_err(|e| format!("message {} on {TOPIC_BLOB} (blob) is corrupt: {e}", m.sequence))
            .and_then(|b| {
                if crate::math::sha256_hex(b.bytes) == b.sha256 {
                    Ok(b)
                } else {
                    Err(format!("message {} on {TOPIC_BLOB} (blob) is corrupt: blob {} does not hash to its id", m.sequence, b.sha256))
                }
            });
        match checked {
            Ok(b) => {
                let frame = FRAME_KINDS.contains(&b.kind);
                let keep = !frame || (frames.keeping && b.kind != SEMANTIC_KIND);
                if frame && keep {
                    frames.kept += b.bytes.len();
                    frames.ids.push(b.sha256.to_string());
                }
                blobs.insert(
                    b.sha256.to_string(),
                    Blob { kind: b.kind.to_string(), len: b.bytes.len(), bytes: keep.then(|| b.bytes.to_vec()) },
                );
            }
            Err(e) => {
                if first_failure.as_ref().is_none_or(|(p, _)| pos < *p) {
                    *first_failure = Some((pos, e));
                }
            }
        }
    }
}

/// Which frames the read keeps, and whether it still keeps frames at all.
struct FrameBudget {
    keeping: bool,
    kept: usize,
    budget: usize,
    ids: Vec<String>,
}

impl FrameBudget {
    /// Over budget: drop every kept frame, keep none from now on (the trace is streamed).
    fn enforce(&mut self, blobs: &mut BTreeMap<String, Blob>) {
        if self.keeping && self.kept > self.budget {
            for id in self.ids.drain(..) {
                if let Some(b) = blobs.get_mut(&id) {
                    b.bytes = None;
                }
            }
            self.keeping = false;
            self.kept = 0;
        }
    }
}

pub fn parse_trace(p: &str, buf: Vec<u8>) -> Result<Trace, TraceError> {
    parse_trace_with_budget(p, buf, FRAME_BUDGET_BYTES)
}

pub fn parse_trace_with_budget(p: &str, buf: Vec<u8>, frame_budget: usize) -> Result<Trace, TraceError> {
    let file = FileBytes(Arc::new(buf));
    let buf = file.0.as_slice();
    // Chunk CRCs are checked, so a flipped byte is reported as corruption, by name.
    let stream = mcap::MessageStream::new_with_options(buf, mcap::read::Options::ValidateChunkCrcs.into())
        .map_err(|e| TraceError::Unreadable { path: p.into(), message: e.to_string() })?;
    let mut header = None;
    // The first failure in stream order (position, report).
    let mut first_failure: Option<(usize, String)> = None;
    let mut t = Parts { file_bytes: buf.len() as u64, ..Parts::default() };
    // The summary's chunk index says how much the file decompresses to, so a trace too
    // big to keep is streamed from the start; without a summary (an unfinished recording)
    // frames are kept until they pass the budget.
    let unpacked = mcap::read::Summary::read(buf).ok().flatten().map(|s| s.chunk_indexes.iter().map(|c| c.uncompressed_size).sum::<u64>());
    let keeping = unpacked.is_none_or(|b| b <= frame_budget as u64);
    // Blobs are hashed in batches on another thread while this one goes on decompressing:
    // one batch being hashed, one queued, one being filled.
    let (batches, verify_rx) = std::sync::mpsc::sync_channel::<Vec<(usize, mcap::Message<'static>)>>(1);
    let (blobs, blob_failure) = std::thread::scope(|s| -> Result<_, TraceError> {
        let verifier = s.spawn(move || {
            let mut blobs = BTreeMap::new();
            let mut frames = FrameBudget { keeping, kept: 0, budget: frame_budget, ids: Vec::new() };
            let mut failure = None;
            while let Ok(mut batch) = verify_rx.recv() {
                verify_batch(&mut batch, &mut blobs, &mut frames, &mut failure);
                frames.enforce(&mut blobs);
            }
            (blobs, failure)
        });
        let mut batch: Vec<(usize, mcap::Message<'static>)> = Vec::new();
        let mut batch_bytes = 0usize;
        for (pos, m) in stream.enumerate() {
            let m = match m {
                Ok(m) => m,
                Err(e) => {
                    t.damage = Some(e.to_string());
                    break;
                }
            };
            let topic = m.channel.topic.as_str();
            *t.channel_counts.entry(topic.to_string()).or_insert(0) += 1;
            // A corrupted chunk yields its messages before the reader checks its CRC, so a
            // message that fails to decode (or a blob that fails its hash) is remembered
            // and reading goes on: the CRC error, when it comes, is the better diagnosis.
            let mut fail = |what: &str, e: String| {
                if first_failure.is_none() {
                    first_failure = Some((pos, format!("message {} on {topic} ({what}) is corrupt: {e}", m.sequence)));
                }
            };
            match topic {
                TOPIC_HEADER => match rmp_serde::from_slice::<Header>(&m.data) {
                    Ok(h) => {
                        if h.format_version > FORMAT_VERSION {
                            return Err(TraceError::TooNew { path: p.into(), found: h.format_version, supported: FORMAT_VERSION });
                        }
                        header = Some(h);
                    }
                    Err(e) => fail("header", e.to_string()),
                },
                TOPIC_OBSERVATION => match rmp_serde::from_slice(&m.data) {
                    Ok(v) => t.observations.push(v),
                    Err(e) => fail("observation", e.to_string()),
                },
                TOPIC_ACTION => match rmp_serde::from_slice(&m.data) {
                    Ok(v) => t.actions.push(v),
                    Err(e) => fail("action", e.to_string()),
                },
                TOPIC_ORACLE => match rmp_serde::from_slice(&m.data) {
                    Ok(v) => t.oracles.push(v),
                    Err(e) => fail("oracle", e.to_string()),
                },
                TOPIC_STEP => match rmp_serde::from_slice(&m.data) {
                    Ok(v) => t.steps.push(v),
                    Err(e) => fail("step", e.to_string()),
                },
                TOPIC_BLOB => {
                    batch_bytes += m.data.len();
                    batch.push((pos, m));
                    if batch_bytes >= VERIFY_BATCH_BYTES {
                        // The verifier only stops when this sender goes.
                        let _ = batches.send(std::mem::take(&mut batch));
                        batch_bytes = 0;
                    }
                }
                TOPIC_FOOTER => match rmp_serde::from_slice(&m.data) {
                    Ok(v) => t.footer = Some(v),
                    Err(e) => fail("footer", e.to_string()),
                },
                _ => {}
            }
        }
        let _ = batches.send(batch);
        drop(batches);
        verifier.join().map_err(|_| TraceError::Unreadable { path: p.into(), message: "the blob verifier failed".into() })
    })?;
    t.blobs = blobs;
    if let Some((pos, m)) = blob_failure {
        if first_failure.as_ref().is_none_or(|(p, _)| pos < *p) {
            first_failure = Some((pos, m));
        }
    }
    if t.damage.is_none() {
        t.damage = first_failure.map(|(_, m)| m);
    }
    let Some(header) = header else {
        return Err(match t.damage {
            Some(d) => TraceError::Unreadable { path: p.into(), message: format!("no readable header ({d})") },
            None => bad(p, "no header message: not a histnav trace"),
        });
    };
    Ok(Trace {
        path: p.into(),
        header,
        observations: t.observations,
        actions: t.actions,
        oracles: t.oracles,
        steps: t.steps,
        blobs: t.blobs,
        footer: t.footer,
        damage: t.damage,
        channel_counts: t.channel_counts,
        file_bytes: t.file_bytes,
        file,
    })
}

/// What parsing collects before the header is known.
#[derive(Default)]
struct Parts {
    observations: Vec<ObservationMsg>,
    actions: Vec<ActionMsg>,
    oracles: Vec<OracleMsg>,
    steps: Vec<StepRecord>,
    blobs: BTreeMap<String, Blob>,
    footer: Option<Footer>,
    damage: Option<String>,
    channel_counts: BTreeMap<String, u64>,
    file_bytes: u64,
}

/// Reads a trace's frame blobs back from its file, in stream order, for a replay that
/// asks for them step by step. A frame is stored once, at its first use, so one that
/// recurs (a full initial turn ends where it began; a blocked agent sees the same view) is
/// held from its first use to its last; nothing else is held. Asking out of order works
/// (the cursor rereads the file from the start) but costs a pass.
pub struct FrameCursor<'t> {
    trace: &'t Trace,
    stream: mcap::MessageStream<'t>,
    /// Frames read ahead of their use, by id.
    held: BTreeMap<String, Vec<u8>>,
    /// Per wanted frame blob, the last observation step that uses it.
    last_use: BTreeMap<&'t str, u32>,
}

impl<'t> FrameCursor<'t> {
    /// A cursor for the RGB and depth frames of every observation, and the semantic frames
    /// too with `semantics`.
    pub fn new(trace: &'t Trace, semantics: bool) -> Result<Self, TraceError> {
        let mut last_use = BTreeMap::new();
        for o in &trace.observations {
            let sem = if semantics { o.semantic.as_deref() } else { None };
            for id in [Some(o.rgb.as_str()), Some(o.depth.as_str()), sem].into_iter().flatten() {
                let e = last_use.entry(id).or_insert(o.step);
                *e = (*e).max(o.step);
            }
        }
        Ok(FrameCursor { trace, stream: Self::open(trace)?, held: BTreeMap::new(), last_use })
    }

    fn open(trace: &'t Trace) -> Result<mcap::MessageStream<'t>, TraceError> {
        mcap::MessageStream::new_with_options(trace.file.0.as_slice(), mcap::read::Options::ValidateChunkCrcs.into())
            .map_err(|e| TraceError::Unreadable { path: trace.path.clone(), message: e.to_string() })
    }

    /// The bytes of blob `id` for observation `step`. Only blobs verified at read are
    /// served.
    pub fn fetch(&mut self, id: &str, step: u32) -> Result<Vec<u8>, TraceError> {
        let trace = self.trace;
        let missing = || TraceError::Invalid { path: trace.path.clone(), message: format!("blob {id} is missing from the trace") };
        let blob = trace.blobs.get(id).ok_or_else(missing)?;
        if let Some(b) = &blob.bytes {
            return Ok(b.clone());
        }
        let later = |cursor: &Self, id: &str| cursor.last_use.get(id).is_some_and(|&last| last > step);
        if let Some(b) = self.held.get(id) {
            return Ok(if later(self, id) { b.clone() } else { self.held.remove(id).unwrap_or_default() });
        }
        let mut restarted = false;
        loop {
            let m = match self.stream.next() {
                Some(Ok(m)) => m,
                // At the end of the file (or at damage, which the read has reported and
                // past which nothing was verified) start over once: the blob may lie
                // behind the cursor.
                Some(Err(_)) | None if !restarted => {
                    self.stream = Self::open(trace)?;
                    restarted = true;
                    continue;
                }
                _ => return Err(missing()),
            };
            if m.channel.topic != TOPIC_BLOB {
                continue;
            }
            let Ok(b) = rmp_serde::from_slice::<BlobView>(&m.data) else { continue };
            if b.sha256 == id {
                if later(self, id) {
                    self.held.insert(id.to_string(), b.bytes.to_vec());
                }
                return Ok(b.bytes.to_vec());
            }
            if self.last_use.get(b.sha256).is_some_and(|&last| last >= step) && trace.blobs.contains_key(b.sha256) {
                self.held.entry(b.sha256.to_string()).or_insert_with(|| b.bytes.to_vec());
            }
        }
    }

    /// How many frames are held ahead of their use.
    pub fn held(&self) -> usize {
        self.held.len()
    }
}
