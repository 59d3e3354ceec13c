//! Charts for `histnav eval plot`: SR and SPL per run with 95 % bootstrap error bars, and
//! success rate against the geodesic start distance.

use crate::eval::results::RunResults;
use crate::eval::table::bootstrap_ci;
use crate::viz::Canvas;

/// Ten distinct colours (a run past ten repeats one).
const COLORS: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

fn legend(c: &mut Canvas, x: i64, y: i64, col: [u8; 3], label: &str) {
    c.rect(x, y, x + 12, y + 10, col);
    c.text(x + 18, y + 1, label, [0, 0, 0], 1);
}

fn axes(c: &mut Canvas, x0: i64, y0: i64, x1: i64, y1: i64, title: &str) {
    c.line(x0, y1, x1, y1, [0, 0, 0], 1);
    c.line(x0, y0, x0, y1, [0, 0, 0], 1);
    for k in 0..=4 {
        let y = y1 - (y1 - y0) * k / 4;
        c.line(x0 - 4, y, x0, y, [0, 0, 0], 1);
        c.line(x0 + 1, y, x1, y, [225, 225, 225], 1);
        c.text(x0 - 40, y - 4, &format!("{:.2}", k as f64 / 4.0), [0, 0, 0], 1);
    }
    c.text(x0, y0 - 22, title, [0, 0, 0], 1);
}

/// SR and SPL of each run, bars with 95 % bootstrap intervals.
pub fn metrics_chart(runs: &[(String, &RunResults)]) -> Canvas {
    let group_w = 60 * runs.len().max(1) as i64 + 40;
    let w = (100 + 2 * group_w + 40) as usize;
    let mut c = Canvas::new(w.max(420), 330 + 16 * runs.len(), [255, 255, 255]);
    let (x0, y0, y1) = (70i64, 50i64, 300i64);
    axes(&mut c, x0, y0, w as i64 - 20, y1, "SR and SPL per run (95% bootstrap CI; builtin simulated world)");
    for (m, metric) in ["SR", "SPL"].iter().enumerate() {
        let gx = x0 + 20 + m as i64 * group_w;
        c.text(gx + group_w / 2 - 20, y1 + 10, metric, [0, 0, 0], 1);
        for (k, (name, r)) in runs.iter().enumerate() {
            let xs: Vec<f64> = r.episodes.iter().map(|e| if m == 0 { e.success as u8 as f64 } else { e.spl }).collect();
            let mean = xs.iter().sum::<f64>() / xs.len().max(1) as f64;
            let (lo, hi) = bootstrap_ci(&xs, 1000, 7);
            let bx = gx + k as i64 * 60;
            let py = |v: f64| y1 - ((y1 - y0) as f64 * v.clamp(0.0, 1.0)) as i64;
            c.rect(bx, py(mean), bx + 40, y1 - 1, COLORS[k % COLORS.len()]);
            c.line(bx + 20, py(lo), bx + 20, py(hi), [0, 0, 0], 2);
            c.line(bx + 12, py(lo), bx + 28, py(lo), [0, 0, 0], 1);
            c.line(bx + 12, py(hi), bx + 28, py(hi), [0, 0, 0], 1);
            c.text(bx, py(mean) - 12, &format!("{mean:.2}"), [0, 0, 0], 1);
            if m == 0 {
                legend(&mut c, x0, 330 + 16 * k as i64, COLORS[k % COLORS.len()], &format!("{} ({})", name, r.config.agent.label()));
            }
        }
    }
    c
}

/// Success rate in bins of geodesic start distance, one curve per run.
pub fn distance_chart(runs: &[(String, &RunResults)]) -> Canvas {
    let mut c = Canvas::new(640, 345 + 16 * runs.len(), [255, 255, 255]);
    let (x0, y0, x1, y1) = (70i64, 50i64, 620i64, 300i64);
    axes(&mut c, x0, y0, x1, y1, "success rate vs geodesic start distance (builtin simulated world)");
    let dmax = runs.iter().flat_map(|(_, r)| r.episodes.iter().map(|e| e.geodesic_distance)).fold(1.0f64, f64::max);
    let bins = 6usize;
    let width = dmax / bins as f64;
    for b in 0..=bins {
        let x = x0 + ((x1 - x0) as f64 * b as f64 / bins as f64) as i64;
        c.line(x, y1, x, y1 + 4, [0, 0, 0], 1);
        c.text(x - 12, y1 + 8, &format!("{:.0}m", b as f64 * width), [0, 0, 0], 1);
    }
    for (k, (name, r)) in runs.iter().enumerate() {
        let col = COLORS[k % COLORS.len()];
        let mut prev: Option<(i64, i64)> = None;
        for b in 0..bins {
            let in_bin: Vec<_> = r.episodes.iter().filter(|e| ((e.geodesic_distance / width) as usize).min(bins - 1) == b).collect();
            if in_bin.is_empty() {
                continue;
            }
            let sr = in_bin.iter().filter(|e| e.success).count() as f64 / in_bin.len() as f64;
            let x = x0 + ((x1 - x0) as f64 * (b as f64 + 0.5) / bins as f64) as i64;
            let y = y1 - ((y1 - y0) as f64 * sr) as i64;
            c.disc(x, y, 4, col);
            if let Some((px, py)) = prev {
                c.line(px, py, x, y, col, 2);
            }
            prev = Some((x, y));
        }
        legend(&mut c, x0, 340 + 16 * k as i64, col, &format!("{} ({})", name, r.config.agent.label()));
    }
    c
}
