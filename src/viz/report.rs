//! `histnav report`: one self-contained HTML page of a set of runs — the summary with
//! 95 % intervals, the failure causes, the charts (inline SVG), and a row per
//! episode linking its picture and animation (files beside the page). The page names no
//! external URL: it opens offline, from a file, on a cluster's login node.

use crate::eval::failure::FailureCause;
use crate::eval::results::breakdown;
use crate::eval::results::{EpisodeResult, RunResults};
use crate::eval::table::{bootstrap_ci, success_ci};
use crate::viz::escape;
use std::collections::BTreeMap;
use std::fmt::Write;

/// The pictures of one episode, as paths relative to the page.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EpisodeFiles {
    pub picture: Option<String>,
    pub animation: Option<String>,
    /// The page of what the VLM was asked and answered (`vlm_page`).
    pub vlm: Option<String>,
}

/// What the VLM was asked and answered in one episode, step by step, from its trace: the
/// task, the prompt as sent, the reply as received, and what histnav parsed from it (the
/// scores, the yes/no, or why nothing) — one self-contained page.
pub fn vlm_page(trace: &crate::run::Trace) -> String {
    let h = &trace.header;
    let mut out = String::new();
    let title = format!("{} {} — VLM", h.episode.id, h.config.agent.policy);
    let _ = write!(out, "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title><style>{STYLE}pre{{white-space:pre-wrap;margin:0;max-width:60em}}td{{vertical-align:top}}</style></head><body>\n", escape(&title));
    let _ = writeln!(
        out,
        "<h1>{}</h1>\n<p class=\"note\">target {}; every VLM request and reply of the episode, as the trace recorded them.</p>",
        escape(&title),
        h.episode.target
    );
    let _ = writeln!(out, "<table id=\"vlm\"><tr><th>step</th><th class=\"l\">task</th><th class=\"l\">prompt</th><th class=\"l\">reply</th><th class=\"l\">parsed</th></tr>");
    let mut asked = 0;
    for rec in &trace.steps {
        let prompts = crate::viz::vlm_prompts(trace, rec.step);
        for (k, x) in rec.vlm.iter().enumerate() {
            asked += 1;
            let parsed = match (&x.error, &x.scores, x.answer, &x.status) {
                (Some(e), _, _, _) => format!("failed: {e}"),
                (_, Some(sc), _, st) => {
                    format!("{} {}", serde_json::to_string(sc).unwrap_or_default(), st.map(|s| format!("({s:?})")).unwrap_or_default())
                }
                (_, _, Some(a), _) => {
                    if a {
                        "yes".into()
                    } else {
                        "no".into()
                    }
                }
                (_, _, _, Some(st)) => format!("{st:?}"),
                _ => "—".into(),
            };
            let _ = writeln!(
                out,
                "<tr><td>{}</td><td class=\"l\">{}</td><td class=\"l\"><details><summary>{}</summary><pre>{}</pre></details></td><td class=\"l\"><pre>{}</pre></td><td class=\"l\">{}</td></tr>",
                rec.step,
                escape(&x.task),
                escape(prompts.get(k).copied().unwrap_or("").lines().find(|l| l.contains("last actions")).unwrap_or("the prompt")),
                escape(prompts.get(k).copied().unwrap_or("")),
                escape(&x.reply),
                escape(&parsed)
            );
        }
    }
    let _ = writeln!(out, "</table>");
    if asked == 0 {
        let _ = writeln!(out, "<p class=\"note\">This policy asked the VLM nothing.</p>");
    }
    let _ = writeln!(out, "</body></html>");
    out
}

/// The key of an episode's files: its id and policy.
pub fn episode_key(e: &EpisodeResult) -> (String, String) {
    (e.id.clone(), e.policy.to_string())
}

/// An URL path component, percent-encoded (file names from episode ids).
fn href(path: &str) -> String {
    let mut out = String::new();
    for b in path.bytes() {
        match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'/' | b'+' => out.push(b as char),
            _ => {
                let _ = write!(out, "%{b:02X}");
            }
        }
    }
    out
}

const STYLE: &str = "body{font-family:system-ui,sans-serif;margin:2em;color:#222}\
table{border-collapse:collapse;margin:1em 0}th,td{border:1px solid #ccc;padding:4px 8px;text-align:right}\
th{background:#f0f0f0}td.l,th.l{text-align:left}.bar{display:inline-block;height:10px;background:#d62728;vertical-align:middle}\
.ok{color:#2ca02c}.fail{color:#d62728}img.thumb{height:120px;vertical-align:middle}svg.chart{max-width:100%;height:auto;border:1px solid #ddd}\
.note{color:#666}";

/// The page. `runs` are named (file stems); `charts` are drawn inline as SVG under their
/// captions; `files` are each episode's pictures.
pub fn report_html(
    runs: &[(String, &RunResults)],
    charts: &[(String, crate::viz::chart::Chart)],
    files: &BTreeMap<(String, String), EpisodeFiles>,
) -> String {
    let mut h = String::new();
    let _ = write!(h, "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>histnav report</title><style>{STYLE}</style></head><body>\n");
    let _ = writeln!(h, "<h1>histnav report</h1>");
    let sims: std::collections::BTreeSet<String> = runs.iter().map(|(_, r)| r.config.sim.clone()).collect();
    let _ = writeln!(
        h,
        "<p class=\"note\" id=\"about\">{} runs, {} episodes; world: {}{}.</p>",
        runs.len(),
        runs.iter().map(|(_, r)| r.episodes.len()).sum::<usize>(),
        escape(&sims.into_iter().collect::<Vec<_>>().join(", ")),
        if runs.iter().any(|(_, r)| r.config.is_builtin()) { " (the builtin world and its oracles are simulations)" } else { "" }
    );
    // Summary.
    let _ = writeln!(h, "<h2>Summary</h2>\n<table id=\"summary\"><tr><th class=\"l\">run</th><th class=\"l\" title=\"the run's fingerprint: the same one means the same run\">fingerprint</th><th class=\"l\">policy</th><th>episodes</th><th>SR [95% CI]</th><th>SPL [95% CI]</th><th>SoftSPL</th><th>DTG (m)</th><th>steps</th></tr>");
    for (name, r) in runs {
        let n = r.episodes.len();
        let sr: Vec<f64> = r.episodes.iter().map(|e| e.success as u8 as f64).collect();
        let spl: Vec<f64> = r.episodes.iter().map(|e| e.spl).collect();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let (a, b) = success_ci(&sr);
        let (c, d) = bootstrap_ci(&spl, 1000, 7);
        let ci = |m: f64, lo: f64, hi: f64| if n == 0 { "n/a".to_string() } else { format!("{m:.3} [{lo:.3}, {hi:.3}]") };
        let _ = writeln!(
            h,
            "<tr><td class=\"l\">{}</td><td class=\"l\"><code>{}</code></td><td class=\"l\">{}</td><td>{n}</td><td>{}</td><td>{}</td><td>{:.3}</td><td>{:.2}</td><td>{:.1}</td></tr>",
            escape(name),
            escape(r.fingerprint.as_deref().map_or("-", crate::eval::fingerprint::short)),
            escape(&r.config.agent.label()),
            ci(mean(&sr), a, b),
            ci(mean(&spl), c, d),
            r.summary.soft_spl,
            r.summary.distance_to_goal,
            r.summary.mean_steps
        );
    }
    let _ = writeln!(h, "</table>");
    // A wrong chat template degrades a run without failing it: the unparseable share, always.
    let shares: Vec<String> = runs
        .iter()
        .map(|(name, r)| format!("{}: {}", escape(name), crate::eval::table::unparseable_share(r).unwrap_or_else(|| "none asked".into())))
        .collect();
    let _ = writeln!(h, "<p class=\"note\" id=\"unparseable\">VLM replies that could not be parsed — {}.</p>", shares.join("; "));
    // Failure causes.
    let _ = writeln!(h, "<h2>Failure causes</h2>\n<p class=\"note\">One cause per failed episode, by the rules of docs/metrics.md; share of each run's episodes.</p>");
    let _ = write!(h, "<table id=\"causes\"><tr><th class=\"l\">cause</th>");
    for (name, r) in runs {
        let _ = write!(h, "<th>{} ({})</th>", escape(name), escape(&r.config.agent.label()));
    }
    let _ = writeln!(h, "</tr>");
    let b: Vec<_> = runs.iter().map(|(_, r)| breakdown(&r.episodes)).collect();
    let cell = |n: usize, of: usize| {
        let share = if of == 0 { 0.0 } else { n as f64 / of as f64 };
        format!("<td>{n} ({:.0}%) <span class=\"bar\" style=\"width:{}px\"></span></td>", 100.0 * share, (60.0 * share).round() as u32)
    };
    for c in FailureCause::ALL {
        if !b.iter().any(|x| x.causes.iter().any(|(k, _)| *k == c)) {
            continue;
        }
        let _ = write!(h, "<tr><td class=\"l\" title=\"{}\">{}</td>", escape(c.in_words()), c.as_str());
        for x in &b {
            let _ = write!(h, "{}", cell(x.causes.iter().find(|(k, _)| *k == c).map_or(0, |(_, n)| *n), x.episodes));
        }
        let _ = writeln!(h, "</tr>");
    }
    let _ = write!(h, "<tr><td class=\"l\">all failures</td>");
    for x in &b {
        let _ = write!(h, "{}", cell(x.failures, x.episodes));
    }
    let _ = write!(h, "</tr><tr><td class=\"l\">failures that never saw the target</td>");
    for x in &b {
        let _ = write!(h, "{}", cell(x.never_saw_target, x.episodes));
    }
    let _ = writeln!(h, "</tr></table>");
    // The comparison a paper makes: the same episodes under two policies.
    let pairs = crate::eval::table::paired_differences(runs);
    if !pairs.is_empty() {
        let _ = writeln!(h, "<h2>Paired differences</h2>\n<p class=\"note\">Each episode under both runs; the mean of the per-episode differences, with a 95 % paired-bootstrap interval.</p>\n<table id=\"paired\"><tr><th class=\"l\">runs</th><th>episodes</th><th>ΔSR [95% CI]</th><th>ΔSPL [95% CI]</th></tr>");
        for p in &pairs {
            let (sr, (a, b)) = p.sr;
            let (spl, (c, d)) = p.spl;
            let _ = writeln!(
                h,
                "<tr><td class=\"l\">{} − {}</td><td>{}</td><td>{sr:+.3} [{a:+.3}, {b:+.3}]</td><td>{spl:+.3} [{c:+.3}, {d:+.3}]</td></tr>",
                escape(&p.a),
                escape(&p.b),
                p.n
            );
        }
        let _ = writeln!(h, "</table>");
        // Every episode once, each run's outcome beside the others'.
        let _ = write!(
            h,
            "<h2>Each episode under every run</h2>\n<table id=\"side-by-side\"><tr><th class=\"l\">episode</th><th class=\"l\">target</th>"
        );
        for (name, _) in runs {
            let _ = write!(h, "<th class=\"l\">{}</th>", escape(name));
        }
        let _ = writeln!(h, "</tr>");
        let mut ids: Vec<(&str, crate::task::Category)> = Vec::new();
        for (_, r) in runs {
            for e in &r.episodes {
                if !ids.iter().any(|(i, _)| *i == e.id) {
                    ids.push((&e.id, e.target));
                }
            }
        }
        for (id, target) in ids {
            let _ = write!(h, "<tr><td class=\"l\">{}</td><td class=\"l\">{target}</td>", escape(id));
            for (_, r) in runs {
                match r.episodes.iter().find(|e| e.id == id) {
                    Some(e) if e.success => {
                        let _ = write!(h, "<td class=\"l ok\">success, SPL {:.2}, {} steps</td>", e.spl, e.steps);
                    }
                    Some(e) => {
                        let cause = e.cause().map_or("failure".to_string(), |c| c.as_str().to_string());
                        let _ = write!(h, "<td class=\"l fail\">{cause}, {} steps</td>", e.steps);
                    }
                    None => {
                        let _ = write!(h, "<td class=\"l note\">not run</td>");
                    }
                }
            }
            let _ = writeln!(h, "</tr>");
        }
        let _ = writeln!(h, "</table>");
    }
    // Charts.
    if !charts.is_empty() {
        let _ = writeln!(h, "<h2>Charts</h2>");
        for (caption, chart) in charts {
            let _ = writeln!(h, "<figure>{}<figcaption>{}</figcaption></figure>", chart.html_element(caption), escape(caption));
        }
    }
    // Episodes.
    let _ = writeln!(h, "<h2>Episodes</h2>\n<table id=\"episodes\"><tr><th class=\"l\">run</th><th class=\"l\">episode</th><th class=\"l\">target</th><th class=\"l\">outcome</th><th>SPL</th><th>steps</th><th class=\"l\">failure cause</th><th class=\"l\">taken for the target</th><th class=\"l\">picture</th><th class=\"l\">animation</th><th class=\"l\">VLM</th></tr>");
    for (name, r) in runs {
        for e in &r.episodes {
            let f = files.get(&episode_key(e)).cloned().unwrap_or_default();
            let cause = e.cause();
            let picture = match &f.picture {
                Some(p) => format!("<a href=\"{0}\"><img class=\"thumb\" alt=\"picture of {1}\" src=\"{0}\"></a>", href(p), escape(&e.id)),
                None => "<span class=\"note\">none</span>".into(),
            };
            let animation = match &f.animation {
                Some(p) => format!("<a href=\"{}\">animation</a>", href(p)),
                None => "<span class=\"note\">none</span>".into(),
            };
            let vlm = match &f.vlm {
                Some(p) => format!("<a href=\"{}\">asked and answered</a>", href(p)),
                None => "<span class=\"note\">none</span>".into(),
            };
            let _ = writeln!(
                h,
                "<tr class=\"episode\"><td class=\"l\">{}</td><td class=\"l\">{}</td><td class=\"l\">{}</td><td class=\"l {}\">{}</td><td>{:.3}</td><td>{}</td><td class=\"l\">{}</td><td class=\"l\">{}</td><td class=\"l\">{picture}</td><td class=\"l\">{animation}</td><td class=\"l\">{vlm}</td></tr>",
                escape(name),
                escape(&e.id),
                e.target,
                if e.success { "ok" } else { "fail" },
                if e.success { "success" } else { "failure" },
                e.spl,
                e.steps,
                cause.map_or(String::new(), |c| c.as_str().to_string()),
                escape(e.taken_for.as_deref().unwrap_or("")),
            );
        }
    }
    let _ = writeln!(h, "</table>\n</body></html>");
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_escaped_and_file_names_are_encoded() {
        assert_eq!(escape("<a href=\"x\">&'"), "&lt;a href=&quot;x&quot;&gt;&amp;&#39;");
        assert_eq!(href("episodes/a b<.png"), "episodes/a%20b%3C.png");
    }
}
