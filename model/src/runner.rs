//! Policy inference for actors and evaluation: weights in, actions out, on plain slices.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};

use crate::weights::{Weights, from_safetensors, load_into};
use crate::{MlpConfig, ModelError, PolicyHead, PolicyNet};

/// A policy network that follows published weights. The network's sizes and head come from the
/// first weights it is given, so actors need no network config.
pub struct PolicyRunner {
    vars: VarMap,
    net: PolicyNet,
    cfg: MlpConfig,
    head: PolicyHead,
    version: u64,
    device: Device,
}

impl std::fmt::Debug for PolicyRunner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyRunner")
            .field("cfg", &self.cfg)
            .field("head", &self.head)
            .field("version", &self.version)
            .finish()
    }
}

impl PolicyRunner {
    /// A runner holding the policy encoded in `bytes` (safetensors from
    /// [`crate::weights::to_safetensors`]).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ModelError> {
        let device = Device::Cpu;
        let weights = from_safetensors(bytes, &device)?;
        let cfg = mlp_config_of(&weights, "policy")?;
        let head = head_of(&weights, &cfg)?;
        let vars = VarMap::new();
        let net = PolicyNet::new(&cfg, VarBuilder::from_varmap(&vars, DType::F32, &device))?;
        load_into(&vars, "policy.", &weights)?;
        Ok(Self {
            vars,
            net,
            cfg,
            head,
            version: weights.version,
            device,
        })
    }

    /// Replaces the weights with those in `bytes`; they must have the same sizes. On any error
    /// the old weights stay.
    pub fn load(&mut self, bytes: &[u8]) -> Result<u64, ModelError> {
        let weights = from_safetensors(bytes, &self.device)?;
        let cfg = mlp_config_of(&weights, "policy")?;
        if cfg != self.cfg {
            return Err(ModelError::Weights(format!(
                "network sizes changed from {:?} to {:?}",
                self.cfg, cfg
            )));
        }
        let head = head_of(&weights, &cfg)?;
        if head != self.head {
            return Err(ModelError::Weights(format!(
                "policy head changed from {} to {}",
                self.head.tag(),
                head.tag()
            )));
        }
        load_into(&self.vars, "policy.", &weights)?;
        self.version = weights.version;
        Ok(self.version)
    }

    /// The version of the weights held.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// The network's sizes.
    pub fn config(&self) -> &MlpConfig {
        &self.cfg
    }

    /// What its output rows mean.
    pub fn head(&self) -> PolicyHead {
        self.head
    }

    /// Output rows, row-major `[rows, head.outputs()]` (logits, or a Gaussian's `[μ, ρ]`), for
    /// `obs` row-major `[rows, input]`.
    pub fn outputs(&self, obs: &[f32], rows: usize) -> Result<Vec<f32>, ModelError> {
        if rows == 0 || obs.len() != rows * self.cfg.input {
            return Err(ModelError::Shape(format!(
                "{} observation values for {rows} rows of {}",
                obs.len(),
                self.cfg.input
            )));
        }
        let x = Tensor::from_slice(obs, (rows, self.cfg.input), &self.device)?;
        Ok(self.net.logits(&x)?.flatten_all()?.to_vec1::<f32>()?)
    }

    /// The greedy action of each row: the most likely index, or the squashed mean.
    pub fn greedy(&self, obs: &[f32], rows: usize) -> Result<Vec<buoy_sim::Action>, ModelError> {
        Ok(self.head.greedy(&self.outputs(obs, rows)?))
    }
}

/// The head the weights declare (categorical over every output when they declare none), checked
/// against the network's output width.
fn head_of(weights: &Weights, cfg: &MlpConfig) -> Result<PolicyHead, ModelError> {
    let head = match &weights.head {
        None => PolicyHead::Categorical(cfg.output),
        Some(tag) => PolicyHead::parse(tag)
            .ok_or_else(|| ModelError::Weights(format!("unknown policy head `{tag}`")))?,
    };
    if head.outputs() != cfg.output {
        return Err(ModelError::Weights(format!(
            "a {} head needs {} outputs, the network has {}",
            head.tag(),
            head.outputs(),
            cfg.output
        )));
    }
    Ok(head)
}

/// Index of the largest value (the first on ties).
pub fn argmax(row: &[f32]) -> u32 {
    let mut best = 0;
    for (i, &v) in row.iter().enumerate() {
        if v > row[best] {
            best = i;
        }
    }
    best as u32
}

/// Samples an index from softmax(`logits`) with the uniform draw `u` in [0, 1).
pub fn sample_categorical(logits: &[f32], u: f64) -> u32 {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let total: f64 = logits.iter().map(|&l| f64::from(l - max).exp()).sum();
    let mut acc = 0.0;
    let target = u * total;
    for (i, &l) in logits.iter().enumerate() {
        acc += f64::from(l - max).exp();
        if target < acc {
            return i as u32;
        }
    }
    logits.len().saturating_sub(1) as u32
}

/// Reads the MLP sizes of the network under `prefix` from its weight shapes
/// (`{prefix}.layers.{i}.weight` is `[out, in]`).
pub fn mlp_config_of(weights: &Weights, prefix: &str) -> Result<MlpConfig, ModelError> {
    let mut dims = Vec::new();
    while let Some(w) = weights
        .tensors
        .get(&format!("{prefix}.layers.{}.weight", dims.len()))
    {
        match w.dims() {
            &[out, inp] => dims.push((inp, out)),
            other => {
                return Err(ModelError::Weights(format!(
                    "{prefix}.layers.{}.weight has shape {other:?}",
                    dims.len()
                )));
            }
        }
    }
    let (Some(first), Some(last)) = (dims.first(), dims.last()) else {
        return Err(ModelError::Weights(format!("no {prefix}.layers.0.weight")));
    };
    if dims.windows(2).any(|w| w[0].1 != w[1].0) {
        return Err(ModelError::Weights(format!(
            "{prefix}: layer widths do not chain: {dims:?}"
        )));
    }
    Ok(MlpConfig {
        input: first.0,
        hidden: dims[..dims.len() - 1].iter().map(|d| d.1).collect(),
        output: last.1,
    })
}
