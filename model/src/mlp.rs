//! The multilayer perceptron and the two networks built from it.

use candle_core::{Module, Tensor};
use candle_nn::{Linear, VarBuilder};
use serde::{Deserialize, Serialize};

use crate::ModelError;

/// Sizes of an MLP.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MlpConfig {
    /// Input width (the policy observation size).
    pub input: usize,
    /// Hidden layer widths, each followed by a ReLU.
    pub hidden: Vec<usize>,
    /// Output width (the number of actions).
    pub output: usize,
}

impl Default for MlpConfig {
    fn default() -> Self {
        Self {
            input: 11,
            hidden: vec![256, 256],
            output: 5,
        }
    }
}

impl MlpConfig {
    /// Checks the sizes.
    pub fn validate(&self) -> Result<(), buoy_base::InvalidSetting> {
        if self.input == 0 || self.output == 0 || self.hidden.contains(&0) {
            return buoy_base::InvalidSetting::err(
                "sac.hidden",
                format!("every layer needs a width >= 1: {self:?}"),
            );
        }
        Ok(())
    }
}

/// Name of the fixed per-feature input multiplier every MLP holds (`{prefix}.input_scale`).
/// It is saved with the weights, so a policy carries its own observation scaling, and it is
/// never trained (see [`is_trainable`]).
pub const INPUT_SCALE: &str = "input_scale";

/// Whether the variable `name` is a trained parameter (everything but the input scale).
pub fn is_trainable(name: &str) -> bool {
    !name.ends_with(INPUT_SCALE)
}

/// The input multiplier that brings the 11 spec observation values to comparable ranges:
/// velocities times 1/v_max (buoy 0.5, robot 0.2), positions, distance and heading as they are.
/// Extra inputs (the streak feature) stay unscaled.
pub fn default_input_scale(input: usize) -> Vec<f32> {
    const SPEC: [f32; 11] = [1.0, 1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 5.0, 5.0, 2.0, 1.0];
    (0..input)
        .map(|i| SPEC.get(i).copied().unwrap_or(1.0))
        .collect()
}

/// Sets every `input_scale` variable of `vars` to `scale`.
pub fn set_input_scale(vars: &candle_nn::VarMap, scale: &[f32]) -> Result<(), ModelError> {
    let data = vars
        .data()
        .lock()
        .map_err(|_| ModelError::Weights("variable map lock poisoned".into()))?;
    for (name, var) in data.iter().filter(|(n, _)| !is_trainable(n)) {
        if var.elem_count() != scale.len() {
            return Err(ModelError::Shape(format!(
                "{name}: {} inputs, scale has {}",
                var.elem_count(),
                scale.len()
            )));
        }
        var.set(&Tensor::from_slice(scale, var.shape(), var.device())?)?;
    }
    Ok(())
}

/// Linear layers with ReLU between them (none after the last), after a fixed per-feature
/// input scale.
#[derive(Clone, Debug)]
pub struct Mlp {
    scale: Tensor,
    layers: Vec<Linear>,
}

impl Mlp {
    /// Creates (or loads) the layers under `vb` as `input_scale` and `layers.{i}.weight` /
    /// `layers.{i}.bias`.
    pub fn new(cfg: &MlpConfig, vb: VarBuilder) -> Result<Self, ModelError> {
        cfg.validate()?;
        let widths: Vec<usize> = std::iter::once(cfg.input)
            .chain(cfg.hidden.iter().copied())
            .chain(std::iter::once(cfg.output))
            .collect();
        let scale = vb.get_with_hints(cfg.input, INPUT_SCALE, candle_nn::Init::Const(1.0))?;
        let vb = vb.pp("layers");
        let layers = widths
            .windows(2)
            .enumerate()
            .map(|(i, w)| candle_nn::linear(w[0], w[1], vb.pp(i.to_string())))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { scale, layers })
    }
}

impl Module for Mlp {
    fn forward(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        let mut h = xs.broadcast_mul(&self.scale)?;
        for (i, layer) in self.layers.iter().enumerate() {
            h = layer.forward(&h)?;
            if i + 1 < self.layers.len() {
                h = h.relu()?;
            }
        }
        Ok(h)
    }
}

/// What a policy network's output row means, and the critics' shapes that go with it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PolicyHead {
    /// Logits of n discrete actions; the critics map s to n values Q(s, ·).
    Categorical(usize),
    /// `[μ, ρ]` of a squashed Gaussian over d dimensions ([`crate::gaussian`]); the critics map
    /// (s, a) to one value Q(s, a).
    Gaussian(usize),
}

impl PolicyHead {
    /// The head for an environment's action space: one logit per action of a discrete set,
    /// or a Gaussian over the 2-D command.
    pub fn for_space(space: buoy_sim::ActionSpace) -> Self {
        match space {
            buoy_sim::ActionSpace::Discrete(set) => Self::Categorical(set.len()),
            buoy_sim::ActionSpace::Continuous => Self::Gaussian(buoy_sim::ACTION_DIM),
        }
    }

    /// Whether its actions are indices.
    pub fn is_discrete(self) -> bool {
        matches!(self, Self::Categorical(_))
    }

    /// Values of one output row.
    pub fn outputs(self) -> usize {
        match self {
            Self::Categorical(n) => n,
            Self::Gaussian(d) => 2 * d,
        }
    }

    /// A critic's input width for observations of `obs_dim`: s, or s then a.
    pub fn critic_input(self, obs_dim: usize) -> usize {
        match self {
            Self::Categorical(_) => obs_dim,
            Self::Gaussian(d) => obs_dim + d,
        }
    }

    /// A critic's output width: one Q per action, or Q(s, a).
    pub fn critic_output(self) -> usize {
        match self {
            Self::Categorical(n) => n,
            Self::Gaussian(_) => 1,
        }
    }

    /// Its name in weight files' metadata: `categorical:<n>` or `gaussian:<d>`.
    pub fn tag(self) -> String {
        match self {
            Self::Categorical(n) => format!("categorical:{n}"),
            Self::Gaussian(d) => format!("gaussian:{d}"),
        }
    }

    /// Reads [`PolicyHead::tag`].
    pub fn parse(tag: &str) -> Option<Self> {
        let (kind, n) = tag.split_once(':')?;
        let n: usize = n.parse().ok().filter(|&n| n > 0)?;
        match kind {
            "categorical" => Some(Self::Categorical(n)),
            "gaussian" => Some(Self::Gaussian(n)),
            _ => None,
        }
    }

    /// The greedy action of every output row (`outputs`, row-major `[rows, self.outputs()]`):
    /// the most likely index, or the squashed mean (rounded to f32, as the wire carries it).
    pub fn greedy(self, outputs: &[f32]) -> Vec<buoy_sim::Action> {
        match self {
            Self::Categorical(n) => outputs
                .chunks_exact(n)
                .map(|row| buoy_sim::Action::Discrete(crate::runner::argmax(row)))
                .collect(),
            Self::Gaussian(d) => outputs
                .chunks_exact(2 * d)
                .map(|row| {
                    let mut a = vec![0.0; d];
                    crate::gaussian::mean_action(row, &mut a);
                    continuous_action(&a)
                })
                .collect(),
        }
    }
}

/// A continuous action from a policy's f64 values, each rounded to f32 first, so that the
/// environment applies exactly what the transition on the wire records. The first two values
/// are the command (the buoy's action has two).
pub fn continuous_action(a: &[f64]) -> buoy_sim::Action {
    let v = |i: usize| f64::from(a.get(i).copied().unwrap_or(0.0) as f32);
    buoy_sim::Action::Continuous([v(0), v(1)])
}

/// The policy: `obs: [batch, obs_dim]` → `[batch, head.outputs()]` (logits, or a Gaussian's
/// `[μ, ρ]`).
#[derive(Clone, Debug)]
pub struct PolicyNet {
    mlp: Mlp,
}

impl PolicyNet {
    /// Parameters under `vb.pp("policy")`.
    pub fn new(cfg: &MlpConfig, vb: VarBuilder) -> Result<Self, ModelError> {
        Ok(Self {
            mlp: Mlp::new(cfg, vb.pp("policy"))?,
        })
    }

    /// Action logits, `[batch, actions]`.
    pub fn logits(&self, obs: &Tensor) -> Result<Tensor, ModelError> {
        Ok(self.mlp.forward(obs)?)
    }

    /// The most likely action of each row (greedy evaluation).
    pub fn greedy(&self, obs: &Tensor) -> Result<Vec<u32>, ModelError> {
        Ok(self
            .logits(obs)?
            .argmax(candle_core::D::Minus1)?
            .to_vec1::<u32>()?)
    }
}

/// Two independent critics: `obs: [batch, obs_dim]` → `([batch, actions], [batch, actions])`.
#[derive(Clone, Debug)]
pub struct TwinQ {
    q1: Mlp,
    q2: Mlp,
}

impl TwinQ {
    /// Parameters under `vb.pp("q1")` and `vb.pp("q2")`.
    pub fn new(cfg: &MlpConfig, vb: VarBuilder) -> Result<Self, ModelError> {
        Ok(Self {
            q1: Mlp::new(cfg, vb.pp("q1"))?,
            q2: Mlp::new(cfg, vb.pp("q2"))?,
        })
    }

    /// Both critics' Q-values for every action (categorical heads: `[batch, actions]`), or
    /// their Q(s, a) for inputs that already hold the action.
    pub fn forward(&self, obs: &Tensor) -> Result<(Tensor, Tensor), ModelError> {
        Ok((self.q1.forward(obs)?, self.q2.forward(obs)?))
    }

    /// Both critics' Q(s, a), `[batch, 1]` each, for continuous actions `actions:
    /// [batch, d]` (the input is s then a).
    pub fn forward_actions(
        &self,
        obs: &Tensor,
        actions: &Tensor,
    ) -> Result<(Tensor, Tensor), ModelError> {
        self.forward(&Tensor::cat(&[obs, actions], 1)?)
    }
}
