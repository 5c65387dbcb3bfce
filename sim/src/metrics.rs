//! The episode metrics of section 9.

use serde::{Deserialize, Serialize};

use crate::config::EnvConfig;

/// Tracking figures of one episode, from its per-step errors e_t (t = 1..=T).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// Mean e_t over all steps (the paper's path tracking error).
    pub tracking_error: f64,
    /// Mean e_t from `steady_from_step` (t = 21..=100 in the spec).
    pub steady_error: f64,
    /// Mean e_t from `settled_from_step` (t = 51..=100 in the spec).
    pub settled_error: f64,
    /// Fraction of settled steps with e_t ≤ hit_radius.
    pub hit_rate: f64,
    /// First step t with e_t ≤ hit_radius, if any.
    pub steps_to_first_hit: Option<u32>,
}

use buoy_base::stats::mean;

impl EpisodeMetrics {
    /// Computes the metrics from e_1, e_2, …; windows that start past the end are NaN.
    pub fn from_errors(errors: &[f64], cfg: &EnvConfig) -> Self {
        let window = |from: u32| errors.get(from as usize - 1..).unwrap_or(&[]);
        let settled = window(cfg.settled_from_step);
        let hits = settled.iter().filter(|&&e| e <= cfg.hit_radius).count();
        Self {
            tracking_error: mean(errors),
            steady_error: mean(window(cfg.steady_from_step)),
            settled_error: mean(settled),
            hit_rate: if settled.is_empty() {
                f64::NAN
            } else {
                hits as f64 / settled.len() as f64
            },
            steps_to_first_hit: errors
                .iter()
                .position(|&e| e <= cfg.hit_radius)
                .map(|i| i as u32 + 1),
        }
    }
}
