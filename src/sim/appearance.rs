//! What an object instance looks like to a perception model, as the **simulated** detector
//! and the simulated VLM's verifier both read it: how much it resembles each category it
//! is not. A real VLM confuses what a detector confuses (a chair that looks like a sofa
//! fools both), so the two oracles' mistakes must not be independent coin flips, or
//! verification would remove almost every false positive by construction.
//!
//! The promise: a mistake's marginal rate is each oracle's own (`confusion_rate`,
//! `verify_error`); only how the mistakes line up changes with `correlation`
//! (`--perception-correlation`). Each (instance, category) pair has a fixed resemblance
//! `r` drawn uniformly in [0, 1) from the appearance seed; every time an oracle could err
//! on that instance towards that category it draws `u` — with probability `correlation`
//! `u = r` (the instance's looks decide), otherwise `u` is fresh noise — and errs when
//! `u < rate`. So at 0 the mistakes are independent, at 1 both oracles err on exactly the
//! most deceptive instances (an instance fooling the detector at rate 0.10 fools a
//! verifier at rate 0.05 half the time), and in between the share of looks-driven mistakes
//! is the correlation.
//!
//! Information parity: the resemblance is a property of the pixels (the instance's code
//! in the semantic image, the world's perception stand-in for exactly the pixels sent) and
//! of a world seed, never of the episode's target, pose or depth.

use crate::sim::category::Semantic;
use crate::task::Category;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `--perception-correlation`'s default: half of each oracle's mistakes follow the
/// instance's looks. Independent errors are known to be wrong — networks of different
/// architectures and training sets agree on which images they get wrong far above what
/// their accuracies alone predict (Geirhos et al., "Beyond accuracy: quantifying
/// trial-by-trial behaviour of CNNs and humans by measuring error consistency", NeurIPS
/// 2020) — and identical errors are too strong for a VLM that is a different, larger
/// model shown the box with its context; docs/results.md measures 0 to 1.
pub const DEFAULT_PERCEPTION_CORRELATION: f64 = 0.5;

/// The appearance of a world's instances as the simulated oracles see them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Appearance {
    /// The share of an oracle's mistake draws decided by the instance's looks, in [0, 1].
    pub correlation: f64,
    /// The world's appearance seed (the same for every oracle of an episode).
    pub seed: u64,
}

impl Appearance {
    /// How much the instance `code` (a [`Semantic::Object`] code) resembles `category`: a
    /// fixed number, uniform in [0, 1) over instances; smaller is more alike.
    pub fn resemblance(&self, code: u32, category: Category) -> f64 {
        let key = self.seed ^ ((code as u64) << 8) ^ category as u64;
        ChaCha8Rng::seed_from_u64(key).random::<f64>()
    }

    /// One mistake draw of an oracle looking at instance `code` with `category` in
    /// question: the oracle errs when the draw is below its rate. Always takes two numbers
    /// from `rng`, so the rest of the oracle's stream does not depend on the outcome.
    pub fn draw(&self, code: u32, category: Category, rng: &mut impl Rng) -> f64 {
        let looks = rng.random::<f64>() < self.correlation;
        let fresh = rng.random::<f64>();
        if looks && matches!(Semantic::decode(code), Semantic::Object { .. }) {
            self.resemblance(code, category)
        } else {
            fresh
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::category::ObjectClass;

    fn code(instance: u16) -> u32 {
        Semantic::Object { class: ObjectClass::Chair, instance }.encode()
    }

    /// The share of `n` instances on which oracles at rates `a` and `b` err together.
    fn rates(correlation: f64, a: f64, b: f64) -> (f64, f64, f64) {
        let app = Appearance { correlation, seed: 7 };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let n = 40_000u16;
        let (mut ea, mut eb, mut both) = (0u32, 0u32, 0u32);
        for i in 0..n {
            let x = app.draw(code(i), Category::Sofa, &mut rng) < a;
            let y = app.draw(code(i), Category::Sofa, &mut rng) < b;
            ea += x as u32;
            eb += y as u32;
            both += (x && y) as u32;
        }
        let n = n as f64;
        (ea as f64 / n, eb as f64 / n, both as f64 / n)
    }

    #[test]
    fn each_oracle_keeps_its_own_mistake_rate_at_every_correlation() {
        for rho in [0.0, 0.5, 1.0] {
            let (a, b, _) = rates(rho, 0.10, 0.05);
            assert!((a - 0.10).abs() < 0.01 && (b - 0.05).abs() < 0.01, "rho {rho}: rates {a} {b}");
        }
    }

    #[test]
    fn mistakes_line_up_as_the_correlation_says() {
        // Both err: rho² · min(a, b) + (1 − rho²) · a · b.
        for rho in [0.0f64, 0.5, 1.0] {
            let (_, _, both) = rates(rho, 0.10, 0.05);
            let expect = rho * rho * 0.05 + (1.0 - rho * rho) * 0.005;
            assert!((both - expect).abs() < 0.004, "rho {rho}: both {both}, expected {expect}");
        }
    }

    #[test]
    fn an_instance_looks_the_same_to_every_oracle_and_differently_from_its_neighbours() {
        let app = Appearance { correlation: 1.0, seed: 3 };
        assert_eq!(app.resemblance(code(5), Category::Sofa), app.resemblance(code(5), Category::Sofa));
        assert_ne!(app.resemblance(code(5), Category::Sofa), app.resemblance(code(6), Category::Sofa));
        assert_ne!(app.resemblance(code(5), Category::Sofa), app.resemblance(code(5), Category::Bed));
        let other = Appearance { correlation: 1.0, seed: 4 };
        assert_ne!(app.resemblance(code(5), Category::Sofa), other.resemblance(code(5), Category::Sofa));
    }
}
