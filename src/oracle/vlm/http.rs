//! The live VLM: an OpenAI-compatible chat-completions client (vLLM, SGLang, llama.cpp's
//! server and Ollama's `/v1` all serve LLaVA-1.6 this way).
//!
//! One request per query: `POST {base}/chat/completions` with one user message holding the
//! request's images, each a `data:image/png;base64,…` URL (a deterministic PNG of the raw
//! pixels), then the prompt text, and every sampling parameter explicit. The API key comes from
//! `HISTNAV_API_KEY` and is sent as `Authorization: Bearer …`; it is never written to a
//! trace, a log, an error or a result (errors name the endpoint, never the key).
//!
//! Faults: connect and total timeouts; 429, 5xx, connection errors and timeouts are retried
//! with exponential backoff and jitter from a seeded generator (so retry timing is
//! reproducible, though it never affects results); other 4xx, invalid JSON and empty
//! `choices` fail at once with a clear error. A bounded number of requests is in flight
//! across all episodes of a run (`--vlm-concurrency`). A finished episode's HTTP client
//! (its root certificates loaded, its connection open) serves the next episode's.

use crate::oracle::vlm::{Vlm, VlmError, VlmReply, VlmRequest};
use base64::Engine;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

pub const API_KEY_ENV: &str = "HISTNAV_API_KEY";

/// The API key, from [`API_KEY_ENV`] (none when unset or empty): the one place it is read.
/// It goes into a request's header only, never into a trace, a log or an error text.
pub fn api_key() -> Option<String> {
    std::env::var(API_KEY_ENV).ok().filter(|k| !k.is_empty())
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HttpVlmConfig {
    /// OpenAI-compatible base URL, e.g. `http://127.0.0.1:8000/v1`.
    pub base_url: String,
    pub model: String,
    pub connect_timeout_ms: u64,
    pub timeout_ms: u64,
    /// Retries after the first attempt.
    pub retries: u32,
    pub backoff_base_ms: u64,
    pub backoff_max_ms: u64,
    /// The most requests in flight at once, across the run's episodes. Operational, like
    /// `--threads`: it decides when a request is sent, never what, so it is not part of a
    /// recorded configuration (traces and results are the same for any value; a trace
    /// that still carries it reads as before). While recording, a server that batches
    /// may answer differently in a larger batch: docs/live.md says how to make it not.
    #[serde(default = "default_concurrency", skip_serializing)]
    pub concurrency: usize,
    /// The largest response body read (an operational limit: recorded only when it is not
    /// the default, so it never changes a configuration's bytes).
    #[serde(default = "default_max_reply_bytes", skip_serializing_if = "is_default_max_reply_bytes")]
    pub max_reply_bytes: u64,
}

fn default_concurrency() -> usize {
    HttpVlmConfig::DEFAULT_CONCURRENCY
}

fn default_max_reply_bytes() -> u64 {
    MAX_REPLY_BYTES
}

fn is_default_max_reply_bytes(n: &u64) -> bool {
    *n == MAX_REPLY_BYTES
}

impl HttpVlmConfig {
    /// The defaults (the CLI's `--vlm-*` options take theirs from here).
    pub const DEFAULT_CONNECT_TIMEOUT_MS: u64 = 5_000;
    pub const DEFAULT_TIMEOUT_MS: u64 = 120_000;
    pub const DEFAULT_RETRIES: u32 = 4;
    pub const DEFAULT_CONCURRENCY: usize = 4;

    pub fn new(base_url: &str, model: &str) -> Self {
        HttpVlmConfig {
            base_url: base_url.trim_end_matches('/').to_string(),
            model: model.to_string(),
            connect_timeout_ms: Self::DEFAULT_CONNECT_TIMEOUT_MS,
            timeout_ms: Self::DEFAULT_TIMEOUT_MS,
            retries: Self::DEFAULT_RETRIES,
            backoff_base_ms: 500,
            backoff_max_ms: 20_000,
            concurrency: Self::DEFAULT_CONCURRENCY,
            max_reply_bytes: MAX_REPLY_BYTES,
        }
    }
}

/// A counting semaphore shared by every episode's client.
#[derive(Debug, Default)]
pub struct InFlight {
    count: Mutex<usize>,
    freed: Condvar,
}

impl InFlight {
    fn acquire(&self, limit: usize) -> InFlightGuard<'_> {
        let mut n = self.count.lock().unwrap_or_else(|p| p.into_inner());
        while *n >= limit.max(1) {
            n = self.freed.wait(n).unwrap_or_else(|p| p.into_inner());
        }
        *n += 1;
        InFlightGuard(self)
    }
}

struct InFlightGuard<'a>(&'a InFlight);

impl Drop for InFlightGuard<'_> {
    fn drop(&mut self) {
        let mut n = self.0.count.lock().unwrap_or_else(|p| p.into_inner());
        *n -= 1;
        self.0.freed.notify_one();
    }
}

pub struct HttpVlm {
    cfg: HttpVlmConfig,
    key: Option<String>,
    client: reqwest::blocking::Client,
    rng: ChaCha8Rng,
    in_flight: Arc<InFlight>,
    /// The wait a 429 or 503 asked for (`Retry-After`, in seconds), for the next retry.
    retry_after: std::cell::Cell<Option<Duration>>,
}

/// Deterministic PNG of a frame's RGB pixels. PNG is lossless, so the server decodes the
/// very pixels the request key hashes, whatever the compression or filter; the fast mode
/// (fdeflate) is chosen because zlib's deflate was most of the client's CPU per request:
/// ≈ 10 ms of ≈ 11 at 640×480 (`cargo bench --bench live`, docs/performance.md), for a
/// PNG of 48 KiB instead of 33. One fixed filter, Paeth, instead of the default adaptive
/// choice per row: the adaptive filter tries every filter on every row, and on rendered
/// frames Paeth alone compresses as well — at 640×480 in ≈ 0.72× the time, for the same
/// 48 KiB (Up is faster still, but 74 KiB; docs/performance.md, the live client).
pub fn png_data_url(width: u32, height: u32, rgb: &[u8]) -> Result<String, png::EncodingError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        enc.set_filter(png::Filter::Paeth);
        let mut w = enc.write_header()?;
        w.write_image_data(rgb)?;
    }
    Ok(format!("data:image/png;base64,{}", base64::engine::general_purpose::STANDARD.encode(&out)))
}

/// The placeholder string an image's data URL replaces in the serialized body.
fn image_slot(k: usize) -> String {
    format!("\u{1}histnav-image-{k}\u{1}")
}

/// `json` with each image placeholder (serialized as `"\u0001histnav-image-K\u0001"`)
/// replaced by its data URL, unescaped: a data URL is `data:image/png;base64,` and base64
/// characters, none of which JSON escapes, so the result is the JSON serde would write —
/// without scanning a megabyte of base64 for characters to escape (a 640×480 image's URL
/// is 1.2 MB).
fn splice_images(json: &str, urls: &[String]) -> String {
    let mut out = String::with_capacity(json.len() + urls.iter().map(String::len).sum::<usize>());
    let mut rest = json;
    for (k, url) in urls.iter().enumerate() {
        let slot = format!("\\u0001histnav-image-{k}\\u0001");
        match rest.find(&slot) {
            Some(i) => {
                out.push_str(&rest[..i]);
                out.push_str(url);
                rest = &rest[i + slot.len()..];
            }
            None => break,
        }
    }
    out.push_str(rest);
    out
}

/// `text` with every form of `secret` a server may echo replaced by `[redacted]`: as it
/// is, JSON-escaped (`/` as `\/`, and serde_json's escapes), and percent-encoded (upper
/// or lower case hex). Run on a whole text before any of it is cut for a message: a cut
/// first could leave all but the last characters of a key.
pub fn scrub_secret(mut text: String, secret: &str) -> String {
    if secret.is_empty() {
        return text;
    }
    let json = serde_json::to_string(secret).unwrap_or_default();
    let json = json.trim_matches('"').to_string();
    let mut forms = vec![secret.to_string(), secret.replace('/', "\\/"), json.clone(), json.replace('/', "\\/")];
    let percent = |upper: bool| -> String {
        secret
            .bytes()
            .map(|b| match b {
                b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' => (b as char).to_string(),
                b if upper => format!("%{b:02X}"),
                b => format!("%{b:02x}"),
            })
            .collect()
    };
    forms.push(percent(true));
    forms.push(percent(false));
    // Longest first, so a form that contains another is replaced whole.
    forms.sort_by_key(|f| std::cmp::Reverse(f.len()));
    forms.dedup();
    for f in forms {
        if text.contains(&f) {
            text = text.replace(&f, "[redacted]");
        }
    }
    text
}

/// The message of an attempt given up because a stop was asked for.
const STOPPED: &str = "given up: a stop was asked for";

/// The longest `Retry-After` a server's 429 or 503 is granted (and never more than one
/// request's timeout).
pub const MAX_RETRY_AFTER: Duration = Duration::from_secs(60);

/// The largest response body read from a server by default (a reply is a few hundred
/// bytes; `--vlm-max-reply-bytes` sets another cap).
pub const MAX_REPLY_BYTES: u64 = 1 << 20;

/// Whether a base URL carries credentials (`http://user:secret@host/…`): refused, so a
/// secret can never reach a trace header or a results file; the key belongs in
/// `HISTNAV_API_KEY`, sent as a header.
pub fn has_credentials(url: &str) -> bool {
    // A query parameter named like a secret (`?api_key=…`, `?token=…`) is credentials too.
    let secret_name = |n: &str| {
        let n = n.to_ascii_lowercase();
        ["key", "token", "secret", "password", "passwd", "auth", "sig", "credential"].iter().any(|w| n.contains(w))
    };
    reqwest::Url::parse(url)
        .is_ok_and(|u| !u.username().is_empty() || u.password().is_some() || u.query_pairs().any(|(name, _)| secret_name(&name)))
}

/// reqwest's TLS is rustls built without a crypto provider of its own (Cargo.toml says
/// why): ring is made the process's default before the first client, once. A provider a
/// program embedding histnav installed first is kept (`install_default` then fails, and
/// that is fine).
fn install_tls_provider() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // Deprecated since rustls 0.23.48 only because ring has no post-quantum key
        // exchange; classical TLS 1.2/1.3 to a VLM server is what we need, and the
        // post-quantum provider (aws-lc) is the slow C build this avoids.
        #[allow(deprecated)]
        let _ = rustls::crypto::ring::default_provider().install_default();
    });
}

/// The timeouts a client was built with (connect, total; ms): what a request's must match.
type ClientTimeouts = (u64, u64);

/// The process's HTTP clients, one per pair of timeouts: every [`HttpVlm`] with the same
/// timeouts sends through the same `reqwest` client — its one runtime thread and its pool
/// of keep-alive connections — as `reqwest` advises (a client is a handle to both;
/// cloning it shares them). Building one loads and parses the system's root certificates
/// and starts its runtime thread, ≈ 7 ms of CPU (docs/performance.md, the live client):
/// built per episode, the first K episodes of a run with K requests in flight built K of
/// them at once, on the two CPU slots, before their first requests could go out. A client
/// holds no key (the key goes into each request's header) and nothing a request's bytes
/// depend on, so sharing it changes no request, reply, trace or result. A request waits
/// on its own reply only; the runtime thread does every request's socket I/O, well under
/// a millisecond of it each.
static CLIENTS: Mutex<Vec<(ClientTimeouts, reqwest::blocking::Client)>> = Mutex::new(Vec::new());

/// At most this many pairs of timeouts keep a client (a run has one; a process that
/// makes more gets a client of its own for each further pair, dropped with its `HttpVlm`).
const SHARED_CLIENTS_KEPT: usize = 64;

/// The process's client built with `cfg`'s timeouts, built on first use.
fn shared_client(cfg: &HttpVlmConfig) -> Result<reqwest::blocking::Client, VlmError> {
    let timeouts = (cfg.connect_timeout_ms, cfg.timeout_ms);
    // A panic elsewhere while holding the list leaves it whole (a push at most). Held
    // while a client is built, so two episodes starting together build one.
    let mut clients = CLIENTS.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some((_, client)) = clients.iter().find(|(t, _)| *t == timeouts) {
        return Ok(client.clone());
    }
    install_tls_provider();
    let client = reqwest::blocking::Client::builder()
        .connect_timeout(Duration::from_millis(cfg.connect_timeout_ms))
        .timeout(Duration::from_millis(cfg.timeout_ms))
        .build()
        .map_err(|e| VlmError::Failed { endpoint: cfg.base_url.clone(), message: format!("cannot build the HTTP client: {e}") })?;
    if clients.len() < SHARED_CLIENTS_KEPT {
        clients.push((timeouts, client.clone()));
    }
    Ok(client)
}

impl HttpVlm {
    pub fn new(cfg: HttpVlmConfig, key: Option<String>, seed: u64, in_flight: Arc<InFlight>) -> Result<Self, VlmError> {
        if has_credentials(&cfg.base_url) {
            return Err(VlmError::Failed {
                endpoint: "the configured VLM URL".into(),
                message: format!("the URL carries credentials: remove them and put the key in {API_KEY_ENV}"),
            });
        }
        let client = shared_client(&cfg)?;
        Ok(HttpVlm { cfg, key, client, rng: ChaCha8Rng::seed_from_u64(seed ^ 0x6874_7470), in_flight, retry_after: Default::default() })
    }

    /// One cheap request before any episode (`GET {base}/models`): the server is there
    /// if it answers at all (any status; some servers have no `/models`). A transport
    /// failure — nothing listening, a timeout — is the error, scrubbed of the key.
    pub fn preflight(&self) -> Result<(), VlmError> {
        let mut rb = self.client.get(format!("{}/models", self.cfg.base_url));
        if let Some(k) = &self.key {
            rb = rb.bearer_auth(k);
        }
        match rb.send() {
            Ok(_) => Ok(()),
            Err(e) => Err(VlmError::Failed { endpoint: self.cfg.base_url.clone(), message: self.scrub(describe_transport(&e, &self.cfg)) }),
        }
    }

    fn endpoint(&self) -> String {
        format!("{}/chat/completions", self.cfg.base_url)
    }

    /// The chat-completions body, serialized once for every attempt: built from
    /// [`VlmRequest::wire`] alone. The images come before the text, the order LLaVA-1.6's
    /// chat template puts them in.
    fn body(&self, req: &VlmRequest) -> Result<Vec<u8>, VlmError> {
        let req = req.wire();
        let mut urls = Vec::with_capacity(req.images.len());
        let mut content = Vec::with_capacity(req.images.len() + 1);
        for (k, f) in req.images.iter().enumerate() {
            urls.push(png_data_url(f.width, f.height, &f.rgb).map_err(|e| self.fail(format!("cannot encode the image: {e}")))?);
            content.push(serde_json::json!({"type": "image_url", "image_url": {"url": image_slot(k)}}));
        }
        content.push(serde_json::json!({"type": "text", "text": req.prompt}));
        let v = serde_json::json!({
            "model": req.model,
            "messages": [{"role": "user", "content": content}],
            "temperature": req.params.temperature,
            "top_p": req.params.top_p,
            "max_tokens": req.params.max_tokens,
            "seed": req.params.seed,
        });
        let text = serde_json::to_string(&v).map_err(|e| self.fail(format!("cannot write the request: {e}")))?;
        Ok(splice_images(&text, &urls).into())
    }

    fn fail(&self, message: String) -> VlmError {
        VlmError::Failed { endpoint: self.endpoint(), message }
    }

    fn backoff(&mut self, attempt: u32) -> Duration {
        let base = self.cfg.backoff_base_ms.saturating_mul(1u64 << attempt.min(16)).min(self.cfg.backoff_max_ms);
        // Full jitter from the seeded stream.
        Duration::from_millis(self.rng.random_range(base / 2..=base.max(1)))
    }

    /// `text` with every occurrence of the API key replaced: a server may echo the request's
    /// headers back (in an error body, or even a reply), and nothing it says may carry the
    /// key into a log, an error, a trace or a results file.
    fn scrub(&self, text: String) -> String {
        match self.key.as_deref().filter(|k| !k.is_empty()) {
            Some(k) => scrub_secret(text, k),
            None => text,
        }
    }

    /// One attempt, its messages and reply scrubbed of the key.
    fn attempt(&self, body: &[u8]) -> Result<String, (bool, String)> {
        self.attempt_raw(body).map(|t| self.scrub(t)).map_err(|(retry, m)| (retry, self.scrub(m)))
    }

    /// One attempt: Ok(reply), Err((retryable, message)).
    #[allow(clippy::disallowed_methods, reason = "the whole exchange's deadline: a live call's timing, never recorded as its answer")]
    fn attempt_raw(&self, body: &[u8]) -> Result<String, (bool, String)> {
        let mut rb = self.client.post(self.endpoint()).header(reqwest::header::CONTENT_TYPE, "application/json").body(body.to_vec());
        if let Some(k) = &self.key {
            rb = rb.bearer_auth(k);
        }
        let deadline = std::time::Instant::now() + Duration::from_millis(self.cfg.timeout_ms);
        let resp = match rb.send() {
            Ok(r) => r,
            Err(e) => return Err((true, describe_transport(&e, &self.cfg))),
        };
        let status = resp.status();
        let asked =
            resp.headers().get(reqwest::header::RETRY_AFTER).and_then(|v| v.to_str().ok()).and_then(|v| v.trim().parse::<u64>().ok());
        self.retry_after.set(asked.filter(|_| status.as_u16() == 429 || status.as_u16() == 503).map(Duration::from_secs));
        // At most the cap: a reply larger than any answer is refused unread. And within
        // the deadline: a server that drips its body a byte at a time (each read short of
        // the client's per-read timeout) is cut off when --vlm-timeout-s has passed since
        // the request was sent, or when a stop is asked for.
        let cap = self.cfg.max_reply_bytes;
        let mut raw = Vec::new();
        {
            use std::io::Read;
            let mut limited = resp.take(cap.saturating_add(1));
            let mut chunk = [0u8; 16 << 10];
            loop {
                if crate::oracle::wait::stopping() {
                    return Err((false, STOPPED.into()));
                }
                if std::time::Instant::now() > deadline {
                    return Err((
                        true,
                        format!(
                            "HTTP {status}: the reply took longer than {} ms to arrive whole ({} bytes by then; --vlm-timeout-s bounds the whole exchange)",
                            self.cfg.timeout_ms,
                            raw.len()
                        ),
                    ));
                }
                match limited.read(&mut chunk) {
                    Ok(0) => break,
                    Ok(n) => raw.extend_from_slice(&chunk[..n]),
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                    Err(e) => return Err((true, format!("reading the response failed: {e}"))),
                }
            }
        }
        if raw.len() as u64 > cap {
            return Err((
                false,
                format!(
                    "HTTP {status}: the response is larger than {} (not read further; --vlm-max-reply-bytes raises the cap)",
                    crate::math::human_bytes(cap)
                ),
            ));
        }
        // Scrubbed whole, before any of it is cut into a message.
        let text = self.scrub(String::from_utf8_lossy(&raw).into_owned());
        if status.as_u16() == 429 || status.is_server_error() {
            return Err((true, format!("HTTP {status}: {}", snippet(&text))));
        }
        if !status.is_success() {
            let hint = if status.as_u16() == 401 || status.as_u16() == 403 { format!(" (check {API_KEY_ENV})") } else { String::new() };
            return Err((false, format!("HTTP {status}{hint}: {}", snippet(&text))));
        }
        let v: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| (false, format!("the response is not JSON ({e}): {}", snippet(&text))))?;
        let choices = v
            .get("choices")
            .and_then(|c| c.as_array())
            .ok_or_else(|| (false, format!("the response has no `choices`: {}", snippet(&text))))?;
        let first = choices.first().ok_or_else(|| (false, "the response has an empty `choices` list".to_string()))?;
        let content = first
            .pointer("/message/content")
            .and_then(|c| c.as_str())
            .ok_or_else(|| (false, format!("choices[0].message.content is missing: {}", snippet(&text))))?;
        Ok(content.to_string())
    }
}

fn snippet(s: &str) -> String {
    let t: String = s.chars().take(200).collect();
    if s.chars().count() > 200 {
        format!("{t}…")
    } else {
        t
    }
}

fn describe_transport(e: &reqwest::Error, cfg: &HttpVlmConfig) -> String {
    if e.is_timeout() {
        return format!("timed out (connect {} ms, total {} ms)", cfg.connect_timeout_ms, cfg.timeout_ms);
    }
    if e.is_connect() {
        // The root cause names refusals plainly.
        let mut src: Option<&dyn std::error::Error> = std::error::Error::source(e);
        let mut refused = false;
        while let Some(s) = src {
            if s.to_string().to_lowercase().contains("refused") {
                refused = true;
            }
            src = s.source();
        }
        return if refused {
            format!("connection refused: no server is listening at {} — is the VLM server running?", cfg.base_url)
        } else {
            format!("cannot connect to {}: {e}", cfg.base_url)
        };
    }
    format!("request failed: {e}")
}

impl Vlm for HttpVlm {
    fn model(&self) -> &str {
        &self.cfg.model
    }

    fn query(&mut self, req: &VlmRequest) -> Result<VlmReply, VlmError> {
        let body = self.body(req)?;
        // Building the body (the PNG) is this episode's CPU work; waiting for an in-flight
        // slot, for the server and between retries is not: it gives the episode's CPU
        // slot to another episode (crate::oracle::wait, crate::run::sched).
        crate::oracle::wait::waiting(|| self.send_with_retries(&body))
    }
}

impl HttpVlm {
    fn send_with_retries(&mut self, body: &[u8]) -> Result<VlmReply, VlmError> {
        let in_flight = Arc::clone(&self.in_flight);
        let mut last = String::new();
        let stopped = |s: &Self| VlmError::Stopped { endpoint: s.endpoint() };
        for attempt in 0..=self.cfg.retries {
            if crate::oracle::wait::stopping() {
                return Err(stopped(self));
            }
            let r = {
                let _slot = in_flight.acquire(self.cfg.concurrency);
                self.attempt(body)
            };
            match r {
                Ok(text) => return Ok(VlmReply { text }),
                Err(_) if crate::oracle::wait::stopping() => return Err(stopped(self)),
                Err((false, m)) => return Err(self.fail(m)),
                Err((true, m)) => {
                    last = m;
                    if attempt < self.cfg.retries {
                        // The server's Retry-After, when it gave one, and never less than
                        // our own backoff — but never more than one request's timeout (and
                        // MAX_RETRY_AFTER): a server asking for 99999 s does not hold the run.
                        let asked = self.retry_after.take();
                        let allowed = MAX_RETRY_AFTER.min(Duration::from_millis(self.cfg.timeout_ms));
                        let wait = self.backoff(attempt).max(asked.unwrap_or_default().min(allowed));
                        match asked.filter(|a| *a > allowed) {
                            Some(a) => tracing::warn!(
                                target: "histnav::vlm", endpoint = %self.endpoint(), attempt,
                                "retrying in {:.1} s (the server asked for {} s in Retry-After; capped at --vlm-timeout-s or {} s): {last}",
                                wait.as_secs_f64(), a.as_secs(), MAX_RETRY_AFTER.as_secs()
                            ),
                            None => {
                                tracing::warn!(target: "histnav::vlm", endpoint = %self.endpoint(), attempt, "retrying in {:.1} s: {last}", wait.as_secs_f64())
                            }
                        }
                        if !crate::oracle::wait::sleep_unless_stopped(wait) {
                            return Err(stopped(self));
                        }
                    }
                }
            }
        }
        Err(self.fail(format!("gave up after {} attempts: {last}", self.cfg.retries + 1)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_echoed_form_of_the_key_is_scrubbed_before_anything_is_cut() {
        let key = "sk-abc/def+ghi=";
        for echoed in
            [key.to_string(), "sk-abc\\/def+ghi=".to_string(), "sk-abc%2Fdef%2Bghi%3D".to_string(), "sk-abc%2fdef%2bghi%3d".to_string()]
        {
            let body = format!("{}Authorization: Bearer {echoed} tail", "x".repeat(152));
            let out = snippet(&scrub_secret(body, key));
            assert!(!out.contains("sk-abc"), "{echoed}: {out}");
        }
        assert!(has_credentials("http://h/v1?api_key=sk-1") && has_credentials("http://h/v1?Token=x"));
        assert!(!has_credentials("http://h/v1?api-version=2024-01-01") && !has_credentials("http://h/v1"));
    }

    #[test]
    fn the_spliced_body_is_the_json_serde_would_write() {
        let urls = vec![png_data_url(3, 2, &[7; 18]).unwrap(), png_data_url(2, 2, &[200; 12]).unwrap()];
        let content: Vec<serde_json::Value> = (0..2).map(|k| serde_json::json!({"image_url": {"url": image_slot(k)}})).collect();
        let direct: Vec<serde_json::Value> = urls.iter().map(|u| serde_json::json!({"image_url": {"url": u}})).collect();
        let v = serde_json::json!({"content": content, "text": "a \"quoted\" prompt"});
        let w = serde_json::json!({"content": direct, "text": "a \"quoted\" prompt"});
        assert_eq!(splice_images(&serde_json::to_string(&v).unwrap(), &urls), serde_json::to_string(&w).unwrap());
    }

    #[test]
    fn the_image_sent_decodes_to_exactly_the_pixels_the_request_key_hashes() {
        use base64::Engine;
        let (w, h) = (37u32, 21u32);
        let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8).collect();
        let url = png_data_url(w, h, &rgb).unwrap();
        let png = base64::engine::general_purpose::STANDARD.decode(url.strip_prefix("data:image/png;base64,").unwrap()).unwrap();
        let mut r = png::Decoder::new(std::io::Cursor::new(png)).read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height, info.color_type), (w, h, png::ColorType::Rgb));
        assert_eq!(&buf[..info.buffer_size()], &rgb[..]);
        assert_eq!(url, png_data_url(w, h, &rgb).unwrap(), "the same pixels, the same bytes");
    }
}
