//! [`CemController`]: a sampling MPC over the whole unit disc by the cross-entropy method, with
//! the five-action search's cost, so that the two differ only in the actions they may choose.

use rand_core::SeedableRng;
use rand_pcg::Pcg64;

use crate::action::{Action, onto_disc};
use crate::config::EnvConfig;
use crate::env::Observation;
use crate::particle::{Particle, ParticleParams};

use super::{Controller, buoy_of};

/// Receding-horizon planning over sequences of H commands on the disc. Cost of a sequence:
/// Σ_{k=1..H} ‖buoy_k − (r + k·dt·v_r)‖, the buoy predicted by the environment's own particle
/// model and the robot extrapolated at constant velocity ([`super::MpcController`]'s cost).
///
/// Each decision starts from the last plan shifted by one step (its last command repeated)
/// with a standard deviation of 0.5 per component, then `iterations` rounds of: draw `samples`
/// sequences from the per-step Gaussians, each command taken onto the disc; keep the cheapest
/// `elites`; refit the means and deviations to them. The first command of the cheapest
/// sequence seen is applied and that sequence becomes the next plan. Draws come from its own
/// seeded stream, so a seed and the observations it sees fix every action.
/// Cost per decision: samples × iterations × H particle steps (400 × 6 × H).
#[derive(Clone, Debug)]
pub struct CemController {
    buoy: ParticleParams,
    horizon: usize,
    dt_s: f64,
    samples: usize,
    elites: usize,
    iterations: usize,
    rng: Pcg64,
    plan: Vec<[f64; 2]>,
    /// Scratch: every sample's commands, `[samples, horizon]`, and (cost, sample) pairs.
    drawn: Vec<[f64; 2]>,
    costs: Vec<(f64, usize)>,
}

/// Per-component deviation a decision starts from.
const START_STD: f64 = 0.5;
/// The smallest deviation a refit keeps, so the search never collapses to a point.
const MIN_STD: f64 = 0.01;

impl CemController {
    /// The horizon that tracked both paths best of 1–10 (`docs/experiments/continuous`).
    pub const DEFAULT_HORIZON: usize = 2;

    /// A CEM planner of 400 samples × 6 iterations with 40 elites, horizon `horizon` (clamped
    /// to 1..=20), its draws seeded with `seed`.
    pub fn new(cfg: &EnvConfig, horizon: usize, seed: u64) -> Self {
        let horizon = horizon.clamp(1, 20);
        let samples = 400;
        Self {
            buoy: ParticleParams::buoy(cfg),
            horizon,
            dt_s: cfg.dt_s,
            samples,
            elites: 40,
            iterations: 6,
            rng: Pcg64::seed_from_u64(seed ^ 0xCE30_0000_0000_0001),
            plan: vec![[0.0; 2]; horizon],
            drawn: vec![[0.0; 2]; samples * horizon],
            costs: Vec::with_capacity(samples),
        }
    }

    fn cost(&self, start: Particle, target: [f64; 2], target_v: [f64; 2], seq: &[[f64; 2]]) -> f64 {
        let mut b = start;
        let mut cost = 0.0;
        for (k, a) in seq.iter().enumerate() {
            b.integrate(*a, &self.buoy);
            let kdt = (k + 1) as f64 * self.dt_s;
            let dx = b.p[0] - (target[0] + kdt * target_v[0]);
            let dy = b.p[1] - (target[1] + kdt * target_v[1]);
            cost += (dx * dx + dy * dy).sqrt();
        }
        cost
    }
}

impl Controller for CemController {
    fn act(&mut self, obs: &Observation) -> Action {
        let h = self.horizon;
        let (start, target, target_v) = (buoy_of(obs), [obs[2], obs[3]], [obs[7], obs[8]]);
        let mut mean: Vec<[f64; 2]> = (0..h).map(|k| self.plan[(k + 1).min(h - 1)]).collect();
        let mut std = vec![[START_STD; 2]; h];
        let mut best: Vec<[f64; 2]> = mean.iter().map(|&a| onto_disc(a)).collect();
        let mut best_cost = self.cost(start, target, target_v, &best);
        for _ in 0..self.iterations {
            self.costs.clear();
            for s in 0..self.samples {
                let seq = &mut self.drawn[s * h..(s + 1) * h];
                for ((a, m), sd) in seq.iter_mut().zip(&mean).zip(&std) {
                    let x = m[0] + sd[0] * buoy_base::draw::normal(&mut self.rng);
                    let y = m[1] + sd[1] * buoy_base::draw::normal(&mut self.rng);
                    *a = onto_disc([x, y]);
                }
            }
            for s in 0..self.samples {
                let c = self.cost(start, target, target_v, &self.drawn[s * h..(s + 1) * h]);
                self.costs.push((c, s));
            }
            self.costs.sort_by(|a, b| a.0.total_cmp(&b.0));
            let (c0, s0) = self.costs[0];
            if c0 < best_cost {
                best_cost = c0;
                best.copy_from_slice(&self.drawn[s0 * h..(s0 + 1) * h]);
            }
            let n = self.elites as f64;
            for k in 0..h {
                for d in 0..2 {
                    let values = self.costs[..self.elites]
                        .iter()
                        .map(|&(_, s)| self.drawn[s * h + k][d]);
                    let m = values.clone().sum::<f64>() / n;
                    let var = values.map(|v| (v - m) * (v - m)).sum::<f64>() / n;
                    mean[k][d] = m;
                    std[k][d] = var.sqrt().max(MIN_STD);
                }
            }
        }
        self.plan.copy_from_slice(&best);
        Action::Continuous(best[0])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ActionSpace;

    fn continuous() -> EnvConfig {
        EnvConfig {
            action_space: ActionSpace::Continuous,
            ..EnvConfig::default()
        }
    }

    #[test]
    fn a_buoy_on_a_still_robot_at_rest_stays() {
        let mut cem = CemController::new(&continuous(), 2, 1);
        let obs = [0.2, 0.1, 0.2, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let Action::Continuous(a) = cem.act(&obs) else {
            panic!("a continuous action")
        };
        assert!(a[0].hypot(a[1]) < 0.05, "{a:?}");
    }

    #[test]
    fn a_far_robot_gets_a_full_push_towards_it_and_a_seed_fixes_the_choice() {
        // Robot 0.5 due north-east of a buoy at rest: the push is (nearly) full, along 45°.
        let obs = [0.0, 0.0, 0.35, 0.35, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let a = CemController::new(&continuous(), 3, 7).act(&obs);
        let Action::Continuous([x, y]) = a else {
            panic!("a continuous action")
        };
        assert!(x.hypot(y) > 0.97, "{a:?}");
        assert!(
            (y.atan2(x) - std::f64::consts::FRAC_PI_4).abs() < 0.05,
            "{a:?}"
        );
        assert_eq!(CemController::new(&continuous(), 3, 7).act(&obs), a);
    }
}
