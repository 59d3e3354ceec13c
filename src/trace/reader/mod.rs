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

//!
//! Tiers, one file each, each calling the one before: `layout` walks the file's top-level
//! records; `decode` unpacks and decodes one chunk; `assemble` takes the chunks in order
//! into a [`Trace`]; `cursor` ([`FrameCursor`]) reads frames back from the file on demand.

mod assemble;
mod cursor;
mod decode;
mod layout;

pub use assemble::parse_trace_with;
pub use cursor::FrameCursor;

use crate::core::agent::StepRecord;
use crate::trace::chunks::ChunkError;
use crate::trace::schema::*;
use crate::trace::*;
use layout::ChunkLoc;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// What is wrong with a trace's contents (the container's own faults are [`ChunkError`]s).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReadError {
    #[error(transparent)]
    Container(#[from] ChunkError),
    #[error("inside the chunk at byte {at}: {source}")]
    InsideChunk { at: usize, source: ChunkError },
    #[error("message {sequence} on {topic} ({what}) is corrupt: {message}")]
    Corrupt { sequence: u32, topic: String, what: &'static str, message: String },
    #[error("message {sequence} is on channel {channel}, which the file never defines")]
    UndefinedChannel { sequence: u32, channel: u16 },
    #[error("blob {id} does not hash to its id")]
    BlobHash { id: String },
    #[error("the data section fails its CRC outside every chunk: the file is corrupt")]
    DataSectionCrc,
}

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
    /// Read on past a damaged chunk (a recovery): every chunk that passes its CRC is read,
    /// and [`Trace::salvage`] says what was lost where.
    pub salvage: bool,
}

impl Default for ReadOptions {
    /// What a replay needs: answers verified, frames left in the file.
    fn default() -> Self {
        ReadOptions { verify_frames: false, frame_budget: FRAME_BUDGET_BYTES, salvage: false }
    }
}

impl ReadOptions {
    /// Every blob hashed against its id, every chunk unpacked (`histnav inspect`).
    pub fn verified() -> Self {
        ReadOptions { verify_frames: true, ..Self::default() }
    }

    /// A verified read that goes on past damaged chunks (`histnav inspect --recover`).
    pub fn salvage() -> Self {
        ReadOptions { salvage: true, ..Self::verified() }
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

#[derive(Debug, Clone)]
pub struct Trace<M: RunMeta> {
    pub path: String,
    pub header: Header<M>,
    pub observations: Vec<ObservationMsg>,
    pub actions: Vec<ActionMsg>,
    pub oracles: Vec<OracleMsg>,
    pub steps: Vec<StepRecord>,
    /// Every blob read, by id: all answers (a blob that failed verification is left out),
    /// and the frames of every chunk the read unpacked.
    pub blobs: BTreeMap<String, Blob>,
    pub footer: Option<Footer<M>>,
    /// Why reading stopped early (truncation, CRC failure), if it did; in a salvage read,
    /// the first damage found.
    pub damage: Option<ReadError>,
    /// A salvage read: what was lost.
    pub salvage: Option<Salvage>,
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

impl<M: RunMeta> Trace<M> {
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

    /// The file's bytes, as read (compressed, as on disk).
    pub fn file_bytes(&self) -> &[u8] {
        &self.file.0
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

/// What a salvage read ([`ReadOptions::salvage`]) lost.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Salvage {
    /// Chunks that failed to unpack or their CRC, of all the chunks found.
    pub damaged_chunks: usize,
    pub chunks: usize,
    /// Per message topic whose sequence numbers break off: how many of its messages came
    /// before the first missing one (those are the trustworthy ones; every message of a
    /// topic is numbered in the order written).
    pub unbroken: BTreeMap<String, usize>,
}

/// Reads a trace as a replay needs it ([`ReadOptions::default`]).
pub fn read_trace<M: RunMeta>(path: &Path) -> Result<Trace<M>, TraceError> {
    read_trace_with(path, ReadOptions::default())
}

/// Reads a trace hashing every blob, frames included ([`ReadOptions::verified`]).
pub fn read_trace_verified<M: RunMeta>(path: &Path) -> Result<Trace<M>, TraceError> {
    read_trace_with(path, ReadOptions::verified())
}

pub fn read_trace_with<M: RunMeta>(path: &Path, options: ReadOptions) -> Result<Trace<M>, TraceError> {
    let p = path.display().to_string();
    // A FIFO or a device (`/dev/zero`) would block or be read without end: only a regular
    // file, whose size bounds the read, is a trace.
    let meta = std::fs::metadata(path).map_err(|source| TraceError::Io { path: p.clone(), source })?;
    if !meta.file_type().is_file() {
        return Err(TraceError::Invalid { path: p, message: "not a regular file (a trace is a file)".into() });
    }
    let buf = std::fs::read(path).map_err(|source| TraceError::Io { path: p.clone(), source })?;
    parse_trace_with(&p, buf, options)
}

pub fn parse_trace<M: RunMeta>(p: &str, buf: Vec<u8>) -> Result<Trace<M>, TraceError> {
    parse_trace_with(p, buf, ReadOptions::default())
}
