//! Charts for `histnav eval plot` and reports: SR and SPL per run with 95 % bootstrap
//! error bars, and success rate against the geodesic start distance with the episodes
//! counted per bin.
//!
//! Each policy has one colour wherever it is drawn ([`policy_color`]), so a chart of
//! `fbe` and `full` reads the same whichever file came first. A chart is a
//! [`Chart`], written as SVG (crisp at any size) and PNG; it is
//! sized to its text, and no label leaves it or overlaps a bar, a point or another label
//! (tested on the marks, with every rate at 0 and at 1).

use crate::core::agent::Policy;
use crate::eval::results::RunResults;
use crate::eval::table::{bootstrap_ci, success_ci};
use crate::viz::chart::Chart;

/// One colour per policy (tab10's first four).
pub fn policy_color(p: Policy) -> [u8; 3] {
    match p {
        Policy::Full => [31, 119, 180],
        Policy::NoHistory => [255, 127, 14],
        Policy::Fbe => [44, 160, 44],
        Policy::Vlfm => [214, 39, 40],
    }
}

/// The colour of run `k`: its policy's, lightened for a second run of the same policy
/// (a variant such as `full+flip-flop`), so the two stay apart.
fn run_color(runs: &[(String, &RunResults)], k: usize) -> [u8; 3] {
    let p = runs[k].1.config.agent.policy;
    let earlier = runs[..k].iter().filter(|(_, r)| r.config.agent.policy == p).count();
    let c = policy_color(p);
    let t = (0.35 * earlier as f64).min(0.7);
    [0, 1, 2].map(|i| (c[i] as f64 + (255.0 - c[i] as f64) * t) as u8)
}

fn run_label(name: &str, r: &RunResults) -> String {
    let n = r.episodes.len();
    if name.is_empty() {
        format!("{} ({n} episodes)", r.config.agent.label())
    } else {
        format!("{name}: {} ({n} episodes)", r.config.agent.label())
    }
}

fn legend(c: &mut Chart, x: i64, y: i64, col: [u8; 3], label: &str) {
    c.rect(x, y, x + 12, y + 10, col);
    c.text(x + 18, y + 1, label, [0, 0, 0]);
}

/// The top of the plot area (rate 1): the title and the y label above it, and room for a
/// value label over a whisker at 1.
const PLOT_TOP: i64 = 64;

/// Axes with a 0–1 scale, a title above and a y label beside.
fn axes(c: &mut Chart, x0: i64, y0: i64, x1: i64, y1: i64, title: &str, y_label: &str) {
    c.rule(x0, y1, x1, y1, [0, 0, 0]);
    c.rule(x0, y0, x0, y1, [0, 0, 0]);
    for k in 0..=4 {
        let y = y1 - (y1 - y0) * k / 4;
        c.rule(x0 - 4, y, x0, y, [0, 0, 0]);
        c.rule(x0 + 1, y, x1, y, [225, 225, 225]);
        c.text(x0 - 40, y - 4, &format!("{:.2}", k as f64 / 4.0), [0, 0, 0]);
    }
    c.text(10, 10, title, [0, 0, 0]);
    c.text(10, 30, y_label, [60, 60, 60]);
}

/// The width a chart needs for its title, legend and plot area.
fn width_for(plot_w: i64, title: &str, labels: &[String]) -> i64 {
    let text = labels.iter().map(|l| 70 + 18 + Chart::text_width(l)).chain([10 + Chart::text_width(title)]).max().unwrap_or(0);
    plot_w.max(text) + 20
}

/// SR and SPL of each run, bars with 95 % intervals (Wilson for SR, a percentile bootstrap
/// for SPL, docs/metrics.md); the mean is written above the interval's upper whisker,
/// clear of it.
pub fn metrics_chart(runs: &[(String, &RunResults)]) -> Chart {
    let title = "SR and SPL per run, 95% intervals (builtin simulated world)";
    let labels: Vec<String> = runs.iter().map(|(n, r)| run_label(n, r)).collect();
    let group_w = 60 * runs.len().max(1) as i64 + 40;
    let (x0, y0, y1) = (70i64, PLOT_TOP, 310i64);
    let plot_w = x0 + 20 + 2 * group_w + 20;
    let w = width_for(plot_w, title, &labels);
    let mut c = Chart::new(w, y1 + 40 + 16 * runs.len() as i64);
    axes(&mut c, x0, y0, plot_w - 10, y1, title, "rate (0-1)");
    for (m, metric) in ["SR", "SPL"].iter().enumerate() {
        let gx = x0 + 20 + m as i64 * group_w;
        c.text(gx + (group_w - 40) / 2 - 8, y1 + 8, metric, [0, 0, 0]);
        for (k, (_, r)) in runs.iter().enumerate() {
            let xs: Vec<f64> = r.episodes.iter().map(|e| if m == 0 { e.success as u8 as f64 } else { e.spl }).collect();
            let mean = xs.iter().sum::<f64>() / xs.len().max(1) as f64;
            let (lo, hi) = if m == 0 { success_ci(&xs) } else { bootstrap_ci(&xs, 1000, 7) };
            let (lo, hi) = if xs.is_empty() { (0.0, 0.0) } else { (lo, hi) };
            let bx = gx + k as i64 * 60;
            let py = |v: f64| y1 - ((y1 - y0) as f64 * v.clamp(0.0, 1.0)) as i64;
            c.rect(bx, py(mean), bx + 40, y1 - 1, run_color(runs, k));
            c.line(bx + 20, py(lo), bx + 20, py(hi), [0, 0, 0], 2);
            c.line(bx + 12, py(lo), bx + 28, py(lo), [0, 0, 0], 1);
            c.line(bx + 12, py(hi), bx + 28, py(hi), [0, 0, 0], 1);
            // Above the whisker's cap with a gap, also when the interval reaches 1
            // (PLOT_TOP leaves the room).
            c.text(bx + 4, py(hi) - 15, &format!("{mean:.2}"), [0, 0, 0]);
        }
    }
    for (k, l) in labels.iter().enumerate() {
        legend(&mut c, x0, y1 + 30 + 16 * k as i64, run_color(runs, k), l);
    }
    c
}

/// Success rate in bins of geodesic start distance, one curve per run; under the axis,
/// each run's episode count per bin (a rate over 1 episode is not a rate over 30).
pub fn distance_chart(runs: &[(String, &RunResults)]) -> Chart {
    let title = "success rate vs geodesic start distance (builtin simulated world)";
    let labels: Vec<String> = runs.iter().map(|(n, r)| run_label(n, r)).collect();
    let (x0, y0, x1, y1) = (70i64, PLOT_TOP, 620i64, 310i64);
    let counts_y = y1 + 36;
    let legend_y = counts_y + 14 * runs.len() as i64 + 12;
    let w = width_for(x1 + 20, title, &labels);
    let mut c = Chart::new(w, legend_y + 16 * runs.len() as i64 + 6);
    axes(&mut c, x0, y0, x1, y1, title, "success rate");
    let dmax =
        runs.iter().flat_map(|(_, r)| r.episodes.iter().map(|e| e.geodesic_distance)).filter(|d| d.is_finite()).fold(1.0f64, f64::max);
    let bins = 6usize;
    let width = dmax / bins as f64;
    for b in 0..=bins {
        let x = x0 + ((x1 - x0) as f64 * b as f64 / bins as f64) as i64;
        c.rule(x, y1, x, y1 + 4, [0, 0, 0]);
        let t = format!("{:.0}m", b as f64 * width);
        c.text(x - Chart::text_width(&t) / 2, y1 + 8, &t, [0, 0, 0]);
    }
    c.text(x1 - Chart::text_width("geodesic start distance"), y1 + 22, "geodesic start distance", [60, 60, 60]);
    c.text(10, counts_y - 2, "n per bin", [60, 60, 60]);
    for (k, (_, r)) in runs.iter().enumerate() {
        let col = run_color(runs, k);
        let mut prev: Option<(i64, i64)> = None;
        let row_y = counts_y + 14 * k as i64;
        for b in 0..bins {
            let in_bin: Vec<_> = r.episodes.iter().filter(|e| ((e.geodesic_distance / width) as usize).min(bins - 1) == b).collect();
            let xc = x0 + ((x1 - x0) as f64 * (b as f64 + 0.5) / bins as f64) as i64;
            let n = format!("{}", in_bin.len());
            c.rect(xc - 16, row_y - 1, xc - 11, row_y + 7, col);
            c.text(xc - 6, row_y, &n, [0, 0, 0]);
            if in_bin.is_empty() {
                continue;
            }
            let sr = in_bin.iter().filter(|e| e.success).count() as f64 / in_bin.len() as f64;
            let y = y1 - ((y1 - y0) as f64 * sr) as i64;
            c.disc(xc, y, 4, col);
            if let Some((px, py)) = prev {
                c.line(px, py, xc, y, col, 2);
            }
            prev = Some((xc, y));
        }
    }
    for (k, l) in labels.iter().enumerate() {
        legend(&mut c, x0, legend_y + 16 * k as i64, run_color(runs, k), l);
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::config::RunConfig;
    use crate::eval::metrics::summarize;

    fn run(policy: Policy, n: usize) -> RunResults {
        run_with(policy, n, |i| i % 2 == 0)
    }

    fn run_with(policy: Policy, n: usize, success: impl Fn(usize) -> bool) -> RunResults {
        let cfg = RunConfig::new(policy, Default::default(), &Default::default(), 0);
        let spec = crate::eval::episodes::EpisodeSpec {
            id: "e".into(),
            scene_seed: 1,
            target: crate::task::Category::Bed,
            start: Default::default(),
            geodesic_distance: 3.0,
            misplaced: None,
        };
        let eps = (0..n)
            .map(|i| {
                let mut e = crate::eval::results::EpisodeResult::env_failure(&spec, policy, "x".into());
                e.geodesic_distance = 1.0 + i as f64;
                e.success = success(i);
                e.spl = if e.success { 1.0 } else { 0.0 };
                e
            })
            .collect();
        RunResults { fingerprint: None, summary: summarize(&[]), episodes: eps, config: cfg, episode_set: "s".into() }
    }

    #[test]
    fn charts_keep_every_label_inside_and_colour_runs_by_policy_not_by_order() {
        let (a, b) = (run(Policy::Fbe, 7), run(Policy::Full, 5));
        let long = "a-results-file-name-long-enough-to-need-a-wider-canvas-than-the-plot".to_string();
        for runs in [vec![(long.clone(), &a), ("full".into(), &b)], vec![(String::new(), &b)]] {
            for chart in [metrics_chart(&runs), distance_chart(&runs)] {
                assert!(chart.clipped_labels().is_empty(), "ran off the chart: {:?}", chart.clipped_labels());
                assert!(!chart.to_canvas().clipped_text);
            }
        }
        let ab = [("a".to_string(), &a), ("b".to_string(), &b)];
        let ba = [("b".to_string(), &b), ("a".to_string(), &a)];
        assert_eq!(run_color(&ab, 0), run_color(&ba, 1));
        assert_eq!(run_color(&ab, 0), policy_color(Policy::Fbe));
        // A second run of one policy is told apart.
        let aa = [("a".to_string(), &a), ("a2".to_string(), &a)];
        assert_ne!(run_color(&aa, 0), run_color(&aa, 1));
    }

    #[test]
    fn no_label_overlaps_a_bar_a_point_or_another_label_with_rates_at_zero_and_at_one() {
        let all = run_with(Policy::Full, 8, |_| true);
        let none = run_with(Policy::Fbe, 8, |_| false);
        let half = run(Policy::Vlfm, 9);
        let four = [("all".to_string(), &all), ("none".to_string(), &none), ("half".to_string(), &half), ("all-again".to_string(), &all)];
        for runs in [&four[..], &four[..1], &four[1..2]] {
            for chart in [metrics_chart(runs), distance_chart(runs)] {
                let bad = chart.overlapping_labels();
                assert!(bad.is_empty(), "{bad:#?}");
            }
        }
    }
}
