//! Writing one episode's trace: chunked, zstd-compressed MCAP with a summary section,
//! statistics, message and chunk indexes; blobs stored once per file under the sha256 of
//! their bytes; message timestamps are simulation steps, never the wall clock.
//!
//! The writer reads no clock and no environment, and compression runs single-threaded, so
//! the same messages give the same file bytes.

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
}

fn werr(path: &Path, e: impl std::fmt::Display) -> TraceError {
    TraceError::Write { path: path.display().to_string(), message: e.to_string() }
}

impl TraceWriter {
    /// Creates the file and writes the header, the prompt attachments and the metadata.
    pub fn create(path: &Path, header: &Header) -> Result<TraceWriter, TraceError> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| werr(path, e))?;
        }
        let file = File::create(path).map_err(|e| werr(path, e))?;
        let w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(9)
            .compression_threads(0)
            .chunk_size(Some(1 << 20))
            .profile("histnav")
            .library(format!("histnav/{}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|e| werr(path, e))?;
        let mut tw =
            TraceWriter { path: path.to_path_buf(), w: Some(w), channels: BTreeMap::new(), seq: BTreeMap::new(), blobs: BTreeSet::new() };
        for (topic, schema) in [
            (TOPIC_HEADER, SCHEMA_HEADER),
            (TOPIC_OBSERVATION, SCHEMA_OBSERVATION),
            (TOPIC_ACTION, SCHEMA_ACTION),
            (TOPIC_ORACLE, SCHEMA_ORACLE),
            (TOPIC_STEP, SCHEMA_STEP),
            (TOPIC_BLOB, SCHEMA_BLOB),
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
        let w = tw.w.as_mut().expect("open");
        for t in [&header.prompts.action_scores, &header.prompts.verify] {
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
        meta.insert("episode".to_string(), header.episode.id.clone());
        meta.insert("policy".to_string(), header.config.agent.policy.to_string());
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
        let path = self.path.clone();
        self.w
            .as_mut()
            .ok_or_else(|| werr(&path, "the trace is already finished"))?
            .write_to_known_channel(&header, &data)
            .map_err(|e| werr(&path, e))
    }

    /// Stores a blob once; returns its id (sha256 of the bytes).
    pub fn blob(&mut self, step: u32, kind: &str, bytes: Vec<u8>) -> Result<String, TraceError> {
        let sha = crate::math::sha256_hex(&bytes);
        if self.blobs.insert(sha.clone()) {
            self.message(TOPIC_BLOB, step as u64, &BlobMsg { sha256: sha.clone(), kind: kind.into(), bytes })?;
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
        let msg = ObservationMsg { step: obs.step, odometry: obs.odometry, width: f.width, height: f.height, rgb, depth, semantic };
        self.message(TOPIC_OBSERVATION, obs.step as u64, &msg)
    }

    /// Writes an observation whose blobs are already stored (recovery).
    pub fn observation_msg(&mut self, msg: &ObservationMsg) -> Result<(), TraceError> {
        self.message(TOPIC_OBSERVATION, msg.step as u64, msg)
    }

    pub fn action(&mut self, step: u32, action: crate::core::action::Action) -> Result<(), TraceError> {
        self.message(TOPIC_ACTION, step as u64, &ActionMsg { step, action })
    }

    pub fn oracle(&mut self, msg: &OracleMsg) -> Result<(), TraceError> {
        self.message(TOPIC_ORACLE, msg.step as u64, msg)
    }

    pub fn step_record(&mut self, rec: &StepRecord) -> Result<(), TraceError> {
        self.message(TOPIC_STEP, rec.step as u64, rec)
    }

    /// Writes the footer and the summary section.
    pub fn finish(mut self, footer: &Footer) -> Result<(), TraceError> {
        self.message(TOPIC_FOOTER, footer.steps as u64, footer)?;
        let path = self.path.clone();
        let mut w = self.w.take().expect("open");
        w.finish().map_err(|e| werr(&path, e))?;
        Ok(())
    }
}
