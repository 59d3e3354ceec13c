//! One column's geometry, shared by the passes: the hits along the column's ray, the rows'
//! vertical directions, and the walk that finds the surface a pixel's ray meets (with the
//! three expressions it compares: [`z_at`], [`reach`], [`plane`]). Data and arithmetic
//! only; the renderer (`mod.rs`) and pass 1½ (`runs`) both stand on it.

use crate::sim::house::{Material, CEILING_HEIGHT};

#[derive(Clone, Copy)]
pub(super) struct Hit {
    pub t_in: f64,
    pub t_out: f64,
    pub z0: f64,
    pub z1: f64,
    pub material: Material,
    pub prism: u32,
    /// Entry face: 0 = a face of constant x, 1 = of constant y.
    pub face: u8,
}

/// Per row: the vertical direction `w = (cy − (v + ½))/f` and `1/w` (∞ at w = 0), computed
/// once per frame: every pass reads these very values.
#[derive(Default)]
pub(super) struct Rows {
    pub wv: Vec<f64>,
    pub inv_wv: Vec<f64>,
}

impl Rows {
    pub(super) fn fill(&mut self, h: usize, f: f64, cy: f64) {
        self.wv.clear();
        self.inv_wv.clear();
        for v in 0..h {
            let w = (cy - (v as f64 + 0.5)) / f;
            self.wv.push(w);
            self.inv_wv.push(if w != 0.0 { 1.0 / w } else { f64::INFINITY });
        }
    }
}

/// The height of the ray with slope `k` at distance `t` along its column.
#[inline]
pub(super) fn z_at(ch: f64, k: f64, t: f64) -> f64 {
    ch + k * t
}

/// Distance along the column where the row's ray reaches height `z`, i.e. (z − h)·n/w.
#[inline]
pub(super) fn reach(z: f64, ch: f64, n: f64, inv_wv: f64) -> f64 {
    (z - ch) * n * inv_wv
}

/// Distance along the column to the floor (looking down) or the ceiling (up); ∞ level.
#[inline]
pub(super) fn plane(ch: f64, k: f64, n: f64, inv_wv: f64) -> f64 {
    if k < 0.0 {
        reach(0.0, ch, n, inv_wv)
    } else if k > 0.0 {
        reach(CEILING_HEIGHT, ch, n, inv_wv)
    } else {
        f64::INFINITY
    }
}

/// The first surface a pixel's ray meets, its distance along the column and the index of
/// its hit: walk the column's sorted hits with the row's vertical slope `k`; the floor or
/// ceiling when none is met before it. Pass 1½ (`runs`) relies on every comparison here
/// being between a row-independent value and one of [`z_at`], [`reach`], [`plane`].
#[inline]
pub(super) fn walk(hits: &[Hit], ch: f64, k: f64, n: f64, inv_wv: f64) -> (f64, Surface, usize) {
    let r_plane = plane(ch, k, n, inv_wv);
    for (at, p) in hits.iter().enumerate() {
        if p.t_in >= r_plane {
            break;
        }
        let z_in = z_at(ch, k, p.t_in);
        if z_in >= p.z0 && z_in <= p.z1 {
            return (p.t_in, Surface::Side(p.material, p.face), at);
        }
        if z_in > p.z1 && k < 0.0 {
            let r_top = reach(p.z1, ch, n, inv_wv);
            if r_top <= p.t_out {
                return (r_top, Surface::Top(p.material), at);
            }
        } else if z_in < p.z0 && k > 0.0 {
            let r_bot = reach(p.z0, ch, n, inv_wv);
            if r_bot <= p.t_out {
                return (r_bot, Surface::Bottom(p.material), at);
            }
        }
    }
    (r_plane, plane_surface(k), hits.len())
}

/// The plane a row's ray meets when it meets no prism first: the floor looking down, the
/// ceiling otherwise (the level row's included, at an infinite distance).
#[inline]
pub(super) fn plane_surface(k: f64) -> Surface {
    if k < 0.0 {
        Surface::Floor
    } else {
        Surface::Ceiling
    }
}

#[derive(Clone, Copy)]
pub(super) enum Surface {
    Side(Material, u8),
    Top(Material),
    Bottom(Material),
    Floor,
    Ceiling,
}
