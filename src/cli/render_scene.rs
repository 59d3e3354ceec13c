//! `histnav render-scene`: a builtin house drawn top-down.

use super::{CliError, CliResult};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct RenderSceneArgs {
    /// The house seed (as in an episode's scene_seed).
    #[arg(long)]
    pub seed: u64,
    /// Output PNG.
    #[arg(long, default_value = "house.png")]
    pub out: PathBuf,
    /// Pixels per metre.
    #[arg(long, default_value_t = 50.0)]
    pub scale: f64,
}

pub fn main(a: RenderSceneArgs) -> CliResult {
    if !(5.0..=400.0).contains(&a.scale) {
        return Err(CliError::usage(anyhow::anyhow!("--scale must be between 5 and 400 pixels per metre")));
    }
    let house = histnav::sim::House::generate(a.seed);
    let canvas = histnav::viz::house_picture(&house, a.scale);
    canvas.save_png(&a.out).map_err(|e| CliError::failure(anyhow::anyhow!("cannot write {}: {e}", a.out.display())))?;
    eprintln!("wrote {} ({} rooms, {} objects; builtin simulated house)", a.out.display(), house.rooms.len(), house.objects.len());
    Ok(())
}
