//! The live VLM client against a loopback server with a fixed latency and no batch limit:
//! requests per second with K requests in flight, and the client's CPU time per request
//! (image encoding, request building, HTTP, reply parsing) two ways: the calling threads'
//! own clocks, and the process's CPU less the server threads' (which also counts the
//! threads `reqwest::blocking` does its I/O on — the figure the targets are read against).
//!
//! Two tables. The client alone: K client threads, one `HttpVlm` each sharing one
//! `--vlm-concurrency K` limit, `rounds` requests each. Whole runs: builtin episodes run
//! by `run_set` exactly as `histnav run --threads 2 --vlm-concurrency K` runs them (the
//! episode scheduler, `histnav::run::sched`), the agent, the simulated world and its
//! renderer included: requests/s and the process's CPU time per request, less the
//! server's.
//!
//! The whole-run table also gives the rate between the arrivals of the 10 % and the 90 %
//! quantile of the run's requests: the run without its start, when K episodes set up at
//! once, and its tail, when the last episodes run on with fewer than K in flight — what a
//! run of many episodes per K approaches.
//!
//! Beside it, what the run's lanes allow: an episode asks one question at a time, so with
//! K episodes in progress (the scheduler's rule) a run is K lanes of chains of rounds,
//! and it cannot end before its longest lane. The bench gives the share of K/L the lanes
//! allow if every request took exactly L and nothing else took time, for the scheduler's
//! own order and for the best order with hindsight ([`lanes_allow`]): the part of what a
//! whole run misses that no speed-up of the client, the agent or the scheduler's pace can
//! win back, only more episodes per lane or more episodes in progress.
//!
//! Run: `cargo bench --bench live` (prints Markdown tables; `LIVE_LATENCY_MS`,
//! `LIVE_ROUNDS` and `LIVE_EPISODES_PER_K` override 100 ms, 8 requests per client thread
//! and 2 episodes per K in the whole runs; `LIVE_TABLES=whole` prints the whole runs only,
//! so that they start as a `histnav run` does, with no client built before them).
#![allow(clippy::disallowed_methods, reason = "a bench measures time")]

use histnav::oracle::frame::Frame;
use histnav::oracle::vlm::http::{HttpVlm, HttpVlmConfig, InFlight};
use histnav::oracle::vlm::{SamplingParams, Vlm, VlmRequest};
use std::sync::Arc;
use std::time::{Duration, Instant};

const REPLY: &str = r#"{"id":"x","object":"chat.completion","choices":[{"index":0,"message":{"role":"assistant","content":"- Go forward: 0.7\n- Go backward: 0.1\n- Turn right: 0.2\n- Turn left: 0.3"},"finish_reason":"stop"}]}"#;

/// The server threads' own CPU time so far, nanoseconds: the process's CPU time less this
/// is the client's whole CPU time, the HTTP client's runtime thread included (a
/// `reqwest::blocking` client writes the request and reads the reply on a thread of its
/// own, which the calling thread's clock does not see).
static SERVER_CPU_NS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// When each request had arrived whole at the server (the whole-run table's middle rate).
static ARRIVALS: std::sync::Mutex<Vec<Instant>> = std::sync::Mutex::new(Vec::new());

/// The request rate between the arrivals of the 10 % and the 90 % quantile of `arrivals`:
/// the run without its start (K episodes setting up at once) and its tail (the last
/// episodes, fewer than K, running on). `None` for fewer than 20 requests.
fn middle_rate(mut arrivals: Vec<Instant>) -> Option<f64> {
    arrivals.sort();
    let n = arrivals.len();
    if n < 20 {
        return None;
    }
    let (a, b) = (n / 10, n - 1 - n / 10);
    Some((b - a) as f64 / (arrivals[b] - arrivals[a]).as_secs_f64())
}

/// What the run's lanes allow: the share of K/L a run of episodes with these request
/// counts could reach on `lanes` in-flight slots if every request took exactly L and
/// nothing else took any time — `total / (lanes · makespan)`, the makespan in rounds of
/// L. An episode asks one question at a time, so its requests are a chain of rounds on
/// one lane. `in_order`: the scheduler's own assignment (`run::sched::run_jobs`: each of
/// `lanes` workers takes the next episode in the set's order when its last one ends);
/// otherwise longest first with hindsight (every episode's count known beforehand), with
/// whether that is the best any assignment can do: longest-first is optimal when an
/// optimal schedule has at most two episodes per lane (Graham, 1969), which holds when
/// three of the shortest episode exceed its makespan.
fn lanes_allow(queries: &[u32], lanes: usize, in_order: bool) -> (f64, bool) {
    let mut q = queries.to_vec();
    if !in_order {
        q.sort_unstable_by(|a, b| b.cmp(a));
    }
    let mut load = vec![0u64; lanes.max(1)];
    for &n in &q {
        // The lane that is free first (ties: the first such lane; the makespan is the same).
        let free = (0..load.len()).min_by_key(|&i| load[i]).expect("at least one lane");
        load[free] += n as u64;
    }
    let makespan = load.iter().copied().max().unwrap_or(0).max(1);
    let total: u64 = q.iter().map(|&n| n as u64).sum();
    let shortest = q.iter().copied().min().unwrap_or(0) as u64;
    (total as f64 / (load.len() as u64 * makespan) as f64, !in_order && 3 * shortest > makespan)
}

fn server_cpu() -> Duration {
    Duration::from_nanos(SERVER_CPU_NS.load(std::sync::atomic::Ordering::Relaxed))
}

/// A loopback HTTP/1.1 server: a thread per connection (so no batch limit), each request
/// read whole, answered after `latency`, the connection kept alive. Each request's CPU
/// time on its thread (waiting and sleeping take none) is added to [`SERVER_CPU_NS`].
fn serve(latency: Duration) -> String {
    use std::io::{BufRead, BufReader, Read, Write};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("a loopback port");
    let url = format!("http://{}/v1", listener.local_addr().expect("an address"));
    std::thread::spawn(move || {
        for conn in listener.incoming().flatten() {
            std::thread::spawn(move || {
                let _ = conn.set_nodelay(true);
                let mut w = conn.try_clone().expect("a second handle");
                let mut r = BufReader::new(conn);
                let mut c0 = thread_cpu();
                loop {
                    let (mut line, mut len) = (String::new(), 0usize);
                    // The request line and headers, up to the blank line.
                    loop {
                        line.clear();
                        if r.read_line(&mut line).unwrap_or(0) == 0 {
                            return;
                        }
                        let l = line.trim_end();
                        if l.is_empty() {
                            break;
                        }
                        if let Some(v) = l.to_ascii_lowercase().strip_prefix("content-length:") {
                            len = v.trim().parse().unwrap_or(0);
                        }
                    }
                    let mut body = vec![0; len];
                    if r.read_exact(&mut body).is_err() {
                        return;
                    }
                    ARRIVALS.lock().expect("no thread panicked holding it").push(Instant::now());
                    std::thread::sleep(latency);
                    let head = format!("HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n", REPLY.len());
                    // Counted before the reply goes out, so a client that has its reply
                    // finds this request's server time already added; the write's own
                    // few microseconds go into the next request's count.
                    let now = thread_cpu();
                    SERVER_CPU_NS.fetch_add((now - c0).as_nanos() as u64, std::sync::atomic::Ordering::Relaxed);
                    c0 = now;
                    if w.write_all(head.as_bytes()).and_then(|_| w.write_all(REPLY.as_bytes())).is_err() {
                        return;
                    }
                }
            });
        }
    });
    url
}

/// A rendered builtin frame of `w`×`h` (one of twelve headings in a hallway): what a
/// recording sends, so PNG encoding does the work it does there.
fn frame(w: u32, h: u32, seed: u32) -> Arc<Frame> {
    let scene = histnav::sim::Scene::generate(3);
    let cam = histnav::oracle::env::CameraSpec::with_resolution(w, h);
    let mut f = Frame::blank(w, h);
    let y = scene.house.rooms[0].rect.center().1;
    let pose = histnav::math::Pose2::new(1.0 + 0.1 * (seed % 7) as f64, y, (seed % 12) as f64 * HEADING_STEP);
    histnav::sim::render::Renderer::new().render(&scene, &cam, &pose, &mut f);
    Arc::new(f)
}

/// CPU time of `clock` (`CLOCK_THREAD_CPUTIME_ID`: this thread; `CLOCK_PROCESS_CPUTIME_ID`:
/// the process).
fn cpu_time(clock: libc::clockid_t) -> Duration {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec into the pointer it is given.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

fn thread_cpu() -> Duration {
    cpu_time(libc::CLOCK_THREAD_CPUTIME_ID)
}

/// K client threads, `rounds` requests each: (requests/s, the calling threads' CPU ms per
/// request, the process's CPU ms per request less the server's — the client's whole CPU,
/// its HTTP runtime threads included).
fn measure(url: &str, k: usize, rounds: usize, (w, h): (u32, u32)) -> (f64, f64, f64) {
    let limit = Arc::new(InFlight::default());
    // The clocks start once every client is built (building one loads the TLS roots) and
    // has its connection open (one request first, not counted: a run's client connects
    // once and sends hundreds), and stop when every client has its last reply, before the
    // clients and their frames are dropped.
    let (ready, done) = (std::sync::Barrier::new(k + 1), std::sync::Barrier::new(k + 1));
    let (mut wall, mut whole) = (0.0, Duration::ZERO);
    let cpu: Vec<Duration> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..k)
            .map(|t| {
                let (limit, ready, done) = (limit.clone(), &ready, &done);
                s.spawn(move || {
                    let mut cfg = HttpVlmConfig::new(url, "bench-llava");
                    cfg.concurrency = k;
                    cfg.timeout_ms = 30_000;
                    let mut vlm = HttpVlm::new(cfg, None, t as u64, limit).expect("a client");
                    // The frames exist before the clock starts: the camera made them.
                    let reqs: Vec<VlmRequest> = (0..rounds)
                        .map(|r| VlmRequest {
                            model: "bench-llava".into(),
                            prompt: "You are a robot navigating an indoor environment in search of a bed. Score each direction.".into(),
                            template_sha256: "bench".into(),
                            images: vec![frame(w, h, (t * 1000 + r) as u32)],
                            params: SamplingParams { temperature: 0.0, top_p: 1.0, max_tokens: 64, seed: 1 },
                        })
                        .collect();
                    if let Some(first) = reqs.first() {
                        vlm.query(first).expect("the loopback server answers");
                    }
                    ready.wait();
                    let c0 = thread_cpu();
                    for req in &reqs {
                        vlm.query(req).expect("the loopback server answers");
                    }
                    let spent = thread_cpu() - c0;
                    done.wait();
                    spent
                })
            })
            .collect();
        ready.wait();
        let (start, p0, s0) = (Instant::now(), process_cpu(), server_cpu());
        done.wait();
        wall = start.elapsed().as_secs_f64();
        // Every reply's server time was added before the reply was sent (only the writes'
        // microseconds lag a request behind), so nothing of the server's is left in this.
        whole = (process_cpu() - p0).saturating_sub(server_cpu() - s0);
        hs.into_iter().map(|h| h.join().expect("a client thread")).collect()
    });
    let n = (k * rounds) as f64;
    (n / wall, cpu.iter().map(Duration::as_secs_f64).sum::<f64>() * 1e3 / n, whole.as_secs_f64() * 1e3 / n)
}

/// The mean size of the images sent at `w`×`h` (the data URL's PNG, KiB).
fn png_kib((w, h): (u32, u32)) -> f64 {
    let sizes: Vec<usize> = (0..12)
        .map(|k| {
            let f = frame(w, h, k);
            histnav::oracle::vlm::http::png_data_url(w, h, &f.rgb).map_or(0, |u| u.len())
        })
        .collect();
    sizes.iter().sum::<usize>() as f64 * 0.75 / 1024.0 / sizes.len() as f64
}

fn process_cpu() -> Duration {
    cpu_time(libc::CLOCK_PROCESS_CPUTIME_ID)
}

/// `histnav run` of `episodes` builtin episodes (the paper's agent, `max_steps` each) on
/// `threads` CPU threads with `--vlm-concurrency k`: (requests, requests/s, requests/s
/// between the 10 % and 90 % arrivals, the process's CPU ms per request less the server's,
/// each episode's requests in the set's order).
fn whole_run(
    url: &str,
    threads: usize,
    k: usize,
    episodes: usize,
    max_steps: u32,
    (w, h): (u32, u32),
) -> (u32, f64, Option<f64>, f64, Vec<u32>) {
    use histnav::eval::config::{RunConfig, VlmSpec};
    let prompts = Arc::new(histnav::core::prompt::Prompts::default());
    let camera = histnav::oracle::env::CameraSpec::with_resolution(w, h);
    let mut cfg = RunConfig::new(histnav::core::agent::Policy::Full, camera, &prompts, 0);
    let mut http = HttpVlmConfig::new(url, "bench-llava");
    http.concurrency = k;
    http.timeout_ms = 30_000;
    cfg.vlm = VlmSpec::Http(http);
    cfg.max_steps = max_steps;
    let set = histnav::eval::episodes::generate(episodes, 101);
    ARRIVALS.lock().expect("no thread panicked holding it").clear();
    let (t0, c0, s0) = (Instant::now(), process_cpu(), server_cpu());
    let ctx = histnav::run::RunContext::new(&cfg, &prompts);
    let r = histnav::run::set::run_set(&histnav::run::builtin::Builtin, ctx, &set, threads, Default::default(), &|_, _| Ok(()))
        .expect("the run finishes");
    let (wall, cpu) = (t0.elapsed().as_secs_f64(), (process_cpu() - c0).saturating_sub(server_cpu() - s0).as_secs_f64());
    let n: u32 = r.episodes.iter().map(|e| e.vlm_queries).sum();
    let middle = middle_rate(std::mem::take(&mut *ARRIVALS.lock().expect("no thread panicked holding it")));
    let queries = r.episodes.iter().map(|e| e.vlm_queries).collect();
    (n, n as f64 / wall, middle, cpu * 1e3 / n.max(1) as f64, queries)
}

/// 30° between the bench's headings, written as 0.5236 rad since the first figures in
/// docs/performance.md: the views must stay the ones measured there.
#[allow(clippy::approx_constant)]
const HEADING_STEP: f64 = 0.5236;

fn main() {
    let latency_ms: u64 = std::env::var("LIVE_LATENCY_MS").ok().and_then(|v| v.parse().ok()).unwrap_or(100);
    let rounds: usize = std::env::var("LIVE_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(8);
    let per_k: usize = std::env::var("LIVE_EPISODES_PER_K").ok().and_then(|v| v.parse().ok()).unwrap_or(2).max(1);
    // `cargo bench` passes `--bench`; nothing else is read from the command line.
    let url = serve(Duration::from_millis(latency_ms));
    let only_whole = std::env::var("LIVE_TABLES").is_ok_and(|v| v == "whole");
    println!("loopback server, latency {latency_ms} ms, no batch limit; {rounds} requests per client thread");
    if !only_whole {
        println!("| resolution | K in flight | requests/s | K/L limit | share of K/L | client CPU ms/request, calling thread | client CPU ms/request, all its threads |");
        println!("|---|---|---|---|---|---|---|");
    }
    for res in [(160, 120), (640, 480)].into_iter().filter(|_| !only_whole) {
        println!(
            "<!-- {}x{}: PNG {:.0} KiB per image (raw RGB {:.0} KiB) -->",
            res.0,
            res.1,
            png_kib(res),
            (res.0 * res.1 * 3) as f64 / 1024.0
        );
        for k in [1usize, 8, 32, 64] {
            let (rps, cpu, whole) = measure(&url, k, rounds, res);
            let limit = k as f64 * 1000.0 / latency_ms as f64;
            println!("| {}x{} | {k} | {rps:.1} | {limit:.0} | {:.0} % | {cpu:.2} | {whole:.2} |", res.0, res.1, 100.0 * rps / limit);
        }
    }
    println!();
    println!("whole runs: builtin episodes of the paper's agent ({per_k} per K, at most 30 steps), --threads 2, 160x120");
    println!("| --vlm-concurrency K | episodes | requests | requests/s | K/L limit | share of K/L | share of K/L, requests 10–90 % | the lanes allow: in order; any order | process CPU ms/request, less the server's |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for k in [1usize, 8, 32, 64] {
        let episodes = per_k * k;
        let (n, rps, middle, cpu, queries) = whole_run(&url, 2, k, episodes, 30, (160, 120));
        let limit = k as f64 * 1000.0 / latency_ms as f64;
        let middle = middle.map_or("—".to_string(), |m| format!("{:.0} %", 100.0 * m / limit));
        // With fewer slots in flight than CPU threads, more episodes are in progress than
        // lanes, and the lane model does not apply.
        let lanes = if k >= 2 {
            let ((order, _), (any, optimal)) = (lanes_allow(&queries, k, true), lanes_allow(&queries, k, false));
            format!("{:.1} %; {}{:.1} %", 100.0 * order, if optimal { "" } else { "≥ " }, 100.0 * any)
        } else {
            "—".to_string()
        };
        println!("| {k} | {episodes} | {n} | {rps:.1} | {limit:.0} | {:.0} % | {middle} | {lanes} | {cpu:.2} |", 100.0 * rps / limit);
    }
}
