//! Plain-text result tables: one run, or several policies side by side.

use crate::eval::runner::RunResults;
use std::fmt::Write;

/// The results table `run` and `replay` print: one column block per run.
pub fn results_table(runs: &[&RunResults]) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "{:<12} {:>8} {:>7} {:>7} {:>8} {:>7} {:>7}", "policy", "episodes", "SR", "SPL", "SoftSPL", "DTG(m)", "steps");
    for r in runs {
        let s = &r.summary;
        let _ = writeln!(
            out,
            "{:<12} {:>8} {:>7.3} {:>7.3} {:>8.3} {:>7.2} {:>7.1}",
            r.config.agent.policy.as_str(),
            s.episodes,
            s.success_rate,
            s.spl,
            s.soft_spl,
            s.distance_to_goal,
            s.mean_steps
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
    out
}

fn short(p: &str) -> &str {
    match p {
        "no-history" => "nohist",
        other => other,
    }
}
