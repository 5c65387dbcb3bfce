//! The reward of section 8, computed from the post-step state.

use crate::cable::CableLengths;
use crate::config::{BaseDistance, BonusCondition, EnvConfig, OBS_DIM};

/// The reward components of one step (Eq. 2–5).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reward {
    /// r_base = −(|x_b − x_r| + |y_b − y_r|), Eq. (2); with the switches
    /// −base_weight·distance, the distance L1 or L2.
    pub base: f64,
    /// r^B = μ·n inside a streak of n in-tolerance steps (μ·min(n, cap) with a cap), Eq. (3);
    /// with a taper τ, × (1 − τ·min(D_br / hit_radius, 1)).
    pub bonus: f64,
    /// r_rope = −rope_coef · (L_AB + ‖R_BC‖), Eq. (4).
    pub rope: f64,
    /// r_switch = −switch_penalty when the action differs from the previous step's (0 in the
    /// spec, and at an episode's first step).
    pub switch: f64,
    /// r = reward_scale · (r_base + r^B + r_rope + r_switch), Eq. (5) with the switching cost;
    /// reward_scale is 1 in the spec.
    pub total: f64,
}

impl Reward {
    /// Computes the reward from the post-step observation `obs` and cable lengths, advancing the
    /// bonus streak counter `streak` (reset to 0 when the gate is not met).
    pub fn compute(
        cfg: &EnvConfig,
        obs: &[f64; OBS_DIM],
        lengths: &CableLengths,
        streak: &mut u32,
    ) -> Self {
        let distance = match cfg.base_distance {
            BaseDistance::L1 => (obs[0] - obs[2]).abs() + (obs[1] - obs[3]).abs(),
            BaseDistance::L2 => obs[4],
        };
        // ×1 is exact: the spec's rewards stay bit-identical.
        let base = -cfg.base_weight * distance;
        let gate = match cfg.bonus_condition {
            BonusCondition::Distance => obs[4],
            BonusCondition::Speed => obs[9],
        };
        let bonus = if gate <= cfg.hit_radius {
            *streak += 1;
            let n = cfg.bonus_cap.map_or(*streak, |cap| (*streak).min(cap));
            // ×1 when the taper is off: the spec's bonus stays bit-identical.
            let taper = 1.0 - cfg.bonus_taper * (obs[4] / cfg.hit_radius).min(1.0);
            cfg.mu * f64::from(n) * taper
        } else {
            *streak = 0;
            0.0
        };
        let rope = -cfg.rope_coef * (lengths.ab + lengths.bc_3d);
        Self {
            base,
            bonus,
            rope,
            switch: 0.0,
            total: cfg.reward_scale * (base + bonus + rope),
        }
    }

    /// Charges the switching cost for an action that differs from the previous step's by
    /// `change` (1 for a discrete change, ‖a_t − a_{t−1}‖ for a continuous one).
    pub fn charge_switch(&mut self, cfg: &EnvConfig, change: f64) {
        if cfg.switch_penalty > 0.0 && change > 0.0 {
            self.switch = -cfg.switch_penalty * change;
            self.total += cfg.reward_scale * self.switch;
        }
    }
}
