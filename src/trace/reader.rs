//! Reading a trace back. A truncated file yields every message of its complete chunks and
//! is reported as partial; a corrupted chunk fails its CRC and is reported as such.

use crate::core::agent::StepRecord;
use crate::trace::schema::*;
use crate::trace::*;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, Clone)]
pub struct Trace {
    pub path: String,
    pub header: Header,
    pub observations: Vec<ObservationMsg>,
    pub actions: Vec<ActionMsg>,
    pub oracles: Vec<OracleMsg>,
    pub steps: Vec<StepRecord>,
    /// Blob id → (kind, bytes).
    pub blobs: BTreeMap<String, (String, Vec<u8>)>,
    pub footer: Option<Footer>,
    /// Why reading stopped early (truncation, CRC failure), if it did.
    pub damage: Option<String>,
    pub channel_counts: BTreeMap<String, u64>,
    pub file_bytes: u64,
}

impl Trace {
    /// Complete: a footer that says so, and nothing damaged.
    pub fn is_complete(&self) -> bool {
        self.damage.is_none() && self.footer.as_ref().is_some_and(|f| f.complete)
    }

    pub fn blob(&self, id: &str) -> Option<&[u8]> {
        self.blobs.get(id).map(|(_, b)| b.as_slice())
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
    let p = path.display().to_string();
    let buf = std::fs::read(path).map_err(|source| TraceError::Io { path: p.clone(), source })?;
    parse_trace(&p, &buf)
}

pub fn parse_trace(p: &str, buf: &[u8]) -> Result<Trace, TraceError> {
    // Chunk CRCs are checked, so a flipped byte is reported as corruption, by name.
    let stream = mcap::MessageStream::new_with_options(buf, mcap::read::Options::ValidateChunkCrcs.into())
        .map_err(|e| TraceError::Unreadable { path: p.into(), message: e.to_string() })?;
    let mut header = None;
    // The first failure in stream order (position, report).
    let mut first_failure: Option<(usize, String)> = None;
    let mut t = Parts { file_bytes: buf.len() as u64, ..Parts::default() };
    // Blobs are hashed after the stream is read, in parallel (they are most of the bytes).
    let mut blobs: Vec<(usize, u32, BlobMsg)> = Vec::new();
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
        // message that fails to decode (or a blob that fails its hash) is remembered and
        // reading goes on: the CRC error, when it comes, is the better diagnosis.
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
            TOPIC_BLOB => match rmp_serde::from_slice::<BlobMsg>(&m.data) {
                Ok(b) => blobs.push((pos, m.sequence, b)),
                Err(e) => fail("blob", e.to_string()),
            },
            TOPIC_FOOTER => match rmp_serde::from_slice(&m.data) {
                Ok(v) => t.footer = Some(v),
                Err(e) => fail("footer", e.to_string()),
            },
            _ => {}
        }
    }
    use rayon::prelude::*;
    let verified: Vec<bool> = blobs.par_iter().map(|(_, _, b)| crate::math::sha256_hex(&b.bytes) == b.sha256).collect();
    for ((pos, seq, b), ok) in blobs.into_iter().zip(verified) {
        if ok {
            t.blobs.insert(b.sha256, (b.kind, b.bytes));
        } else if first_failure.as_ref().is_none_or(|(p, _)| pos < *p) {
            first_failure =
                Some((pos, format!("message {seq} on {TOPIC_BLOB} (blob) is corrupt: blob {} does not hash to its id", b.sha256)));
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
    })
}

/// What parsing collects before the header is known.
#[derive(Default)]
struct Parts {
    observations: Vec<ObservationMsg>,
    actions: Vec<ActionMsg>,
    oracles: Vec<OracleMsg>,
    steps: Vec<StepRecord>,
    blobs: BTreeMap<String, (String, Vec<u8>)>,
    footer: Option<Footer>,
    damage: Option<String>,
    channel_counts: BTreeMap<String, u64>,
    file_bytes: u64,
}
