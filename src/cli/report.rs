//! `histnav report`: results files → `DIR/index.html` (self-contained) and
//! `DIR/episodes/` (each episode's picture and animation).

use super::{CliError, CliResult};
use clap::Args;
use histnav::eval::results::RunResults;
use histnav::viz::report::{episode_key, report_html, EpisodeFiles};
use std::collections::BTreeMap;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Results files of `histnav run` (one per policy).
    #[arg(required = true)]
    pub results: Vec<PathBuf>,
    /// The directory the page (index.html) and its episodes/ folder are written into.
    #[arg(long)]
    pub out: PathBuf,
    /// Traces (files or directories) of these episodes: each is replayed and drawn into
    /// DIR/episodes (picture and animation); nothing is re-run.
    #[arg(long, num_args = 1..)]
    pub traces: Vec<PathBuf>,
    /// With --traces: pictures only, no animations (faster).
    #[arg(long)]
    pub no_animations: bool,
    /// A directory of pictures drawn before (`run --render` or `replay --render`:
    /// `<id>.<policy>.png` and `.gif`), copied into DIR/episodes.
    #[arg(long)]
    pub pictures: Option<PathBuf>,
    /// Worker threads for drawing, 1–1024.
    #[arg(long, default_value_t = super::args::default_threads(), value_parser = super::args::parse_threads)]
    pub threads: usize,
    /// The largest results file read.
    #[arg(long, default_value_t = super::args::ByteSize(histnav::eval::results_file::MAX_RESULTS_FILE_BYTES), value_parser = super::args::parse_bytes)]
    pub max_results_file_bytes: super::args::ByteSize,
}

pub fn main(a: ReportArgs) -> CliResult {
    let runs = super::eval::load_runs(&a.results, a.max_results_file_bytes.0)?;
    let wanted: std::collections::BTreeSet<(String, String)> = runs.iter().flat_map(|(_, r)| r.episodes.iter().map(episode_key)).collect();
    let episodes_dir = a.out.join("episodes");
    std::fs::create_dir_all(&episodes_dir)
        .map_err(|e| CliError::usage(anyhow::anyhow!("cannot create {}: {e}", episodes_dir.display())))?;
    let mut files: BTreeMap<(String, String), EpisodeFiles> = BTreeMap::new();
    let rel = |p: &std::path::Path| p.file_name().map(|n| format!("episodes/{}", n.to_string_lossy()));
    if let Some(dir) = &a.pictures {
        if !dir.is_dir() {
            return Err(CliError::usage(anyhow::anyhow!("--pictures {}: not a directory", dir.display())));
        }
        for (id, policy) in &wanted {
            let mut f = EpisodeFiles::default();
            for (ext, slot) in [("png", &mut f.picture), ("gif", &mut f.animation)] {
                let name = format!("{id}.{policy}.{ext}");
                let src = dir.join(&name);
                if src.is_file() {
                    let dest = episodes_dir.join(&name);
                    std::fs::copy(&src, &dest)
                        .map_err(|e| CliError::failure(anyhow::anyhow!("cannot copy {} to {}: {e}", src.display(), dest.display())))?;
                    *slot = rel(&dest);
                }
            }
            files.insert((id.clone(), policy.clone()), f);
        }
    }
    if !a.traces.is_empty() {
        let traces = super::args::trace_files(&a.traces)?;
        let opts = histnav::viz::replayed::RenderOptions { animate: !a.no_animations, ..Default::default() };
        let drawn = histnav::run::queue::each_trace(&traces, a.threads, a.threads, |_, t| {
            let t = t.map_err(|e| e.to_string())?;
            let key = (t.header.episode.id.clone(), t.header.config.agent.policy.to_string());
            if !wanted.contains(&key) {
                return Ok(None);
            }
            let page = episodes_dir.join(format!("{}.{}.vlm.html", key.0, key.1));
            std::fs::write(&page, histnav::viz::report::vlm_page(&t)).map_err(|e| format!("cannot write {}: {e}", page.display()))?;
            histnav::viz::replayed::render_trace(&t, &episodes_dir, &opts).map(|r| Some((key, r, page))).map_err(|e| e.to_string())
        });
        let mut failed = 0;
        for d in drawn.into_iter().flatten() {
            match d {
                Ok(Some((key, r, page))) => {
                    files.insert(
                        key,
                        EpisodeFiles { picture: rel(&r.picture), animation: r.animation.as_deref().and_then(rel), vlm: rel(&page) },
                    );
                }
                Ok(None) => {}
                Err(e) => {
                    eprintln!("error: not drawn: {e}");
                    failed += 1;
                }
            }
        }
        if failed > 0 {
            return Err(CliError::failure(anyhow::anyhow!("{failed} traces could not be drawn (see above); no report written")));
        }
    }
    let refs: Vec<(String, &RunResults)> = runs.iter().map(|(n, r)| (n.clone(), r)).collect();
    let charts = vec![
        ("SR and SPL per run with 95% intervals".to_string(), histnav::viz::plot::metrics_chart(&refs)),
        ("Success rate vs geodesic start distance, episodes per bin".to_string(), histnav::viz::plot::distance_chart(&refs)),
    ];
    let html = report_html(&refs, &charts, &files);
    let page = a.out.join("index.html");
    std::fs::write(&page, html).map_err(|e| CliError::failure(anyhow::anyhow!("cannot write {}: {e}", page.display())))?;
    let pictures = files.values().filter(|f| f.picture.is_some()).count();
    let animations = files.values().filter(|f| f.animation.is_some()).count();
    eprintln!(
        "wrote {} ({} episodes; {pictures} pictures, {animations} animations in {})",
        page.display(),
        wanted.len(),
        episodes_dir.display()
    );
    Ok(())
}
