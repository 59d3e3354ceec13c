//! The live VLM client against a real HTTP server on loopback, started by the test (not a
//! mocked client): replies, retries, timeouts, refusals, bad JSON, auth errors; and a run
//! recorded against it that replays offline with the server stopped.

use crate::common;
use histnav::oracle::frame::Frame;
use histnav::oracle::vlm::http::{HttpVlm, HttpVlmConfig, InFlight};
use histnav::oracle::vlm::{SamplingParams, Vlm, VlmRequest};

use common::server::Server;
use std::sync::atomic::Ordering;
use std::sync::Arc;

const KEY: &str = "sk-loopback-test-key-7781";

fn ok(content: &str) -> String {
    serde_json::json!({"id": "x", "choices": [{"index": 0, "message": {"role": "assistant", "content": content}}]}).to_string()
}

/// A well-behaved server: "Yes." to every verification, fixed scores to every other prompt.
fn llava_like(_: usize, body: &str) -> (u16, String, u64) {
    let verify = body.contains("Answer yes or no");
    (200, ok(if verify { "Yes." } else { "- Go forward: 0.6\n- Go backward: 0.1\n- Turn right: 0.3\n- Turn left: 0.4" }), 0)
}

fn client(url: &str, timeout_ms: u64, retries: u32) -> HttpVlm {
    let mut cfg = HttpVlmConfig::new(url, "test-llava");
    cfg.timeout_ms = timeout_ms;
    cfg.connect_timeout_ms = 1000;
    cfg.retries = retries;
    cfg.backoff_base_ms = 10;
    cfg.backoff_max_ms = 40;
    HttpVlm::new(cfg, Some(KEY.into()), 1, Arc::new(InFlight::default())).unwrap()
}

fn request() -> VlmRequest {
    let mut f = Frame::blank(8, 6);
    f.rgb.iter_mut().enumerate().for_each(|(i, p)| *p = (i * 7) as u8);
    VlmRequest {
        model: "test-llava".into(),
        prompt: "You are a robot navigating an indoor environment in search of a couch.".into(),
        template_sha256: "t".into(),
        images: vec![Arc::new(f)],
        params: SamplingParams { temperature: 0.0, top_p: 1.0, max_tokens: 64, seed: 9 },
    }
}

#[test]
fn well_formed_reply_and_request_shape() {
    let s = Server::start(|_, _| (200, ok("- Go forward: 0.7\n- Go backward: 0.1\n- Turn right: 0.2\n- Turn left: 0.3"), 0));
    let r = client(&s.url, 5000, 0).query(&request()).unwrap();
    assert!(r.text.contains("Go forward: 0.7"));
    let (body, auth) = s.bodies.lock().unwrap()[0].clone();
    assert_eq!(auth.as_deref(), Some(format!("Bearer {KEY}").as_str()));
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(v["model"], "test-llava");
    assert_eq!(v["temperature"], 0.0);
    assert_eq!(v["max_tokens"], 64);
    assert_eq!(v["seed"], 9);
    assert_eq!(v["messages"][0]["role"], "user");
    // The image goes first, then the text (LLaVA-1.6's order), and nothing else.
    assert_eq!(v["messages"][0]["content"].as_array().unwrap().len(), 2);
    assert_eq!(v["messages"][0]["content"][1]["type"], "text");
    assert_eq!(v["messages"][0]["content"][1]["text"], request().prompt);
    let url = v["messages"][0]["content"][0]["image_url"]["url"].as_str().unwrap();
    assert!(url.starts_with("data:image/png;base64,"));
    // The PNG is deterministic: the same frame gives the same data URL.
    let _ = client(&s.url, 5000, 0).query(&request()).unwrap();
    let again = s.bodies.lock().unwrap()[1].0.clone();
    assert_eq!(body, again);
}

#[test]
fn a_verification_sends_every_image_in_order_and_its_key_covers_them() {
    use histnav::core::verify_view::{images, VerifyImage};
    let s = Server::start(|_, _| (200, ok("Yes."), 0));
    let mut req = request();
    let mut frame = histnav::oracle::frame::Frame::blank(60, 40);
    frame.rgb.iter_mut().enumerate().for_each(|(i, p)| *p = (i * 7) as u8);
    req.images = images(&frame, [20.0, 10.0, 30.0, 20.0], VerifyImage::Both);
    client(&s.url, 5000, 0).query(&req).unwrap();
    let v: serde_json::Value = serde_json::from_str(&s.bodies.lock().unwrap()[0].0).unwrap();
    let parts = v["messages"][0]["content"].as_array().unwrap();
    let kinds: Vec<&str> = parts.iter().map(|p| p["type"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["image_url", "image_url", "text"]);
    // The boxed frame, then the crop: two different images, both keyed, in order.
    assert_ne!(parts[0]["image_url"]["url"], parts[1]["image_url"]["url"]);
    let key = |r: &VlmRequest| histnav::oracle::key::key_of(&histnav::oracle::key::vlm_fields(r));
    let mut swapped = req.clone();
    swapped.images.reverse();
    assert_ne!(key(&req), key(&swapped));
    let mut one = req.clone();
    one.images.truncate(1);
    assert_ne!(key(&req), key(&one));
}

#[test]
fn episodes_alive_at_once_send_through_one_client_and_its_connections() {
    // Timeouts no other test uses, so no other test's requests share this client's pool.
    let s = Server::start(llava_like);
    let vlm = || {
        let mut cfg = HttpVlmConfig::new(&s.url, "test-llava");
        (cfg.connect_timeout_ms, cfg.timeout_ms) = (1237, 4327);
        HttpVlm::new(cfg, Some(KEY.into()), 1, Arc::new(InFlight::default())).unwrap()
    };
    // Two episodes in progress together, asking one after the other: the second's request
    // goes over the connection the first's left idle, which only one pool can give it.
    let (mut a, mut b) = (vlm(), vlm());
    let (first, second) = (a.query(&request()).unwrap().text, b.query(&request()).unwrap().text);
    drop(a);
    // A later episode, after both: the same connection again.
    let third = vlm().query(&request()).unwrap().text;
    assert_eq!((&first, &first), (&second, &third), "a shared client changes no reply");
    let peers = s.peers.lock().unwrap().clone();
    assert_eq!(peers.len(), 3);
    assert!(peers[0].is_some() && peers.iter().all(|p| *p == peers[0]), "more than one connection, so more than one client: {peers:?}");
    let bodies = s.bodies.lock().unwrap().clone();
    assert!(bodies.iter().all(|b| *b == bodies[0]), "a shared client changes no request");
    drop(b);
}

#[test]
fn malformed_reply_text_is_passed_through_for_the_parser() {
    let s = Server::start(|_, _| (200, ok("I think going forward: 80% is best, turn left: [Score]"), 0));
    let r = client(&s.url, 5000, 0).query(&request()).unwrap();
    let p = histnav::oracle::vlm::parse::parse_scores(&r.text);
    assert_eq!(p.status, histnav::oracle::vlm::parse::ParseStatus::Partial);
    assert_eq!(p.scores.go_forward, Some(0.8));
}

#[test]
fn a_500_then_success_is_retried() {
    let s = Server::start(|n, _| if n == 0 { (500, "overloaded".into(), 0) } else { (200, ok("- Go forward: 0.5"), 0) });
    let r = client(&s.url, 5000, 3).query(&request()).unwrap();
    assert!(r.text.contains("0.5"));
    assert_eq!(s.hits.load(Ordering::SeqCst), 2);
    // 429 is retried too; exhausted retries say how many attempts were made.
    let s = Server::start(|_, _| (429, "slow down".into(), 0));
    let e = client(&s.url, 5000, 2).query(&request()).unwrap_err().to_string();
    assert!(e.contains("gave up after 3 attempts") && e.contains("429"), "{e}");
    assert_eq!(s.hits.load(Ordering::SeqCst), 3);
}

/// TLS is set up (rustls with ring installed as its provider, Cargo.toml): an `https` URL
/// to a server that answers in plain HTTP fails its handshake as an error naming the
/// endpoint, and the key is not in it. Without a provider, building the client panics.
#[test]
fn an_https_url_goes_through_tls_and_a_failed_handshake_is_an_error_not_a_panic() {
    let s = Server::start(|_, _| (200, ok("plain"), 0));
    let url = s.url.replacen("http://", "https://", 1);
    let e = client(&url, 2000, 0).query(&request()).unwrap_err().to_string();
    assert!(e.contains(&url) && !e.contains(KEY), "{e}");
    assert_eq!(s.hits.load(Ordering::SeqCst), 0, "a TLS hello is not an HTTP request");
}

#[test]
fn a_slow_reply_beyond_the_timeout_is_an_error() {
    let s = Server::start(|_, _| (200, ok("late"), 1500));
    let e = client(&s.url, 300, 0).query(&request()).unwrap_err().to_string();
    assert!(e.contains("timed out"), "{e}");
    assert!(e.contains(&s.url), "names the endpoint: {e}");
}

#[test]
fn connection_refused_says_so() {
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let e = client(&format!("http://127.0.0.1:{port}/v1"), 2000, 1).query(&request()).unwrap_err().to_string();
    assert!(e.contains("connection refused"), "{e}");
    assert!(!e.contains(KEY));
}

#[test]
fn a_429s_retry_after_is_honoured() {
    // The server asks for 2 s; our own first backoff is at most 0.5 s.
    let s = Server::start_with_headers(|n, _, _| {
        if n == 0 {
            (429, "slow down".into(), 0, vec![("Retry-After", "2".into())])
        } else {
            (200, ok("- Go forward: 0.5"), 0, Vec::new())
        }
    });
    let t = std::time::Instant::now();
    assert!(client(&s.url, 5000, 2).query(&request()).is_ok());
    let waited = t.elapsed();
    assert!(waited >= std::time::Duration::from_millis(1900), "retried after {waited:?}");
    assert!(waited < std::time::Duration::from_secs(10), "{waited:?}");
}

#[test]
fn a_reply_larger_than_the_cap_is_refused_unread() {
    let s = Server::start(|_, _| (200, format!(r#"{{"choices": [{{"message": {{"content": "{}"}}}}]}}"#, "x".repeat(2 << 20)), 0));
    let e = client(&s.url, 5000, 3).query(&request()).unwrap_err().to_string();
    assert!(e.contains("larger than 1 MiB") && e.contains("--vlm-max-reply-bytes"), "{e}");
    assert_eq!(s.hits.load(Ordering::SeqCst), 1, "not retried");
    // The cap is the config's: raised, the same reply is read; lowered, a small one is refused.
    let mut cfg = HttpVlmConfig::new(&s.url, "m");
    cfg.max_reply_bytes = 4 << 20;
    assert!(HttpVlm::new(cfg, None, 0, Default::default()).unwrap().query(&request()).is_ok());
    let small = Server::start(|_, _| (200, ok("- Go forward: 0.5"), 0));
    let mut cfg = HttpVlmConfig::new(&small.url, "m");
    cfg.max_reply_bytes = 20;
    let e = HttpVlm::new(cfg, None, 0, Default::default()).unwrap().query(&request()).unwrap_err().to_string();
    assert!(e.contains("larger than 20 bytes"), "{e}");
}

#[test]
fn invalid_json_empty_choices_and_401_fail_clearly_without_the_key() {
    let s = Server::start(|_, _| (200, "<html>not json</html>".into(), 0));
    let e = client(&s.url, 5000, 3).query(&request()).unwrap_err().to_string();
    assert!(e.contains("not JSON"), "{e}");
    assert_eq!(s.hits.load(Ordering::SeqCst), 1, "invalid JSON is not retried");
    let s = Server::start(|_, _| (200, r#"{"choices": []}"#.into(), 0));
    let e = client(&s.url, 5000, 3).query(&request()).unwrap_err().to_string();
    assert!(e.contains("empty `choices`"), "{e}");
    let s = Server::start(|_, _| (401, r#"{"error": "invalid api key"}"#.into(), 0));
    let e = client(&s.url, 5000, 3).query(&request()).unwrap_err().to_string();
    assert!(e.contains("401") && e.contains("HISTNAV_API_KEY"), "{e}");
    assert!(!e.contains(KEY), "the key leaked into an error: {e}");
    assert_eq!(s.hits.load(Ordering::SeqCst), 1, "a 401 is not retried");
}

/// A server that echoes the request's Authorization header back in its error bodies (as
/// some proxies and debugging servers do): 500s first, then a 401.
fn echoing(n: usize, _: &str, auth: Option<&str>) -> (u16, String, u64) {
    let body = format!(r#"{{"error": "bad request", "headers": {{"authorization": "{}"}}}}"#, auth.unwrap_or(""));
    (if n < 3 { 500 } else { 401 }, body, 0)
}

/// A server that echoes the key in the forms a hostile user found leaking: after 152
/// bytes of padding (the message was cut to 200 characters before it was scrubbed),
/// JSON-escaped (`/` as `\/`), percent-encoded; 500s, then a 401.
fn echoing_forms(n: usize, _: &str, auth: Option<&str>) -> (u16, String, u64) {
    let key = auth.unwrap_or("").trim_start_matches("Bearer ");
    let echoed = match n % 3 {
        0 => format!("{}Authorization: Bearer {key}", "x".repeat(152)),
        1 => key.replace('/', "\\/"),
        _ => key
            .bytes()
            .map(|b| if b.is_ascii_alphanumeric() || b == b'-' { (b as char).to_string() } else { format!("%{b:02X}") })
            .collect(),
    };
    (if n < 3 { 500 } else { 401 }, format!(r#"{{"error": "bad request", "echo": "{echoed}"}}"#), 0)
}

/// A run against a server that echoes `key` back reaches no error, log, trace or results
/// with it.
/// A loopback server's answer to request n with its body and Authorization header.
type Reply = fn(usize, &str, Option<&str>) -> (u16, String, u64);

fn assert_the_key_never_leaks(name: &str, key: &str, reply: Reply) {
    let dir = common::tmp("http", name);
    let traces = dir.join("traces");
    let s = Server::start_with_auth(reply);
    let out = dir.join("run.json");
    let o = common::bin()
        .args(["run", "--episodes", "builtin:1@101", "--policy", "full", "--resolution", "64x48", "--map-size", "400", "--max-steps", "20"])
        .args(["--vlm", &s.url, "--vlm-model", "m", "--vlm-retries", "2", "--on-vlm-error", "skip"])
        .args(["--record", traces.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .env("HISTNAV_API_KEY", key)
        .env("RUST_LOG", "histnav=debug")
        .output()
        .unwrap();
    assert!(s.hits.load(Ordering::SeqCst) >= 3, "the server was asked");
    assert!(s.bodies.lock().unwrap().iter().any(|(_, a)| a.as_deref() == Some(&format!("Bearer {key}"))), "the key was sent");
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(stderr.contains("[redacted]"), "the echo is in the log, scrubbed: {stderr}");
    // Not the key, nor any 8 characters of it in a row.
    let pieces: Vec<&str> = (0..=key.len() - 8).map(|i| &key[i..i + 8]).filter(|p| p.chars().any(|c| c.is_ascii_digit())).collect();
    for text in [&stdout, &stderr] {
        assert!(!text.contains(key) && !pieces.iter().any(|p| text.contains(p)), "the key leaked to the output: {text}");
    }
    let results = std::fs::read_to_string(&out).unwrap();
    assert!(!results.contains(key));
    let mut checked = 0;
    for f in std::fs::read_dir(&traces).unwrap() {
        let f = f.unwrap().path();
        for p in std::iter::once(key).chain(pieces.iter().copied()) {
            assert_eq!(common::found_in_trace(&f, p), Vec::<String>::new(), "{p} is in {}", f.display());
        }
        assert!(!common::found_in_trace(&f, "[redacted]").is_empty(), "the recorded errors hold the scrubbed echo");
        checked += 1;
    }
    assert_eq!(checked, 1);
}

#[test]
fn a_key_a_server_echoes_back_reaches_no_error_log_trace_or_results() {
    assert_the_key_never_leaks("echo", KEY, echoing);
}

#[test]
fn a_key_echoed_padded_escaped_or_percent_encoded_reaches_nothing_either() {
    assert_the_key_never_leaks("echo-forms", "sk-ab/cd+ef=gh-7781-xy", echoing_forms);
}

#[test]
fn a_key_in_the_urls_query_is_refused_as_credentials() {
    let o =
        common::bin().args(["run", "--vlm", "http://127.0.0.1:9/v1?api_key=sk-query-secret-4411", "--vlm-model", "m"]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("credentials") && !err.contains("sk-query-secret-4411"), "{err}");
}

#[test]
fn a_url_with_credentials_is_refused_without_echoing_them() {
    let o = common::bin().args(["run", "--vlm", "http://user:s3cr3t-pass@127.0.0.1:9/v1", "--vlm-model", "m"]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("credentials") && err.contains("HISTNAV_API_KEY"), "{err}");
    assert!(!err.contains("s3cr3t-pass"), "{err}");
    let cfg = HttpVlmConfig::new("http://user:s3cr3t-pass@127.0.0.1:9/v1", "m");
    let e = HttpVlm::new(cfg, None, 0, Arc::new(InFlight::default())).err().unwrap().to_string();
    assert!(e.contains("credentials") && !e.contains("s3cr3t-pass"), "{e}");
}

#[test]
fn a_run_recorded_against_the_server_replays_offline() {
    let dir = common::tmp("http", "offline");
    let traces = dir.join("traces");
    let s = Server::start(llava_like);
    let out = dir.join("run.json");
    let o = common::bin()
        .args(["run", "--episodes", "builtin:2@101", "--policy", "full", "--resolution", "64x48", "--map-size", "400", "--max-steps", "60"])
        .args(["--vlm", &s.url, "--vlm-model", "test-llava", "--record", traces.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .env("HISTNAV_API_KEY", KEY)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(s.hits.load(Ordering::SeqCst) > 10);
    drop(s);
    for f in std::fs::read_dir(&traces).unwrap() {
        let f = f.unwrap().path();
        assert_eq!(common::found_in_trace(&f, KEY), Vec::<String>::new(), "the API key is in {}", f.display());
    }
    // Offline: the server is gone.
    let o = common::bin().args(["replay", traces.to_str().unwrap(), "--json"]).output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stdout));
    let rep: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let rec: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(rep["summary"], rec["summary"]);
    // inspect shows the live model and real latencies.
    let f = std::fs::read_dir(&traces).unwrap().next().unwrap().unwrap().path();
    let o = common::bin().args(["inspect", f.to_str().unwrap()]).output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("test-llava") && text.contains("latency     vlm"), "{text}");

    // A changed verification prompt, re-recorded with --mode fill against a server at a new
    // address: only the requests the trace lacks go to the server.
    let prompts = dir.join("prompts");
    std::fs::create_dir_all(&prompts).unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("prompts");
    std::fs::copy(root.join("action_scores.txt"), prompts.join("action_scores.txt")).unwrap();
    let verify = std::fs::read_to_string(root.join("verify.txt")).unwrap();
    std::fs::write(prompts.join("verify.txt"), verify.replace("really", "truly")).unwrap();
    let fill = |url: Option<&str>, out: &std::path::Path| {
        let mut c = common::bin();
        c.args(["replay", traces.to_str().unwrap(), "--mode", "fill", "--prompts", prompts.to_str().unwrap()]);
        c.args(["--out", out.to_str().unwrap(), "--vlm-connect-timeout-s", "1", "--vlm-retries", "0"]);
        if let Some(u) = url {
            c.args(["--vlm", u, "--vlm-model", "test-llava"]);
        }
        c.env("HISTNAV_API_KEY", KEY).output().unwrap()
    };
    // The recorded server is gone: fill says so and names it, and writes no claim of success.
    let o = fill(None, &dir.join("filled-refused"));
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("connection refused"), "{}", String::from_utf8_lossy(&o.stderr));
    let s = Server::start(llava_like);
    let filled = dir.join("filled");
    let o = fill(Some(&s.url), &filled);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let hits = s.hits.load(Ordering::SeqCst);
    let verifies = s.bodies.lock().unwrap().iter().filter(|(b, _)| b.contains("truly")).count();
    assert!(hits > 0 && verifies == hits, "fill sent {hits} requests, {verifies} of them verifications: only misses may go live");
    drop(s);
    let o = common::bin().args(["replay", filled.to_str().unwrap(), "--prompts", prompts.to_str().unwrap(), "--json"]).output().unwrap();
    assert_eq!(o.status.code(), Some(0), "the filled traces replay offline: {}", String::from_utf8_lossy(&o.stdout));
    // --vlm belongs to fill mode only.
    let o =
        common::bin().args(["replay", traces.to_str().unwrap(), "--vlm", "http://127.0.0.1:9/v1", "--vlm-model", "m"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn vlm_failures_stop_the_episode_or_are_skipped() {
    let dir = common::tmp("http", "fail");
    // Every request from the 15th on fails: by default the episode stops with the endpoint
    // and the cause, and the trace keeps every completed step (marked incomplete).
    let s = Server::start(|n, _| if n >= 14 { (503, "down for maintenance".into(), 0) } else { (200, ok("- Go forward: 0.6"), 0) });
    let stop = dir.join("stop");
    let o = common::bin()
        .args([
            "run",
            "--episodes",
            "builtin:1@101",
            "--policy",
            "full",
            "--resolution",
            "64x48",
            "--map-size",
            "400",
            "--max-steps",
            "60",
            "--threads",
            "1",
        ])
        .args(["--vlm", &s.url, "--vlm-model", "test-llava", "--vlm-retries", "1", "--record", stop.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains(&s.url) && err.contains("503"), "names the endpoint and the cause: {err}");
    let f = std::fs::read_dir(&stop).unwrap().next().unwrap().unwrap().path();
    let t = histnav::run::read_trace(&f).unwrap();
    assert!(!t.is_complete() && t.steps.len() >= 13, "{} steps, complete {}", t.steps.len(), t.is_complete());
    assert!(t.incompleteness().unwrap().contains("503"));
    drop(s);
    // With --on-vlm-error skip the episode goes on; the failures are recorded and replay
    // reproduces the run exactly.
    let s = Server::start(|n, _| if n % 3 == 2 { (500, "flaky".into(), 0) } else { (200, ok("- Go forward: 0.6\n- Turn left: 0.2"), 0) });
    let skip = dir.join("skip");
    let o = common::bin()
        .args(["run", "--episodes", "builtin:1@101", "--policy", "full", "--resolution", "64x48", "--map-size", "400", "--max-steps", "60"])
        .args([
            "--vlm",
            &s.url,
            "--vlm-model",
            "test-llava",
            "--vlm-retries",
            "0",
            "--on-vlm-error",
            "skip",
            "--record",
            skip.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The skipped failures are counted in the result and announced loudly.
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("WARNING: full:") && err.contains("VLM queries failed and were skipped"), "{err}");
    drop(s);
    let f = std::fs::read_dir(&skip).unwrap().next().unwrap().unwrap().path();
    let t = histnav::run::read_trace(&f).unwrap();
    assert!(t.is_complete());
    let errors = t.footer.as_ref().and_then(|f| f.result.as_ref()).map(|r| r.vlm_errors).unwrap();
    let failed = t.steps.iter().flat_map(|s| &s.vlm).filter(|x| x.error.is_some()).count() as u32;
    assert!(errors > 0 && errors == failed, "vlm_errors {errors}, failed exchanges {failed}");
    assert!(t.oracles.iter().any(|m| m.oracle.as_str() == "vlm" && m.error.as_deref().is_some_and(|e| e.contains("500"))));
    let o = common::bin().args(["replay", skip.to_str().unwrap()]).output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stdout));
}

#[test]
fn requests_in_flight_follow_vlm_concurrency_not_threads_and_change_no_result_or_trace() {
    let dir = common::tmp("http", "concurrency");
    // Replies depend on the request only (its length), never on arrival order; each takes
    // 40 ms, so requests overlap whenever the client lets them.
    let s = Server::start_concurrent(8, |_, body| {
        let f = (body.len() % 7) as f64 / 10.0 + 0.2;
        (200, ok(&format!("- Go forward: {f:.2}\n- Go backward: 0.1\n- Turn right: 0.3\n- Turn left: 0.25")), 40)
    });
    let mut runs = Vec::new();
    for (threads, conc) in [("1", "1"), ("1", "4"), ("2", "3")] {
        let out = dir.join(format!("t{threads}c{conc}.json"));
        let traces = dir.join(format!("t{threads}c{conc}"));
        s.peak.store(0, Ordering::SeqCst);
        let o = common::bin()
            .args(["run", "--episodes", "builtin:4@101", "--policy", "full", "--resolution", "64x48", "--map-size", "400"])
            .args(["--max-steps", "25", "--vlm", &s.url, "--vlm-model", "test-llava", "--vlm-concurrency", conc, "--threads", threads])
            .args(["--out", out.to_str().unwrap(), "--record", traces.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let peak = s.peak.load(Ordering::SeqCst);
        let conc: usize = conc.parse().unwrap();
        assert!(peak <= conc, "--vlm-concurrency {conc} but {peak} requests were in flight at once");
        // Four episodes, one CPU thread: every episode waits on its own request at once,
        // give or take one that is between two requests.
        assert!(peak + 1 >= conc, "--threads {threads} --vlm-concurrency {conc}: only {peak} requests were ever in flight at once");
        let mut digests = Vec::new();
        let mut files: Vec<_> = std::fs::read_dir(&traces).unwrap().map(|f| f.unwrap().path()).collect();
        files.sort();
        for f in &files {
            let v = common::json(&common::bin().args(["inspect", "--json", f.to_str().unwrap()]).output().unwrap());
            digests.push((f.file_name().unwrap().to_owned(), v["content_sha256"].as_str().expect("a content digest").to_owned()));
        }
        runs.push((std::fs::read(&out).unwrap(), digests));
    }
    assert_eq!(runs[0].1.len(), 4, "four traces");
    for r in &runs[1..] {
        assert!(r.0 == runs[0].0, "the results file differs with --threads/--vlm-concurrency");
        assert_eq!(r.1, runs[0].1, "a trace's content differs with --threads/--vlm-concurrency");
    }
}

/// A server on loopback that answers every request with headers for a 1000-byte body,
/// then one byte every 100 ms (slowloris), for at most `for_s` seconds.
fn dripping_server(for_s: u64) -> String {
    use std::io::{Read, Write};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}/v1", listener.local_addr().unwrap());
    std::thread::spawn(move || {
        let end = std::time::Instant::now() + std::time::Duration::from_secs(for_s);
        for stream in listener.incoming().take(8) {
            let Ok(mut s) = stream else { return };
            std::thread::spawn(move || {
                let mut buf = [0u8; 65536];
                let _ = s.set_read_timeout(Some(std::time::Duration::from_millis(200)));
                let _ = s.read(&mut buf);
                let _ = s.write_all(b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: 1000\r\n\r\n");
                while std::time::Instant::now() < end && s.write_all(b" ").is_ok() {
                    std::thread::sleep(std::time::Duration::from_millis(100));
                }
            });
        }
    });
    url
}

#[test]
fn a_server_that_drips_its_reply_is_cut_off_at_the_timeout() {
    // Was: with --vlm-timeout-s 5 the run was still waiting at 100 s.
    let url = dripping_server(30);
    let t = std::time::Instant::now();
    let e = client(&url, 1000, 0).query(&request()).unwrap_err().to_string();
    let took = t.elapsed();
    assert!(took < std::time::Duration::from_secs(5), "gave up after {took:?}");
    assert!(e.contains("took longer than 1000 ms to arrive whole"), "{e}");
}

#[test]
fn a_huge_retry_after_waits_no_longer_than_a_request_may_take() {
    // Was: `Retry-After: 99999` waited 60 s per retry whatever --vlm-timeout-s said.
    let s = Server::start_with_headers(|n, _, _| {
        if n == 0 {
            (503, "busy".into(), 0, vec![("Retry-After", "99999".into())])
        } else {
            (200, ok("- Go forward: 0.5"), 0, Vec::new())
        }
    });
    let t = std::time::Instant::now();
    assert!(client(&s.url, 1500, 1).query(&request()).is_ok());
    let waited = t.elapsed();
    assert!(waited >= std::time::Duration::from_millis(1400) && waited < std::time::Duration::from_secs(5), "{waited:?}");
}

#[cfg(unix)]
#[test]
fn sigterm_is_honoured_while_a_request_is_in_flight() {
    // Was: SIGTERM during a dripping reply was ignored until the request ended (never).
    let url = dripping_server(60);
    let d = common::tmp("http", "sigterm");
    let out = d.join("r.json");
    let child = common::bin()
        .args(["run", "--vlm", &url, "--vlm-model", "m", "--vlm-timeout-s", "50", "--vlm-retries", "0", "--episodes", "builtin:1@7"])
        .args(["--resolution", "64x48", "--policy", "full", "--threads", "1", "--out", out.to_str().unwrap()])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_secs(3));
    // SAFETY: signalling our own child process.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let t = std::time::Instant::now();
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(t.elapsed() < std::time::Duration::from_secs(10), "took {:?} to stop: {err}", t.elapsed());
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(err.contains("stopped: full: 0 of 1 episodes finished"), "{err}");
    assert!(!out.exists(), "no results from a stopped run");
}
