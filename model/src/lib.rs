//! `buoy-model`: the candle networks of the buoy controller, shared by actors (inference) and
//! the learner (training), so that an actor never links the learner.
//!
//! - [`Mlp`]: ReLU multilayer perceptron, the building block.
//! - [`PolicyNet`]: observation → 5 action logits, or the `[μ, ρ]` of a squashed Gaussian over
//!   the continuous command ([`gaussian`], [`PolicyHead`]).
//! - [`TwinQ`]: observation → 5 Q-values (or observation and action → Q(s, a)) for each of two
//!   critics.
//! - [`init`]: seeded initial weights.
//! - [`linalg`] and [`adam`]: the hand-written numerics on flat `f32` buffers — matrix
//!   products, linear layers forward and backward, softmax, the Adam kernel — that the winch
//!   network and the learner's fused update both run on.
//! - [`weights`]: a `VarMap` ↔ safetensors bytes carrying a policy version.
//! - [`PolicyRunner`]: inference on plain slices for actors and evaluation.
//! - [`WinchNet`]: the lightweight winch transformer that predicts the next cable lengths, with
//!   hand-written forward and backward passes (what distillation trains and the winch runs);
//!   [`WinchTransformer`] is its candle reference, which the tests check it against.
//!
//! Parameter names mirror the struct tree (`policy.layers.0.weight`, `q1.layers.1.bias`, …)
//! through `VarBuilder::pp`, so files are readable from Python's `safetensors` as they are.

pub mod adam;
mod denormals;
pub mod gaussian;
pub mod init;
pub mod linalg;
mod mlp;
pub mod runner;
pub mod weights;
pub mod winch;
pub mod winch_net;

pub use denormals::flush_denormals_to_zero;
pub use mlp::{
    INPUT_SCALE, Mlp, MlpConfig, PolicyHead, PolicyNet, TwinQ, continuous_action,
    default_input_scale, is_trainable, set_input_scale,
};
pub use runner::PolicyRunner;
pub use winch::{WinchConfig, WinchTransformer};
pub use winch_net::{WinchNet, Workspace};

/// Everything the model crate can refuse.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A candle failure (shapes, dtypes).
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// Safetensors bytes that do not decode, or lack what is needed.
    #[error("weights: {0}")]
    Weights(String),
    /// Network sizes out of range.
    #[error(transparent)]
    InvalidSetting(#[from] buoy_base::InvalidSetting),
    /// An input or a parameter whose shape does not fit the network.
    #[error("shape mismatch: {0}")]
    Shape(String),
}
