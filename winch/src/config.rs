//! `[distill]`: the settings of a distillation, checked before anything runs.

use buoy_base::InvalidSetting;
use buoy_dataset::{L_DIM, TOKEN_DIM};
use buoy_model::WinchConfig;
use serde::{Deserialize, Serialize};

/// `[distill]`: behaviour-cloning settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DistillConfig {
    /// Window length τ.
    pub tau: usize,
    /// Windows per step (paper: 50).
    pub batch_size: usize,
    /// AdamW learning rate (paper: 1e-4).
    pub lr: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Epochs at most.
    pub max_epochs: usize,
    /// Stop after this many epochs without a better validation loss.
    pub patience: usize,
    /// Fraction of episodes held out for validation.
    pub val_fraction: f64,
    /// Training windows per epoch at most (a seeded sample; none = all).
    pub windows_per_epoch: Option<usize>,
    /// Seed of the split and the shuffles.
    pub seed: u64,
    /// The network predicts the residual over linear extrapolation (its output is added to the
    /// standardised k·(l_t − l_{t−1})); false: the standardised change itself (the paper's
    /// setup).
    pub residual: bool,
    /// Steps ahead the model predicts, l_{t+1} … l_{t+horizon} (1: the paper's next step):
    /// long enough to cover the reel drive's response, so that a predictive winch controller
    /// can plan over it (`docs/reel.md`).
    pub horizon: usize,
    /// Threads a training step runs on: each batch's windows are split between them (forward
    /// and backward passes side by side, the gradients summed). 1: the caller's thread.
    pub threads: usize,
    /// Network sizes.
    pub model: WinchConfig,
}

impl Default for DistillConfig {
    fn default() -> Self {
        Self {
            tau: 50,
            batch_size: 50,
            lr: 1e-4,
            weight_decay: 0.01,
            max_epochs: 20,
            patience: 3,
            val_fraction: 0.1,
            windows_per_epoch: None,
            seed: 0,
            residual: true,
            horizon: 5,
            threads: 2,
            model: WinchConfig::default(),
        }
    }
}

/// The most steps ahead a winch model predicts.
pub const MAX_HORIZON: usize = 20;

impl DistillConfig {
    /// The network's sizes: `model` with `horizon` blocks of the three lengths as its output.
    pub fn network(&self) -> WinchConfig {
        WinchConfig {
            output: L_DIM * self.horizon,
            ..self.model.clone()
        }
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        if self.tau == 0 || self.tau > self.model.max_len {
            return InvalidSetting::err(
                "distill.tau",
                format!("must be in 1..={}", self.model.max_len),
            );
        }
        if self.batch_size == 0 || self.max_epochs == 0 {
            return InvalidSetting::err("distill.batch_size", "and max_epochs must be at least 1");
        }
        if !(self.lr > 0.0 && self.lr.is_finite() && self.weight_decay >= 0.0) {
            return InvalidSetting::err(
                "distill.lr",
                "must be positive and weight_decay non-negative",
            );
        }
        if !(0.0..1.0).contains(&self.val_fraction) {
            return InvalidSetting::err("distill.val_fraction", "must be in [0, 1)");
        }
        if !(1..=MAX_HORIZON).contains(&self.horizon) {
            return InvalidSetting::err(
                "distill.horizon",
                format!("must be in 1..={MAX_HORIZON}, got {}", self.horizon),
            );
        }
        if !(1..=64).contains(&self.threads) {
            return InvalidSetting::err(
                "distill.threads",
                format!("must be in 1..=64, got {}", self.threads),
            );
        }
        if self.model.input != TOKEN_DIM || self.model.output != L_DIM {
            return InvalidSetting::err(
                "distill.model",
                format!(
                    "must take {TOKEN_DIM} inputs and give {L_DIM} outputs per step ahead \
                     (the network gives {L_DIM} × horizon)"
                ),
            );
        }
        self.model.validate()
    }
}
