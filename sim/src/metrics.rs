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
    /// Fraction of steps (after the first) whose action differs from the previous step's
    /// (0 when only the errors are known).
    #[serde(default)]
    pub action_switch_rate: f64,
    /// Mean ‖v_t − v_{t−1}‖ of the buoy per step, world units per s (0 when only the errors
    /// are known).
    #[serde(default)]
    pub mean_speed_change: f64,
    /// Mean ‖a_t − a_{t−1}‖ over steps t ≥ 2, a the push on the unit disc (a full push is 1,
    /// so a discrete switch counts 1 or √2); 0 when only the errors are known.
    #[serde(default)]
    pub mean_action_change: f64,
}

/// How smoothly a controller drove: its action switches and changes and the buoy's velocity
/// changes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Smoothness {
    /// Fraction of steps t ≥ 2 whose push differs from the previous step's.
    pub action_switch_rate: f64,
    /// Mean ‖v_t − v_{t−1}‖ over the steps, v_0 the velocity before the first.
    pub mean_speed_change: f64,
    /// Mean ‖a_t − a_{t−1}‖ of the pushes on the unit disc over steps t ≥ 2.
    #[serde(default)]
    pub mean_action_change: f64,
}

impl Smoothness {
    /// From the pushes on the unit disc of the actions a_1, a_2, … (`ActionSpace::push`) and
    /// the buoy's velocity before the first step and after each (`velocities` one longer than
    /// `pushes`).
    pub fn of(pushes: &[[f64; 2]], velocities: &[[f64; 2]]) -> Self {
        let actions = pushes;
        let switches = actions.windows(2).filter(|w| w[0] != w[1]).count();
        let action_changes: Vec<f64> = actions
            .windows(2)
            .map(|w| {
                let (p, q) = (w[0], w[1]);
                (q[0] - p[0]).hypot(q[1] - p[1])
            })
            .collect();
        let changes: Vec<f64> = velocities
            .windows(2)
            .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
            .collect();
        Self {
            action_switch_rate: if actions.len() >= 2 {
                switches as f64 / (actions.len() - 1) as f64
            } else {
                0.0
            },
            mean_speed_change: if changes.is_empty() {
                0.0
            } else {
                mean(&changes)
            },
            mean_action_change: if action_changes.is_empty() {
                0.0
            } else {
                mean(&action_changes)
            },
        }
    }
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
            action_switch_rate: 0.0,
            mean_speed_change: 0.0,
            mean_action_change: 0.0,
        }
    }

    /// The metrics with the smoothness figures `s`.
    pub fn with_smoothness(self, s: Smoothness) -> Self {
        Self {
            action_switch_rate: s.action_switch_rate,
            mean_speed_change: s.mean_speed_change,
            mean_action_change: s.mean_action_change,
            ..self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::action::Action;

    #[test]
    fn smoothness_counts_switches_after_the_first_step_and_averages_velocity_changes() {
        // 3 switches among 6 consecutive pairs; |Δv| 0.3, 0.4 (a 3-4-5 step), 0, 0.5.
        let paper = crate::ActionSpace::PAPER;
        let actions = [0, 1, 1, 3, 3, 3, 0].map(|i| paper.push(Action::Discrete(i)));
        let v = [
            [0.0, 0.0],
            [0.3, 0.0],
            [0.3, 0.4],
            [0.3, 0.4],
            [0.0, 0.0],
            [0.0, 0.0],
            [0.0, 0.0],
            [0.0, 0.0],
        ];
        let s = Smoothness::of(&actions, &v);
        assert_eq!(s.action_switch_rate, 0.5);
        assert!((s.mean_speed_change - (0.3 + 0.4 + 0.5) / 7.0).abs() < 1e-15);
        // Stay → north 1, north → east √2, east → stay 1, over 6 pairs.
        let want = (1.0 + 2f64.sqrt() + 1.0) / 6.0;
        assert!((s.mean_action_change - want).abs() < 1e-15);
        assert_eq!(
            Smoothness::of(&[[0.0, -1.0]], &[[0.0; 2], [0.1, 0.0]]).action_switch_rate,
            0.0
        );
    }

    #[test]
    fn continuous_action_changes_are_distances_between_pushes_on_the_disc() {
        // [3, 4] is taken onto the disc as [0.6, 0.8]: |[0.6, 0.8] − [0, 0]| = 1, then 0.
        let disc = crate::ActionSpace::Continuous;
        let actions =
            [[0.0, 0.0], [3.0, 4.0], [0.6, 0.8]].map(|a| disc.push(Action::Continuous(a)));
        let s = Smoothness::of(&actions, &[[0.0; 2]; 4]);
        assert!((s.mean_action_change - 0.5).abs() < 1e-15);
        assert_eq!(s.action_switch_rate, 0.5, "the same push is no switch");
    }
}
