//! Writing one episode's trace: chunked, zstd-compressed MCAP with a summary section,
//! statistics, message and chunk indexes; blobs stored once per file under the sha256 of
//! their bytes; message timestamps are simulation steps, never the wall clock.
//!
//! The writer reads no clock and no environment, and compression runs single-threaded, so
//! the same messages give the same file bytes.
//!
//! Sensor frames go to their own topics, and a chunk never mixes them with anything else
//! (RGB with depth, semantics alone, everything else together): a replay then reads the
//! episode's small messages without unpacking a frame, and streams only the RGB and depth
//! chunks it uses. Messages wait in one queue per group until the RGB and depth queue
//! fills a chunk (1 MiB before compression), so frames of consecutive steps still share a chunk
//! (and its compression) at small resolutions; then the queues go to the file in turn, one
//! chunk (or more) each. What waits is what an open chunk held before: on a crash, at
//! most one chunk's worth of steps is lost.

use crate::core::agent::StepRecord;
use crate::oracle::env::Observation;
use crate::trace::schema::*;
use crate::trace::*;
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

pub struct TraceWriter {
    path: PathBuf,
    w: Option<mcap::Writer<BufWriter<File>>>,
    channels: BTreeMap<&'static str, u16>,
    seq: BTreeMap<u16, u32>,
    blobs: BTreeSet<String>,
    /// Encoded messages waiting for their chunk, by [`chunk_group`], and the bytes the
    /// frame queue holds.
    pending: [Vec<(mcap::records::MessageHeader, Vec<u8>)>; 3],
    frame_bytes: usize,
}

/// Chunks are closed at about this many bytes (before compression).
const CHUNK_BYTES: usize = 1 << 20;

/// Which messages may share a chunk: RGB with depth (a replay reads both), semantic frames
/// alone (no replay reads them), and all the small messages together.
fn chunk_group(topic: &str) -> usize {
    match topic {
        TOPIC_FRAME_RGB | TOPIC_FRAME_DEPTH => 1,
        TOPIC_FRAME_SEMANTIC => 2,
        _ => 0,
    }
}

/// The topic a blob of `kind` is written to.
fn blob_topic(kind: &str) -> &'static str {
    match kind {
        "rgb_u8" => TOPIC_FRAME_RGB,
        "depth_f32le" => TOPIC_FRAME_DEPTH,
        "semantic_u32le" => TOPIC_FRAME_SEMANTIC,
        _ => TOPIC_BLOB,
    }
}

/// A write error in words: a full disk says so ("no space left on device"), whatever
/// layer (the MCAP writer, its compressor) wrapped the I/O error that said it.
fn werr<E: std::error::Error + 'static>(path: &Path, e: E) -> TraceError {
    let mut message = e.to_string();
    let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(&e);
    while let Some(c) = cause {
        if c.downcast_ref::<std::io::Error>().is_some_and(|io| io.kind() == std::io::ErrorKind::StorageFull) {
            message = format!("no space left on device ({message})");
            break;
        }
        cause = c.source();
    }
    TraceError::Write { path: path.display().to_string(), message }
}

impl TraceWriter {
    /// Creates the file and writes the header, the prompt attachments and the metadata.
    pub fn create<M: RunMeta>(path: &Path, header: &Header<M>) -> Result<TraceWriter, TraceError> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| werr(path, e))?;
        }
        let file = File::create(path).map_err(|e| werr(path, e))?;
        let w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(9)
            .compression_threads(0)
            .chunk_size(Some(CHUNK_BYTES as u64))
            .profile("histnav")
            .library(format!("histnav/{}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|e| werr(path, e))?;
        let mut tw = TraceWriter {
            path: path.to_path_buf(),
            w: Some(w),
            channels: BTreeMap::new(),
            seq: BTreeMap::new(),
            blobs: BTreeSet::new(),
            pending: Default::default(),
            frame_bytes: 0,
        };
        for (topic, schema) in [
            (TOPIC_HEADER, SCHEMA_HEADER),
            (TOPIC_OBSERVATION, SCHEMA_OBSERVATION),
            (TOPIC_ACTION, SCHEMA_ACTION),
            (TOPIC_ORACLE, SCHEMA_ORACLE),
            (TOPIC_STEP, SCHEMA_STEP),
            (TOPIC_BLOB, SCHEMA_BLOB),
            (TOPIC_FRAME_RGB, SCHEMA_BLOB),
            (TOPIC_FRAME_DEPTH, SCHEMA_BLOB),
            (TOPIC_FRAME_SEMANTIC, SCHEMA_BLOB),
            (TOPIC_FOOTER, SCHEMA_FOOTER),
        ] {
            let w = tw.w.as_mut().expect("open");
            let doc = format!(
                r#"{{"title":"{schema}","type":"object","description":"msgpack (rmp-serde, struct-as-map); see docs/trace-format.md"}}"#
            );
            let sid = w.add_schema(schema, "jsonschema", doc.as_bytes()).map_err(|e| werr(path, e))?;
            let cid = w.add_channel(sid, topic, "msgpack", &BTreeMap::new()).map_err(|e| werr(path, e))?;
            tw.channels.insert(topic, cid);
        }
        tw.message(TOPIC_HEADER, 0, header)?;
        tw.drain()?;
        let w = tw.w.as_mut().expect("open");
        for t in header.prompts.all() {
            w.attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: format!("prompts/{}.txt", t.name),
                media_type: "text/plain".into(),
                data: std::borrow::Cow::Borrowed(t.text.as_bytes()),
            })
            .map_err(|e| werr(path, e))?;
        }
        let mut meta = BTreeMap::new();
        meta.insert("histnav_version".to_string(), header.histnav_version.clone());
        meta.insert("git_revision".to_string(), header.git_revision.clone());
        meta.insert("episode".to_string(), M::episode_id(&header.episode).to_string());
        meta.insert("policy".to_string(), M::policy(&header.config));
        w.write_metadata(&mcap::records::Metadata { name: "histnav".into(), metadata: meta }).map_err(|e| werr(path, e))?;
        Ok(tw)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn message<T: Serialize>(&mut self, topic: &'static str, log_time: u64, msg: &T) -> Result<(), TraceError> {
        let data = rmp_serde::to_vec_named(msg).map_err(|e| werr(&self.path, e))?;
        let channel_id = self.channels[topic];
        let seq = self.seq.entry(channel_id).or_insert(0);
        *seq += 1;
        let header = mcap::records::MessageHeader { channel_id, sequence: *seq, log_time, publish_time: log_time };
        let group = chunk_group(topic);
        if group == 1 {
            self.frame_bytes += data.len();
        }
        self.pending[group].push((header, data));
        if self.frame_bytes >= CHUNK_BYTES {
            self.drain()?;
        }
        Ok(())
    }

    /// Writes the waiting messages: frames, semantic frames, the rest, each group ending
    /// its chunk (and handing it to the file).
    fn drain(&mut self) -> Result<(), TraceError> {
        let path = self.path.clone();
        let w = self.w.as_mut().ok_or_else(|| werr(&path, std::io::Error::other("the trace is already finished")))?;
        for group in [1, 2, 0] {
            if self.pending[group].is_empty() {
                continue;
            }
            for (header, data) in self.pending[group].drain(..) {
                w.write_to_known_channel(&header, &data).map_err(|e| werr(&path, e))?;
            }
            w.flush().map_err(|e| werr(&path, e))?;
        }
        self.frame_bytes = 0;
        Ok(())
    }

    /// Stores a blob once; returns its id (sha256 of the bytes).
    pub fn blob(&mut self, step: u32, kind: &str, bytes: Vec<u8>) -> Result<String, TraceError> {
        let sha = crate::math::sha256_hex(&bytes);
        if self.blobs.insert(sha.clone()) {
            // The log time is the step of first use: a reader finds a frame by it.
            self.message(blob_topic(kind), step as u64, &BlobMsg { sha256: sha.clone(), kind: kind.into(), bytes })?;
        }
        Ok(sha)
    }

    pub fn observation(&mut self, obs: &Observation) -> Result<(), TraceError> {
        let f = &obs.frame;
        let rgb = self.blob(obs.step, "rgb_u8", f.rgb.clone())?;
        let depth = self.blob(obs.step, "depth_f32le", f.depth.iter().flat_map(|d| d.to_le_bytes()).collect())?;
        let semantic = match &f.semantic {
            Some(s) => Some(self.blob(obs.step, "semantic_u32le", s.iter().flat_map(|d| d.to_le_bytes()).collect())?),
            None => None,
        };
        let msg = ObservationMsg {
            step: obs.step,
            odometry: obs.odometry,
            width: f.width,
            height: f.height,
            rgb,
            depth,
            semantic,
            image_sha256: Some(f.rgb_sha256_hex()),
        };
        self.message(TOPIC_OBSERVATION, obs.step as u64, &msg)
    }

    /// Writes an observation whose blobs are already stored (recovery).
    pub fn observation_msg(&mut self, msg: &ObservationMsg) -> Result<(), TraceError> {
        self.message(TOPIC_OBSERVATION, msg.step as u64, msg)
    }

    pub fn action(&mut self, step: u32, action: crate::task::Action) -> Result<(), TraceError> {
        self.message(TOPIC_ACTION, step as u64, &ActionMsg { step, action })
    }

    pub fn oracle(&mut self, msg: &OracleMsg) -> Result<(), TraceError> {
        self.message(TOPIC_ORACLE, msg.step as u64, msg)
    }

    pub fn step_record(&mut self, rec: &StepRecord) -> Result<(), TraceError> {
        self.message(TOPIC_STEP, rec.step as u64, rec)
    }

    /// Writes the footer and the summary section.
    pub fn finish<M: RunMeta>(mut self, footer: &Footer<M>) -> Result<(), TraceError> {
        self.message(TOPIC_FOOTER, footer.steps as u64, footer)?;
        self.drain()?;
        let path = self.path.clone();
        let mut w = self.w.take().expect("open");
        w.finish().map_err(|e| werr(&path, e))?;
        Ok(())
    }
}

impl Drop for TraceWriter {
    /// A writer dropped unfinished (an error path, a panic) still hands what waits to the
    /// file; the trace then reads as unfinished (no footer), its steps recoverable.
    fn drop(&mut self) {
        if self.w.is_some() {
            let _ = self.drain();
        }
    }
}
