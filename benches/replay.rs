//! Replay throughput and trace size: records one `full` episode at 160×120 and at 640×480
//! (builtin simulated world, simulated oracles), then replays it and reports steps/s and
//! bytes per step, and the verified read `histnav inspect` does. Run: `cargo bench --bench
//! replay`.
#![allow(clippy::disallowed_methods, reason = "a bench measures time")]

use histnav::core::agent::Policy;
use histnav::core::prompt::Prompts;
use histnav::eval::config::RunConfig;
use histnav::eval::episodes::generate;
use histnav::oracle::env::CameraSpec;
use histnav::run::builtin::record_builtin;
use histnav::run::replay::replay_trace;
use histnav::run::{read_trace, read_trace_verified};
use std::sync::Arc;
use std::time::Instant;

fn main() {
    let prompts = Arc::new(Prompts::default());
    let dir = std::env::temp_dir().join(format!("histnav-replay-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    println!("| resolution | steps | file bytes | bytes/step | read ms | replay ms (agent thread + read-ahead thread) | steps/s | verified read ms |");
    println!("|---|---|---|---|---|---|---|---|");
    for (w, h) in [(160u32, 120u32), (640, 480)] {
        let cfg = RunConfig::new(Policy::Full, CameraSpec::with_resolution(w, h), &prompts, 0);
        // A long episode: the one with the most steps among the first few of builtin:8@2024.
        let set = generate(8, 2024);
        let spec = &set.episodes[4];
        let path = dir.join(format!("{w}x{h}.mcap"));
        let r = record_builtin(&cfg, &prompts, spec, &path).unwrap().result;
        let bytes = std::fs::metadata(&path).unwrap().len();
        let mut read_ms = Vec::new();
        let mut replay_ms = Vec::new();
        let mut verified_ms = Vec::new();
        for _ in 0..3 {
            let t0 = Instant::now();
            let t = read_trace(&path).unwrap();
            let t1 = Instant::now();
            let o = replay_trace(&t, None).unwrap();
            let t2 = Instant::now();
            assert!(o.reproduced);
            read_ms.push((t1 - t0).as_secs_f64() * 1e3);
            replay_ms.push((t2 - t1).as_secs_f64() * 1e3);
            // What `histnav inspect` does: every chunk unpacked, every blob hashed.
            let t3 = Instant::now();
            let v = read_trace_verified(&path).unwrap();
            assert!(v.is_complete());
            verified_ms.push(t3.elapsed().as_secs_f64() * 1e3);
        }
        verified_ms.sort_by(|a, b| a.total_cmp(b));
        read_ms.sort_by(|a, b| a.total_cmp(b));
        replay_ms.sort_by(|a, b| a.total_cmp(b));
        let (rd, rp) = (read_ms[1], replay_ms[1]);
        println!(
            "| {w}×{h} | {} | {bytes} | {:.0} | {rd:.0} | {rp:.0} | {:.0} | {:.0} |",
            r.steps,
            bytes as f64 / r.steps as f64,
            r.steps as f64 / ((rd + rp) / 1e3),
            verified_ms[1]
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
