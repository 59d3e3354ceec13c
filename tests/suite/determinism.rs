//! Determinism as a tested property (docs/ARCHITECTURE.md, "Determinism"): the same episode twice gives the same
//! per-step hash chain; a set gives the same results whatever the thread count.

use histnav::core::agent::Policy;
use histnav::core::prompt::Prompts;
use histnav::eval::config::RunConfig;
use histnav::eval::episodes::generate;
use histnav::oracle::env::CameraSpec;
use histnav::run::builtin::Builtin;
use histnav::run::builtin_world::builtin_env;
use histnav::run::drive;
use histnav::run::oracle_set::OracleSet;
use histnav::run::set::run_set;
use std::sync::Arc;

fn chain(policy: Policy, seed: u64) -> (Vec<String>, String) {
    let prompts = Arc::new(Prompts::default());
    let mut cfg = RunConfig::new(policy, CameraSpec::with_resolution(160, 120), &prompts, seed);
    cfg.agent.map.size = 400;
    cfg.max_steps = 120;
    let set = generate(1, 21);
    let spec = &set.episodes[0];
    let (mut env, _) = builtin_env(&cfg, spec);
    let mut o = OracleSet::new(&cfg, &spec.id).unwrap();
    let mut hashes = Vec::new();
    let (r, _) = drive(&cfg, &prompts, spec, &mut env, o.borrow(&cfg), |rec, _| {
        hashes.push(rec.hash.clone());
        Ok(())
    })
    .unwrap();
    (hashes, serde_json::to_string(&r).unwrap())
}

#[test]
fn same_episode_twice_same_hash_chain() {
    for policy in [Policy::Full, Policy::Fbe] {
        let (a, ra) = chain(policy, 1);
        let (b, rb) = chain(policy, 1);
        assert!(!a.is_empty());
        assert_eq!(a, b, "{policy}: per-step hashes differ between identical runs");
        assert_eq!(ra, rb);
        // Every link differs from the one before (the chain moves every step).
        assert!(a.windows(2).all(|w| w[0] != w[1]));
    }
    // A different oracle seed is a different run: the chain must notice.
    let (a, _) = chain(Policy::Full, 1);
    let (c, _) = chain(Policy::Full, 2);
    assert_ne!(a, c);
}

#[test]
fn thread_count_does_not_change_results() {
    let prompts = Arc::new(Prompts::default());
    let mut cfg = RunConfig::new(Policy::Full, CameraSpec::with_resolution(96, 72), &prompts, 0);
    cfg.agent.map.size = 400;
    cfg.max_steps = 80;
    let set = generate(4, 77);
    let ctx = histnav::run::RunContext::new(&cfg, &prompts);
    let one = run_set(&Builtin, ctx, &set, 1, Default::default(), &|_, _| Ok(())).unwrap();
    let two = run_set(&Builtin, ctx, &set, 2, Default::default(), &|_, _| Ok(())).unwrap();
    let three = run_set(&Builtin, ctx, &set, 3, Default::default(), &|_, _| Ok(())).unwrap();
    let j = |r: &histnav::eval::results::RunResults| serde_json::to_string(r).unwrap();
    assert_eq!(j(&one), j(&two));
    assert_eq!(j(&one), j(&three));
    assert_eq!(
        one.episodes.iter().map(|e| e.id.clone()).collect::<Vec<_>>(),
        set.episodes.iter().map(|e| e.id.clone()).collect::<Vec<_>>()
    );
}
