//! `histnav inspect` and `histnav diff`: what a trace holds, and where two traces part.

use crate::trace::reader::{FrameCursor, Trace};
use crate::trace::schema::{Footer, RunMeta};
use crate::trace::writer::TraceWriter;
use crate::trace::TraceError;
use serde::Serialize;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write;
use std::path::Path;

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub path: String,
    pub status: String,
    pub episode: String,
    pub policy: String,
    pub target: String,
    pub steps: usize,
    pub file_bytes: u64,
    pub channels: BTreeMap<String, u64>,
    pub blobs: usize,
    /// Stored bytes per step by payload kind (rgb_u8, depth_f32le, vlm_reply_utf8, …).
    pub bytes_per_step: BTreeMap<String, f64>,
    pub models: BTreeMap<String, BTreeSet<String>>,
    pub prompt_sha256: BTreeSet<String>,
    /// Oracle latency in microseconds: (calls, median, max).
    pub latency_us: BTreeMap<String, (usize, u64, u64)>,
    pub result: Option<Value>,
    /// sha256 over everything the trace records but the git revision it was made at
    /// ([`content_sha256`]): equal for two recordings of the same content.
    pub content_sha256: Option<String>,
}

pub fn report<M: RunMeta>(t: &Trace<M>) -> Report {
    let steps = t.steps.len();
    let mut kinds: BTreeMap<String, u64> = BTreeMap::new();
    for b in t.blobs.values() {
        *kinds.entry(b.kind.clone()).or_insert(0) += b.len as u64;
    }
    let bytes_per_step = kinds.into_iter().map(|(k, b)| (k, b as f64 / steps.max(1) as f64)).collect();
    let mut models: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut prompt_sha256 = BTreeSet::new();
    let mut lat: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    for m in &t.oracles {
        if let Some(model) = m.request.get("model").and_then(|v| v.as_str()) {
            models.entry(m.oracle.to_string()).or_default().insert(model.to_string());
        }
        if let Some(sha) = m.request.get("template_sha256").and_then(|v| v.as_str()) {
            prompt_sha256.insert(sha.to_string());
        }
        lat.entry(m.oracle.to_string()).or_default().push(m.latency_us);
    }
    let latency_us = lat
        .into_iter()
        .map(|(k, mut v)| {
            v.sort_unstable();
            let n = v.len();
            (k, (n, v[n / 2], *v.last().unwrap_or(&0)))
        })
        .collect();
    let status = match t.incompleteness() {
        None => "complete".to_string(),
        Some(why) => format!("PARTIAL: {why}"),
    };
    Report {
        path: t.path.clone(),
        status,
        episode: M::episode_id(&t.header.episode).to_string(),
        policy: M::policy(&t.header.config),
        target: M::episode_target(&t.header.episode),
        steps,
        file_bytes: t.file_bytes,
        channels: t.channel_counts.clone(),
        blobs: t.blobs.len(),
        bytes_per_step,
        models,
        prompt_sha256,
        latency_us,
        result: t.footer.as_ref().and_then(|f| f.result.as_ref()).map(|r| serde_json::to_value(r).unwrap_or(Value::Null)),
        // Only for a file a verified read found intact: the mcap crate's message stream is not
        // made for damaged input (a fuzzed file aborted it).
        content_sha256: (t.options.verify_frames && t.damage.is_none()).then(|| content_sha256::<M>(t.file_bytes()).ok()).flatten(),
    }
}

/// sha256 over every message of a trace file in order (topic, log time, payload), the
/// header's git revision and the oracle exchanges' wall-clock latencies left out: the
/// recorded content, whatever commit recorded it and however long its live calls took.
/// (Attachments and metadata repeat what the header holds.) Two traces with the same
/// content have the same digest, so re-recording can keep an unchanged trace's bytes, and
/// two live recordings of the same answers compare equal (`--threads`, `--vlm-concurrency`).
pub fn content_sha256<M: RunMeta>(file: &[u8]) -> Result<String, ContentError> {
    use sha2::Digest;
    let mut h = sha2::Sha256::new();
    for m in mcap::MessageStream::new(file)? {
        let m = m?;
        let data = if m.channel.topic == crate::trace::TOPIC_HEADER {
            let mut header: crate::trace::schema::Header<M> = rmp_serde::from_slice(&m.data)?;
            header.git_revision.clear();
            rmp_serde::to_vec_named(&header)?
        } else if m.channel.topic == crate::trace::TOPIC_ORACLE {
            let mut x: crate::trace::schema::OracleMsg = rmp_serde::from_slice(&m.data)?;
            x.latency_us = 0;
            rmp_serde::to_vec_named(&x)?
        } else {
            m.data.to_vec()
        };
        for part in [m.channel.topic.as_bytes(), &m.log_time.to_le_bytes(), &(data.len() as u64).to_le_bytes(), &data] {
            h.update(part);
        }
    }
    Ok(hex::encode(h.finalize()))
}

/// Why a trace's content digest could not be taken (a damaged file).
#[derive(Debug, thiserror::Error)]
pub enum ContentError {
    #[error("not readable as MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("a header or oracle message that does not decode: {0}")]
    Decode(#[from] rmp_serde::decode::Error),
    #[error("a header or oracle message that does not encode again: {0}")]
    Encode(#[from] rmp_serde::encode::Error),
}

pub fn render_report(r: &Report) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "{}", r.path);
    let _ = writeln!(o, "  status      {}", r.status);
    let _ = writeln!(o, "  episode     {} (target {}, policy {})", r.episode, r.target, r.policy);
    let _ = writeln!(o, "  steps       {}", r.steps);
    let _ = writeln!(o, "  file        {} bytes ({:.0} bytes/step)", r.file_bytes, r.file_bytes as f64 / r.steps.max(1) as f64);
    let _ = writeln!(o, "  channels");
    for (k, v) in &r.channels {
        let _ = writeln!(o, "    {k:<28} {v} messages");
    }
    let _ = writeln!(o, "  blobs       {} (stored once each)", r.blobs);
    let _ = writeln!(o, "  bytes/step by kind (uncompressed)");
    for (k, v) in &r.bytes_per_step {
        let _ = writeln!(o, "    {k:<28} {v:.0}");
    }
    for (k, v) in &r.models {
        let _ = writeln!(o, "  {k:<11} {}", v.iter().cloned().collect::<Vec<_>>().join(", "));
    }
    let _ = writeln!(o, "  prompts     {}", r.prompt_sha256.iter().cloned().collect::<Vec<_>>().join(", "));
    for (k, (n, med, max)) in &r.latency_us {
        let _ = writeln!(o, "  latency     {k}: {n} calls, median {med} µs, max {max} µs");
    }
    if let Some(c) = &r.content_sha256 {
        let _ = writeln!(o, "  content     {c} (sha256 of everything recorded but the git revision)");
    }
    match &r.result {
        Some(res) => {
            let _ = writeln!(
                o,
                "  result      success {} spl {} steps {} final hash {}",
                res["success"],
                res["spl"],
                res["steps"],
                res["final_hash"].as_str().unwrap_or("")
            );
        }
        None => {
            let _ = writeln!(o, "  result      none");
        }
    }
    o
}

/// What [`recover`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Recovered {
    /// Steps written: the longest run from the first step in which every step has its
    /// record, its observation's RGB and depth frames and every oracle answer.
    pub steps: usize,
    /// Steps the trace says it had (its footer), if it says.
    pub of: Option<u32>,
    /// Why the copy ends where it ends, when steps were readable beyond it.
    pub stopped: Option<String>,
    /// Semantic frames left out (damaged): only simulated oracles read them.
    pub semantic_left_out: usize,
    /// Whether the footer's result was readable and kept.
    pub result_kept: bool,
}

/// Writes what a damaged or unfinished trace still holds into a new, valid file. Read it
/// with [`ReadOptions::salvage`](crate::trace::reader::ReadOptions::salvage), so a damaged
/// chunk costs only what it held: the copy keeps every step up to the first one that lost
/// something a replay needs (a step record, an RGB or depth frame, an oracle's answer, or a
/// message of the step's topics the sequence numbers show missing). A semantic frame that
/// was lost is left out of its observation. A readable footer's result and measures are
/// kept; the copy still says it is incomplete (`complete: false`, the reason in `error`), so
/// replay reports it as partial.
pub fn recover<M: RunMeta>(t: &Trace<M>, out: &Path) -> Result<Recovered, TraceError> {
    use crate::trace::{TOPIC_ACTION, TOPIC_OBSERVATION, TOPIC_ORACLE, TOPIC_STEP};
    let unbroken = |topic: &str| t.salvage.as_ref().and_then(|s| s.unbroken.get(topic).copied());
    // Messages of a topic after its first missing one are not trusted: the step before the
    // last trusted message of a topic is the last step it is known to hold whole.
    let trusted = |topic: &str, len: usize| unbroken(topic).map_or(len, |n| n.min(len));
    let observations = &t.observations[..trusted(TOPIC_OBSERVATION, t.observations.len())];
    let oracles = &t.oracles[..trusted(TOPIC_ORACLE, t.oracles.len())];
    let actions = &t.actions[..trusted(TOPIC_ACTION, t.actions.len())];
    let steps = &t.steps[..trusted(TOPIC_STEP, t.steps.len())];
    let mut whole_before = u32::MAX;
    for (topic, last) in [
        (TOPIC_OBSERVATION, observations.last().map(|o| o.step)),
        (TOPIC_ORACLE, oracles.last().map(|m| m.step)),
        (TOPIC_ACTION, actions.last().map(|a| a.step)),
    ] {
        if unbroken(topic).is_some() {
            whole_before = whole_before.min(last.unwrap_or(0));
        }
    }
    let mut w = TraceWriter::create(out, &t.header)?;
    let mut frames = FrameCursor::new(t, true)?;
    let mut obs = observations.iter().peekable();
    let mut acts = actions.iter().peekable();
    let mut ors = oracles.iter().peekable();
    let (mut written, mut stopped, mut semantic_left_out) = (0usize, None, 0usize);
    'steps: for (i, s) in steps.iter().enumerate() {
        if s.step >= whole_before {
            stopped = Some(format!("messages of step {} and later were lost in a damaged chunk", s.step));
            break;
        }
        if i > 0 && s.step != steps[i - 1].step + 1 {
            stopped = Some(format!("the record of step {} was lost", steps[i - 1].step + 1));
            break;
        }
        // Everything the step needs, fetched before any of it is written.
        let mut pending_obs = Vec::new();
        while let Some(o) = obs.next_if(|o| o.step <= s.step) {
            let rgb = frames.fetch(&o.rgb);
            let depth = frames.fetch(&o.depth);
            let (Ok(rgb), Ok(depth)) = (rgb, depth) else {
                stopped = Some(format!("a frame of step {} was lost", o.step));
                break 'steps;
            };
            let semantic = match o.semantic.as_ref().map(|id| frames.fetch(id)) {
                Some(Ok(b)) => Some(b),
                Some(Err(_)) => {
                    semantic_left_out += 1;
                    None
                }
                None => None,
            };
            pending_obs.push((o, rgb, depth, semantic));
        }
        let mut pending_oracles = Vec::new();
        while let Some(m) = ors.next_if(|m| m.step <= s.step) {
            let answer = match &m.response {
                None => None,
                Some(id) => match t.blobs.get(id).map(|b| (b.kind.clone(), frames.fetch(id))) {
                    Some((kind, Ok(bytes))) => Some((kind, bytes)),
                    _ => {
                        stopped = Some(format!("an oracle answer of step {} was lost", m.step));
                        break 'steps;
                    }
                },
            };
            pending_oracles.push((m, answer));
        }
        for (o, rgb, depth, semantic) in pending_obs {
            w.blob(o.step, "rgb_u8", rgb)?;
            w.blob(o.step, "depth_f32le", depth)?;
            let mut msg = o.clone();
            match semantic {
                Some(b) => {
                    w.blob(o.step, "semantic_u32le", b)?;
                }
                None => msg.semantic = None,
            }
            w.observation_msg(&msg)?;
        }
        for (m, answer) in pending_oracles {
            if let Some((kind, bytes)) = answer {
                w.blob(m.step, &kind, bytes)?;
            }
            w.oracle(m)?;
        }
        w.step_record(s)?;
        if let Some(a) = acts.next_if(|a| a.step <= s.step) {
            w.action(a.step, a.action)?;
        }
        written += 1;
    }
    let why = t.incompleteness().unwrap_or_else(|| "recovered copy".into());
    let of = t.footer.as_ref().map(|f| f.steps);
    let result_kept = t.footer.as_ref().is_some_and(|f| f.result.is_some());
    let mut error = format!("recovered {written} steps");
    if let Some(n) = of {
        error.push_str(&format!(" of {n}"));
    }
    if result_kept {
        error.push_str("; the result is the original recording's");
    }
    w.finish(&Footer::<M> {
        complete: false,
        steps: written as u32,
        final_hash: steps.get(written.wrapping_sub(1)).map(|s| s.hash.clone()).unwrap_or_default(),
        result: t.footer.as_ref().and_then(|f| f.result.clone()),
        measures: t.footer.as_ref().and_then(|f| f.measures),
        error: Some(format!("{error}: {why}")),
        top_down: t.footer.as_ref().and_then(|f| f.top_down.clone()),
    })?;
    Ok(Recovered { steps: written, of, stopped, semantic_left_out, result_kept })
}

/// The first step where two traces differ, field by field.
#[derive(Debug, Clone, Serialize)]
pub struct TraceDiff {
    pub step: Option<u32>,
    /// (field, left, right); step fields are named by their path (`vlm.0.scores.go_forward`).
    pub rows: Vec<(String, String, String)>,
}

/// A field's value as a row shows it.
fn cell(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

pub fn diff<M: RunMeta>(a: &Trace<M>, b: &Trace<M>) -> Option<TraceDiff> {
    let mut rows = Vec::new();
    let mut fields = Vec::new();
    let ha = serde_json::to_value(&a.header.config).unwrap_or(Value::Null);
    let hb = serde_json::to_value(&b.header.config).unwrap_or(Value::Null);
    crate::oracle::key::leaf_diff("config", &ha, &hb, &mut fields);
    let ea = serde_json::to_value(&a.header.episode).unwrap_or(Value::Null);
    let eb = serde_json::to_value(&b.header.episode).unwrap_or(Value::Null);
    crate::oracle::key::leaf_diff("episode", &ea, &eb, &mut fields);
    for d in fields {
        rows.push((d.field, cell(&d.recorded), cell(&d.now)));
    }
    if a.header.prompts != b.header.prompts {
        rows.push(("prompts".into(), a.header.prompts.action_scores.sha256.clone(), b.header.prompts.action_scores.sha256.clone()));
    }
    // The hash chain starts from the configuration: when the headers differ every link
    // does, so a step differs only where something besides its hash does.
    let headers_differ = !rows.is_empty();
    let n = a.steps.len().max(b.steps.len());
    for i in 0..n {
        let (sa, sb) = (a.steps.get(i), b.steps.get(i));
        let step = i as u32;
        let obs = |t: &Trace<M>| {
            t.observations.iter().find(|o| o.step == step).map(|o| {
                format!(
                    "rgb {} depth {} pose ({:.3}, {:.3}, {:.3})",
                    o.rgb.get(..12).unwrap_or(&o.rgb),
                    o.depth.get(..12).unwrap_or(&o.depth),
                    o.odometry.x,
                    o.odometry.y,
                    o.odometry.yaw
                )
            })
        };
        let replies = |t: &Trace<M>| {
            t.oracles
                .iter()
                .filter(|m| m.step == step)
                .map(|m| format!("{}:{}", m.oracle, m.response.as_deref().map_or("error", |r| r.get(..12).unwrap_or(r))))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let mut step_rows = Vec::new();
        let (oa, ob) = (obs(a), obs(b));
        if oa != ob {
            step_rows.push(("observation".to_string(), oa.unwrap_or("-".into()), ob.unwrap_or("-".into())));
        }
        let (ra, rb) = (replies(a), replies(b));
        if ra != rb {
            step_rows.push(("oracle replies".to_string(), ra, rb));
        }
        match (sa, sb) {
            (Some(x), Some(y)) if x.hash != y.hash => {
                let (vx, vy) = (serde_json::to_value(x).unwrap_or(Value::Null), serde_json::to_value(y).unwrap_or(Value::Null));
                let mut fields = Vec::new();
                crate::oracle::key::leaf_diff("", &vx, &vy, &mut fields);
                for d in fields.into_iter().filter(|d| d.field != ".hash") {
                    step_rows.push((d.field.trim_start_matches('.').to_string(), cell(&d.recorded), cell(&d.now)));
                }
                if step_rows.is_empty() && !headers_differ {
                    step_rows.push(("hash".into(), x.hash.clone(), y.hash.clone()));
                }
            }
            (Some(_), None) => step_rows.push(("step".into(), "present".into(), "trace ended".into())),
            (None, Some(_)) => step_rows.push(("step".into(), "trace ended".into(), "present".into())),
            _ => {}
        }
        if !step_rows.is_empty() {
            rows.extend(step_rows);
            return Some(TraceDiff { step: Some(step), rows });
        }
    }
    (!rows.is_empty()).then_some(TraceDiff { step: None, rows })
}

pub fn render_diff(a: &str, b: &str, d: &Option<TraceDiff>) -> String {
    let mut o = String::new();
    match d {
        None => {
            let _ = writeln!(o, "no difference: every step, observation, oracle reply and state hash is identical");
        }
        Some(d) => {
            match d.step {
                Some(s) => {
                    let _ = writeln!(o, "first difference at step {s}");
                }
                None => {
                    let _ = writeln!(o, "the headers differ; every step's decisions are identical");
                }
            }
            let fw = d.rows.iter().map(|r| r.0.chars().count()).max().unwrap_or(0).max(5);
            let _ = writeln!(o, "{:<fw$} | {:<50} | {}", "field", a, b);
            for (f, x, y) in &d.rows {
                // One line a row: line breaks inside a value (a reply) shown as ⏎.
                let (x, y) = shown_pair(&x.replace('\n', "⏎"), &y.replace('\n', "⏎"), 50);
                let _ = writeln!(o, "{f:<fw$} | {:<50} | {}", x, y);
            }
        }
    }
    o
}

/// Two values cut to `width` characters each so that the part where they first differ
/// shows on both sides (a common beginning becomes `…`).
fn shown_pair(a: &str, b: &str, width: usize) -> (String, String) {
    let (ca, cb): (Vec<char>, Vec<char>) = (a.chars().collect(), b.chars().collect());
    if ca.len() <= width && cb.len() <= width {
        return (a.to_string(), b.to_string());
    }
    let first = ca.iter().zip(&cb).position(|(x, y)| x != y).unwrap_or(ca.len().min(cb.len()));
    let from = first.saturating_sub(width / 3);
    let cut = |c: &[char]| {
        let start = from.min(c.len());
        let body: String = c[start..].iter().take(width - 2).collect();
        let more = c.len() > start + width - 2;
        format!("{}{body}{}", if start > 0 { "…" } else { "" }, if more { "…" } else { "" })
    };
    (cut(&ca), cut(&cb))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_sides_show_where_they_differ() {
        let a = format!("{}A-then-more-text", "x".repeat(80));
        let b = format!("{}B-then-more-text", "x".repeat(80));
        let (x, y) = shown_pair(&a, &b, 50);
        assert_ne!(x, y);
        assert!(x.contains("A-then") && y.contains("B-then"), "{x} | {y}");
        assert!(x.chars().count() <= 50 && y.chars().count() <= 50);
        assert_eq!(shown_pair("short", "other", 50), ("short".to_string(), "other".to_string()));
    }
}
