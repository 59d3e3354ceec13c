//! The answer layer: a trace's oracle answers served by request key ([`Answers`]), and
//! replay as an oracle [`Layer`] ([`ReplayLayer`]) — every request the trace holds is
//! answered from it; any other is a divergence, or, in fill mode, goes to the oracle
//! behind and is counted ([`Misses`]). It sits below both drivers that use it: the
//! replay (`run::replay`) and the recorder in fill mode (`run::record`).

use crate::oracle::key::diff;
use crate::oracle::layer::{Exchange, Layer, Request};
use crate::oracle::{Divergence, DivergenceKind, OracleKind};
use crate::run::Trace;
use crate::trace::schema::OracleMsg;
use serde_json::Value;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU32, Ordering};

/// The trace's oracle answers, indexed by request key. A key recorded more than once (a
/// failed call asked again: the episode's memo keeps only answers) is served in recorded
/// order, its last exchange from then on.
pub struct Answers<'t> {
    trace: &'t Trace,
    by_key: BTreeMap<&'t str, Vec<&'t OracleMsg>>,
    served: std::sync::Mutex<BTreeMap<&'t str, usize>>,
    step: &'t AtomicU32,
}

/// Why a recorded exchange holds no answer to serve.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NoAnswer {
    #[error("blob {0} is missing from the trace")]
    MissingBlob(String),
    /// The oracle failed when it was recorded: its error, as recorded.
    #[error("{0}")]
    Failed(String),
}

impl<'t> Answers<'t> {
    pub fn new(trace: &'t Trace, step: &'t AtomicU32) -> Self {
        let mut by_key: BTreeMap<&str, Vec<&OracleMsg>> = BTreeMap::new();
        for m in &trace.oracles {
            by_key.entry(m.key.as_str()).or_default().push(m);
        }
        Answers { trace, by_key, served: Default::default(), step }
    }

    /// The recorded answer's payload for a request key, or the recorded failure.
    pub(crate) fn lookup(&self, key: &str) -> Option<Result<&'t [u8], NoAnswer>> {
        let (&key, exchanges) = self.by_key.get_key_value(key)?;
        let mut served = self.served.lock().unwrap_or_else(|p| p.into_inner());
        let n = served.entry(key).or_insert(0);
        let m = exchanges[(*n).min(exchanges.len() - 1)];
        *n += 1;
        Some(match (&m.response, &m.error) {
            (Some(id), _) => self.trace.blob(id).ok_or_else(|| NoAnswer::MissingBlob(id.clone())),
            (None, e) => Err(NoAnswer::Failed(e.clone().unwrap_or_else(|| "recorded failure".into()))),
        })
    }

    /// The report for a request the trace does not hold: against the closest recorded
    /// request of the same oracle (same step first, then the nearest step).
    fn miss(&self, oracle: OracleKind, fields: Value) -> Box<Divergence> {
        let step = self.step.load(Ordering::Relaxed);
        let closest = self
            .trace
            .oracles
            .iter()
            .filter(|m| m.oracle == oracle)
            .min_by_key(|m| (m.step.abs_diff(step), diff(&m.request, &fields).len(), m.step));
        let (recorded, differing_fields) = match closest {
            Some(m) => (m.request.clone(), diff(&m.request, &fields)),
            None => (Value::Null, Vec::new()),
        };
        Box::new(Divergence {
            episode: self.trace.header.episode.id.clone(),
            step,
            kind: DivergenceKind::Oracle(oracle),
            recorded,
            now: fields,
            differing_fields,
        })
    }
}

/// Replay as a [`Layer`]: a request the trace holds is answered from it (its recorded
/// failure too); any other is a divergence — or, in fill mode, goes to the inner oracle
/// and is counted as a miss.
pub struct ReplayLayer<'t> {
    answers: Answers<'t>,
    fill: bool,
    /// Misses per oracle, by [`OracleKind::index`].
    misses: [AtomicU32; 4],
}

/// Requests a fill sent to the oracles because the trace lacked them, per oracle (by
/// [`crate::oracle::OracleKind::index`]): a VLM server's log counts only the first.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Misses(pub [u32; 4]);

impl Misses {
    pub fn total(&self) -> u32 {
        self.0.iter().sum()
    }
    pub fn add(&mut self, other: &Misses) {
        for (a, b) in self.0.iter_mut().zip(other.0) {
            *a += b;
        }
    }
    /// `{"vlm": 860, "detector": 670, …}` (every oracle).
    pub fn to_json(&self) -> serde_json::Value {
        crate::oracle::OracleKind::ALL.iter().map(|k| (k.as_str().to_string(), serde_json::Value::from(self.0[k.index()]))).collect()
    }
}

impl std::fmt::Display for Misses {
    /// "1530 (vlm 860, detector 670)": the total, then each oracle that was asked.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let parts: Vec<String> = crate::oracle::OracleKind::ALL
            .iter()
            .filter(|k| self.0[k.index()] > 0)
            .map(|k| format!("{} {}", k.as_str(), self.0[k.index()]))
            .collect();
        if parts.is_empty() {
            write!(f, "0")
        } else {
            write!(f, "{} ({})", self.total(), parts.join(", "))
        }
    }
}

impl<'t> ReplayLayer<'t> {
    /// Never calls through: a miss is a divergence.
    pub fn replay(answers: Answers<'t>) -> Self {
        ReplayLayer { answers, fill: false, misses: Default::default() }
    }
    /// Calls through for what the trace lacks (fill mode).
    pub fn fill(answers: Answers<'t>) -> Self {
        ReplayLayer { answers, fill: true, misses: Default::default() }
    }
    /// Requests answered by the inner oracles (fill mode), per oracle.
    pub fn misses(&self) -> Misses {
        Misses(std::array::from_fn(|k| self.misses[k].load(Ordering::Relaxed)))
    }
}

impl Layer for ReplayLayer<'_> {
    fn around<X: Exchange>(&self, req: &Request, call: impl FnOnce() -> Result<X::Answer, X::Error>) -> Result<X::Answer, X::Error> {
        match self.answers.lookup(&req.key) {
            Some(Ok(bytes)) => X::decode(bytes),
            Some(Err(e)) => Err(X::recorded_failure(e.to_string())),
            None if self.fill => {
                self.misses[X::KIND.index()].fetch_add(1, Ordering::Relaxed);
                call()
            }
            None => Err(X::diverged(self.answers.miss(X::KIND, req.fields.clone()))),
        }
    }
}
