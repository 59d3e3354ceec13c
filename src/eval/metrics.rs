//! ObjectNav metrics as in Habitat and the paper; definitions in docs/metrics.md.
//!
//! Per episode: success S (stop called within 1.0 m Euclidean of any target instance's
//! footprint), SPL = S · ℓ / max(p, ℓ), SoftSPL = max(0, 1 − d_T/ℓ) · ℓ / max(p, ℓ)
//! (d_T the geodesic distance to the success region at the end), distance to goal d_T,
//! path length p, steps. Summaries are plain means, in episode order, and a per-category
//! breakdown keyed in sorted order.

use crate::oracle::env::EpisodeMeasures;
use crate::task::Category;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub fn spl(success: bool, shortest: f64, path: f64) -> f64 {
    if !success {
        return 0.0;
    }
    let denom = path.max(shortest);
    if denom <= 0.0 {
        1.0
    } else {
        shortest / denom
    }
}

pub fn soft_spl(shortest: f64, path: f64, distance_to_goal: f64) -> f64 {
    if shortest <= 0.0 {
        return 1.0;
    }
    let progress = (1.0 - distance_to_goal / shortest).max(0.0);
    progress * shortest / path.max(shortest)
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    pub success: bool,
    pub spl: f64,
    pub soft_spl: f64,
    pub distance_to_goal: f64,
    pub path_length: f64,
    pub steps: u32,
    pub geodesic_distance: f64,
    pub called_stop: bool,
}

impl EpisodeMetrics {
    pub fn from_measures(m: &EpisodeMeasures) -> Self {
        EpisodeMetrics {
            success: m.success,
            spl: spl(m.success, m.geodesic_start, m.path_length),
            soft_spl: soft_spl(m.geodesic_start, m.path_length, if m.success { 0.0 } else { m.distance_to_goal }),
            distance_to_goal: m.distance_to_goal,
            path_length: m.path_length,
            steps: m.steps,
            geodesic_distance: m.geodesic_start,
            called_stop: m.called_stop,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Aggregate {
    pub episodes: usize,
    pub success_rate: f64,
    pub spl: f64,
    pub soft_spl: f64,
    pub distance_to_goal: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Summary {
    pub episodes: usize,
    pub success_rate: f64,
    pub spl: f64,
    pub soft_spl: f64,
    pub distance_to_goal: f64,
    pub mean_steps: f64,
    pub mean_path_length: f64,
    pub per_category: BTreeMap<Category, Aggregate>,
}

fn aggregate<'a>(items: impl Iterator<Item = &'a EpisodeMetrics>) -> Aggregate {
    let v: Vec<&EpisodeMetrics> = items.collect();
    let n = v.len();
    if n == 0 {
        return Aggregate::default();
    }
    let mean = |f: &dyn Fn(&EpisodeMetrics) -> f64| v.iter().map(|m| f(m)).sum::<f64>() / n as f64;
    Aggregate {
        episodes: n,
        success_rate: mean(&|m| m.success as u8 as f64),
        spl: mean(&|m| m.spl),
        soft_spl: mean(&|m| m.soft_spl),
        distance_to_goal: mean(&|m| m.distance_to_goal),
    }
}

pub fn summarize(items: &[(Category, EpisodeMetrics)]) -> Summary {
    let all = aggregate(items.iter().map(|(_, m)| m));
    let n = items.len().max(1) as f64;
    let mut per_category = BTreeMap::new();
    for c in Category::ALL {
        if items.iter().any(|(k, _)| *k == c) {
            per_category.insert(c, aggregate(items.iter().filter(|(k, _)| *k == c).map(|(_, m)| m)));
        }
    }
    Summary {
        episodes: all.episodes,
        success_rate: all.success_rate,
        spl: all.spl,
        soft_spl: all.soft_spl,
        distance_to_goal: all.distance_to_goal,
        mean_steps: items.iter().map(|(_, m)| m.steps as f64).sum::<f64>() / n,
        mean_path_length: items.iter().map(|(_, m)| m.path_length).sum::<f64>() / n,
        per_category,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(success: bool, shortest: f64, path: f64, dtg: f64) -> EpisodeMetrics {
        EpisodeMetrics::from_measures(&EpisodeMeasures {
            success,
            called_stop: true,
            steps: 10,
            path_length: path,
            geodesic_start: shortest,
            distance_to_goal: dtg,
            euclidean_to_goal: dtg,
            target_first_seen: None,
        })
    }

    #[test]
    fn hand_computed_episodes() {
        // Success on a path twice the shortest: SPL 0.5, SoftSPL 0.5.
        let a = m(true, 4.0, 8.0, 0.0);
        assert_eq!((a.spl, a.soft_spl), (0.5, 0.5));
        // Success on a path shorter than ℓ (grid ℓ overestimates): capped at 1.
        assert_eq!(m(true, 4.0, 3.5, 0.0).spl, 1.0);
        // Failure half way there on a path of 6 m: SPL 0, SoftSPL 0.5 · 4/6.
        let b = m(false, 4.0, 6.0, 2.0);
        assert_eq!(b.spl, 0.0);
        assert!((b.soft_spl - 0.5 * 4.0 / 6.0).abs() < 1e-12);
        // Failure farther than the start: no progress.
        assert_eq!(m(false, 4.0, 6.0, 5.0).soft_spl, 0.0);
        let s = summarize(&[(Category::Bed, a), (Category::Bed, b), (Category::Sofa, m(false, 2.0, 1.0, 2.0))]);
        assert_eq!(s.episodes, 3);
        assert!((s.success_rate - 1.0 / 3.0).abs() < 1e-12);
        assert!((s.spl - 0.5 / 3.0).abs() < 1e-12);
        assert_eq!(s.per_category[&Category::Bed].episodes, 2);
        assert_eq!(s.per_category[&Category::Bed].success_rate, 0.5);
        assert_eq!(s.per_category[&Category::Sofa].soft_spl, 0.0);
    }
}
