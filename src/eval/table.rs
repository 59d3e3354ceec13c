//! Plain-text result tables: one run, or several policies side by side.

use crate::eval::failure::{Breakdown, FailureCause};
use crate::eval::results::breakdown;
use crate::eval::results::RunResults;
use std::fmt::Write;

/// The results table `run` and `replay` print: one column block per run.
pub fn results_table(runs: &[&RunResults]) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "{:<12} {:>8} {:>7} {:>7} {:>8} {:>7} {:>7}", "policy", "episodes", "SR", "SPL", "SoftSPL", "DTG(m)", "steps");
    for r in runs {
        let s = &r.summary;
        // No episode: no rate to state (never "0.000" or "-0.0").
        let v = |x: f64, prec: usize| if s.episodes == 0 { "n/a".to_string() } else { format!("{:.*}", prec, x + 0.0) };
        let _ = writeln!(
            out,
            "{:<12} {:>8} {:>7} {:>7} {:>8} {:>7} {:>7}",
            &r.config.agent.label(),
            s.episodes,
            v(s.success_rate, 3),
            v(s.spl, 3),
            v(s.soft_spl, 3),
            v(s.distance_to_goal, 2),
            v(s.mean_steps, 1)
        );
    }
    let _ = writeln!(out);
    let _ = write!(out, "{:<12} {:>4}", "category", "n");
    for r in runs {
        let _ = write!(out, " {:>13}", format!("{} SR/SPL", short(r.config.agent.policy.as_str())));
    }
    let _ = writeln!(out);
    let cats: std::collections::BTreeSet<_> = runs.iter().flat_map(|r| r.summary.per_category.keys().copied()).collect();
    for c in cats {
        let n = runs.first().and_then(|r| r.summary.per_category.get(&c)).map_or(0, |a| a.episodes);
        let _ = write!(out, "{:<12} {:>4}", c.as_str(), n);
        for r in runs {
            match r.summary.per_category.get(&c) {
                Some(a) => {
                    let _ = write!(out, " {:>13}", format!("{:.2}/{:.2}", a.success_rate, a.spl));
                }
                None => {
                    let _ = write!(out, " {:>13}", "-");
                }
            }
        }
        let _ = writeln!(out);
    }
    let named: Vec<(String, &RunResults)> = runs.iter().map(|r| (String::new(), *r)).collect();
    let _ = writeln!(out);
    out.push_str(&causes_columns(&named));
    out.push_str(&unparseable_line(runs.iter().map(|r| (r.config.agent.label(), *r))));
    out.push_str(&fingerprint_line(runs.iter().map(|r| (r.config.agent.label(), *r))));
    out
}

/// A run's VLM replies that could not be parsed: (unparseable, replies parsed or not).
pub fn unparseable(r: &RunResults) -> (u32, u32) {
    r.episodes.iter().fold((0, 0), |(u, n), e| {
        let p = &e.vlm_parse;
        (u + p.unparseable, n + p.ok + p.partial + p.unparseable)
    })
}

/// A run's unparseable share in words, "3.1 % (12 of 388)"; None when it asked nothing.
pub fn unparseable_share(r: &RunResults) -> Option<String> {
    match unparseable(r) {
        (_, 0) => None,
        (u, n) => Some(format!("{:.1} % ({u} of {n})", 100.0 * u as f64 / n as f64)),
    }
}

/// "VLM replies unparseable: full 3.1 % (12 of 388), fbe — (asks none)": a wrong chat
/// template degrades a run without failing it, so the share is always shown.
fn unparseable_line<'a>(runs: impl Iterator<Item = (String, &'a RunResults)>) -> String {
    let parts: Vec<String> =
        runs.map(|(name, r)| format!("{name} {}", unparseable_share(r).unwrap_or_else(|| "— (asks none)".into()))).collect();
    format!("\nVLM replies unparseable: {}\n", parts.join(", "))
}

/// "run fingerprints: full 1a2b3c4d5e6f, fbe …" (the short fingerprint of each run that has
/// one; nothing when none has): two tables with the same line come from the same runs.
fn fingerprint_line<'a>(runs: impl Iterator<Item = (String, &'a RunResults)>) -> String {
    let named: Vec<String> =
        runs.filter_map(|(name, r)| r.fingerprint.as_deref().map(|f| format!("{name} {}", crate::eval::fingerprint::short(f)))).collect();
    if named.is_empty() {
        String::new()
    } else {
        format!("\nrun fingerprints: {}\n", named.join(", "))
    }
}

/// The unparseable-reply line of [`results_table`], for named runs (`eval table`).
pub fn unparseable_summary(runs: &[(String, &RunResults)]) -> String {
    unparseable_line(runs.iter().map(|(n, r)| (n.clone(), *r)))
}

/// Failure causes, one row per cause, one column per run: "count (share of episodes)".
fn causes_columns(runs: &[(String, &RunResults)]) -> String {
    let mut out = String::new();
    let b: Vec<Breakdown> = runs.iter().map(|(_, r)| breakdown(&r.episodes)).collect();
    let _ = write!(out, "{:<28}", "failure cause");
    for (_, r) in runs {
        let _ = write!(out, " {:>13}", short(r.config.agent.policy.as_str()));
    }
    let _ = writeln!(out);
    let cell = |n: usize, of: usize| if of == 0 { "-".to_string() } else { format!("{n} ({:.0}%)", 100.0 * n as f64 / of as f64) };
    for c in FailureCause::ALL {
        if b.iter().all(|x| !x.causes.iter().any(|(k, _)| *k == c)) {
            continue;
        }
        let _ = write!(out, "{:<28}", c.as_str());
        for x in &b {
            let n = x.causes.iter().find(|(k, _)| *k == c).map_or(0, |(_, n)| *n);
            let _ = write!(out, " {:>13}", cell(n, x.episodes));
        }
        let _ = writeln!(out);
    }
    for (label, f) in
        [("all failures", (|x: &Breakdown| x.failures) as fn(&Breakdown) -> usize), ("  never saw the target", |x| x.never_saw_target)]
    {
        let _ = write!(out, "{label:<28}");
        for x in &b {
            let _ = write!(out, " {:>13}", cell(f(x), x.episodes));
        }
        let _ = writeln!(out);
    }
    out
}

/// Failure causes per run and policy (docs/metrics.md): count and share of the run's
/// episodes for each cause, all failures, and the failures that never saw the target;
/// Markdown, or CSV.
pub fn failure_table(runs: &[(String, &RunResults)], csv: bool) -> String {
    let mut out = String::new();
    if csv {
        let _ = writeln!(out, "run,policy,cause,count,episodes,share");
    } else {
        let _ = writeln!(out, "| run | policy | failure cause | n | share of episodes |");
        let _ = writeln!(out, "|---|---|---|---|---|");
    }
    for (name, r) in runs {
        let b = breakdown(&r.episodes);
        let p = r.config.agent.label();
        let mut rows: Vec<(String, usize)> = b.causes.iter().map(|(c, n)| (c.as_str().to_string(), *n)).collect();
        rows.push(("all_failures".into(), b.failures));
        rows.push(("never_saw_target".into(), b.never_saw_target));
        for (cause, n) in rows {
            let share = if b.episodes == 0 { f64::NAN } else { n as f64 / b.episodes as f64 };
            if csv {
                let _ = writeln!(out, "{name},{p},{cause},{n},{},{share:.4}", b.episodes);
            } else {
                let _ = writeln!(out, "| {name} | {p} | {} | {n} | {:.1} % |", cause.replace('_', " "), 100.0 * share);
            }
        }
    }
    out
}

fn short(p: &str) -> &str {
    match p {
        "no-history" => "nohist",
        other => other,
    }
}

/// The 95 % Wilson score interval of a success rate: `successes` of `n` (docs/metrics.md).
/// Unlike a percentile bootstrap it does not collapse at 0 or 1 (8 successes of 8 give
/// [0.68, 1.00], not [1.00, 1.00]); (0, 0) for no episode.
pub fn wilson_ci(successes: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 0.0);
    }
    let (z, n_f) = (1.959_963_984_540_054_f64, n as f64);
    let p = successes as f64 / n_f;
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n_f)) / (1.0 + z2 / n_f);
    let half = z / (1.0 + z2 / n_f) * (p * (1.0 - p) / n_f + z2 / (4.0 * n_f * n_f)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// Two runs compared on the episodes both ran (by id): the mean of each episode's
/// difference and its 95 % paired-bootstrap interval — the comparison a paper makes, and
/// tighter than two separate intervals when the runs share their hard episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct Paired {
    /// The two runs' names (`a − b`).
    pub a: String,
    pub b: String,
    /// Episodes both ran.
    pub n: usize,
    pub sr: (f64, (f64, f64)),
    pub spl: (f64, (f64, f64)),
}

/// Every pair of runs (earlier − later, in the order given), on their common episodes.
pub fn paired_differences(runs: &[(String, &RunResults)]) -> Vec<Paired> {
    let mut out = Vec::new();
    for (i, (na, ra)) in runs.iter().enumerate() {
        for (nb, rb) in &runs[i + 1..] {
            let by_id: std::collections::BTreeMap<&str, &crate::eval::results::EpisodeResult> =
                rb.episodes.iter().map(|e| (e.id.as_str(), e)).collect();
            let (mut dsr, mut dspl) = (Vec::new(), Vec::new());
            for e in &ra.episodes {
                if let Some(o) = by_id.get(e.id.as_str()) {
                    dsr.push(e.success as u8 as f64 - o.success as u8 as f64);
                    dspl.push(e.spl - o.spl);
                }
            }
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
            out.push(Paired {
                a: na.clone(),
                b: nb.clone(),
                n: dsr.len(),
                sr: (mean(&dsr), bootstrap_ci(&dsr, 1000, 7)),
                spl: (mean(&dspl), bootstrap_ci(&dspl, 1000, 7)),
            });
        }
    }
    out
}

/// The paired differences as Markdown (nothing for fewer than two runs).
pub fn paired_table(runs: &[(String, &RunResults)]) -> String {
    let pairs = paired_differences(runs);
    if pairs.is_empty() {
        return String::new();
    }
    let mut out = String::from("\n| paired difference (same episodes) | n | ΔSR [95% CI] | ΔSPL [95% CI] |\n|---|---|---|---|\n");
    for p in pairs {
        let (sr, (a, b)) = p.sr;
        let (spl, (c, d)) = p.spl;
        let _ = writeln!(out, "| {} − {} | {} | {sr:+.3} [{a:+.3}, {b:+.3}] | {spl:+.3} [{c:+.3}, {d:+.3}] |", p.a, p.b, p.n);
    }
    out
}

/// The Wilson interval of a run's (or a group's) success rate.
pub fn success_ci(successes: &[f64]) -> (f64, f64) {
    wilson_ci(successes.iter().filter(|&&s| s > 0.5).count(), successes.len())
}

/// A 95 % percentile-bootstrap confidence interval of a mean, from a seeded ChaCha stream
/// (`resamples` draws with replacement), so the same inputs give the same interval.
pub fn bootstrap_ci(xs: &[f64], resamples: usize, seed: u64) -> (f64, f64) {
    use rand::{Rng, SeedableRng};
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let n = xs.len();
    let mut means: Vec<f64> = (0..resamples.max(1)).map(|_| (0..n).map(|_| xs[rng.random_range(0..n)]).sum::<f64>() / n as f64).collect();
    means.sort_by(|a, b| a.total_cmp(b));
    let at = |q: f64| means[((q * (means.len() - 1) as f64).round() as usize).min(means.len() - 1)];
    (at(0.025), at(0.975))
}

/// Policies side by side with 95 % intervals (Wilson for SR, percentile bootstrap for
/// SPL), as Markdown or CSV.
pub fn comparison_table(runs: &[(String, &RunResults)], csv: bool) -> String {
    let mut out = String::new();
    if csv {
        let _ = writeln!(out, "run,policy,category,episodes,sr,sr_lo,sr_hi,spl,spl_lo,spl_hi,soft_spl,distance_to_goal,fingerprint");
    } else {
        let _ = writeln!(out, "| run | fingerprint | policy | category | n | SR [95% CI] | SPL [95% CI] | SoftSPL | DTG (m) |");
        let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|");
    }
    for (name, r) in runs {
        let mut groups: Vec<(String, Vec<&crate::eval::results::EpisodeResult>)> = vec![("all".into(), r.episodes.iter().collect())];
        for c in r.summary.per_category.keys() {
            groups.push((c.as_str().into(), r.episodes.iter().filter(|e| e.target == *c).collect()));
        }
        for (cat, eps) in groups {
            let sr: Vec<f64> = eps.iter().map(|e| e.success as u8 as f64).collect();
            let spl: Vec<f64> = eps.iter().map(|e| e.spl).collect();
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
            let soft = mean(&eps.iter().map(|e| e.soft_spl).collect::<Vec<_>>());
            let dtg = mean(&eps.iter().map(|e| e.distance_to_goal).collect::<Vec<_>>());
            let (a, b) = success_ci(&sr);
            let (c, d) = bootstrap_ci(&spl, 1000, 7);
            let p = r.config.agent.label();
            let fp = r.fingerprint.as_deref().map_or("-", crate::eval::fingerprint::short);
            if csv {
                let _ = writeln!(
                    out,
                    "{name},{p},{cat},{},{:.4},{a:.4},{b:.4},{:.4},{c:.4},{d:.4},{soft:.4},{dtg:.4},{fp}",
                    eps.len(),
                    mean(&sr),
                    mean(&spl)
                );
            } else {
                let _ = writeln!(
                    out,
                    "| {name} | {fp} | {p} | {cat} | {} | {:.3} [{a:.3}, {b:.3}] | {:.3} [{c:.3}, {d:.3}] | {soft:.3} | {dtg:.2} |",
                    eps.len(),
                    mean(&sr),
                    mean(&spl)
                );
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::config::RunConfig;
    use crate::eval::metrics::summarize;

    #[test]
    fn an_empty_run_reads_n_a_not_zero() {
        let cfg = RunConfig::new(crate::core::agent::Policy::Full, Default::default(), &Default::default(), 0);
        let r = RunResults { fingerprint: None, summary: summarize(&[]), episodes: Vec::new(), config: cfg, episode_set: "empty".into() };
        let t = results_table(&[&r]);
        let row = t.lines().nth(1).unwrap();
        assert!(row.contains("n/a") && !row.contains("0.000") && !row.contains("-0"), "{row}");
    }
}
