//! The winch transformer: from the last τ steps of [u_t, l_t] it predicts the next cable
//! lengths l_{t+1} at every position (the paper's Eq. 10).
//!
//! The paper fixes one block of multi-head self-attention with 7 heads, a 100-unit
//! feed-forward layer, layer normalisation and a linear head. Choices it leaves open, made here:
//!
//! - width 70 (10 per head), pre-norm residual block, a final layer norm before the head;
//! - fixed sinusoidal positional encoding over the window position;
//! - causal attention plus a key mask for the left padding at episode starts;
//! - the head predicts the standardised change Δl = l_{t+1} − l_t (the caller adds it to l_t);
//!   a model predicting l itself mostly learns to repeat its input.
//!
//! Layer norm and softmax are composed from differentiable ops (candle's fused kernels have
//! no backward pass).

use candle_core::{D, DType, Module, Tensor};
use candle_nn::{Linear, VarBuilder};
use serde::{Deserialize, Serialize};

use crate::ModelError;

/// Sizes of the winch transformer.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WinchConfig {
    /// Values per input token ([u_t, l_t]: 15).
    pub input: usize,
    /// Model width (divisible by `heads`).
    pub width: usize,
    /// Attention heads.
    pub heads: usize,
    /// Feed-forward hidden units.
    pub ffn: usize,
    /// Predicted values (3 cable lengths).
    pub output: usize,
    /// Longest window (τ).
    pub max_len: usize,
}

impl Default for WinchConfig {
    fn default() -> Self {
        Self {
            input: 15,
            width: 70,
            heads: 7,
            ffn: 100,
            output: 3,
            max_len: 50,
        }
    }
}

impl WinchConfig {
    /// Checks the sizes.
    pub fn validate(&self) -> Result<(), buoy_base::InvalidSetting> {
        if self.input == 0 || self.output == 0 || self.ffn == 0 || self.max_len == 0 {
            return buoy_base::InvalidSetting::err(
                "distill.model",
                format!("sizes must be >= 1: {self:?}"),
            );
        }
        if self.heads == 0 || self.width == 0 || !self.width.is_multiple_of(self.heads) {
            return buoy_base::InvalidSetting::err(
                "distill.model.width",
                format!(
                    "{} must be a positive multiple of heads {}",
                    self.width, self.heads
                ),
            );
        }
        Ok(())
    }
}

/// Layer normalisation over the last dimension, composed from differentiable ops.
#[derive(Clone, Debug)]
struct Norm {
    gain: Tensor,
    bias: Tensor,
}

impl Norm {
    fn new(width: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(Self {
            gain: vb.get_with_hints(width, "weight", candle_nn::Init::Const(1.0))?,
            bias: vb.get_with_hints(width, "bias", candle_nn::Init::Const(0.0))?,
        })
    }

    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mean = x.mean_keepdim(D::Minus1)?;
        let centred = x.broadcast_sub(&mean)?;
        let var = centred.sqr()?.mean_keepdim(D::Minus1)?;
        let normed = centred.broadcast_div(&(var + 1e-5)?.sqrt()?)?;
        normed.broadcast_mul(&self.gain)?.broadcast_add(&self.bias)
    }
}

/// The model. Parameters: `embed`, `attn.{q,k,v,out}`, `norm1`, `norm2`, `ffn.{0,1}`,
/// `norm_out`, `head`.
#[derive(Clone, Debug)]
pub struct WinchTransformer {
    cfg: WinchConfig,
    embed: Linear,
    q: Linear,
    k: Linear,
    v: Linear,
    out: Linear,
    norm1: Norm,
    norm2: Norm,
    ffn1: Linear,
    ffn2: Linear,
    norm_out: Norm,
    head: Linear,
    positions: Tensor,
}

/// The fixed sinusoidal position table `[len, width]`, row-major.
pub(crate) fn sinusoid_table(len: usize, width: usize) -> Vec<f32> {
    let mut pe = vec![0.0f32; len * width];
    for pos in 0..len {
        for i in 0..width {
            let rate = 10_000f64.powf(-((i / 2 * 2) as f64) / width as f64);
            let a = pos as f64 * rate;
            pe[pos * width + i] = if i % 2 == 0 { a.sin() } else { a.cos() } as f32;
        }
    }
    pe
}

impl WinchTransformer {
    /// Creates (or loads) the parameters under `vb`.
    pub fn new(cfg: &WinchConfig, vb: VarBuilder) -> Result<Self, ModelError> {
        cfg.validate()?;
        let w = cfg.width;
        let lin = |i, o, name: &str| candle_nn::linear(i, o, vb.pp(name));
        Ok(Self {
            embed: lin(cfg.input, w, "embed")?,
            q: candle_nn::linear(w, w, vb.pp("attn").pp("q"))?,
            k: candle_nn::linear(w, w, vb.pp("attn").pp("k"))?,
            v: candle_nn::linear(w, w, vb.pp("attn").pp("v"))?,
            out: candle_nn::linear(w, w, vb.pp("attn").pp("out"))?,
            norm1: Norm::new(w, vb.pp("norm1"))?,
            norm2: Norm::new(w, vb.pp("norm2"))?,
            ffn1: candle_nn::linear(w, cfg.ffn, vb.pp("ffn").pp("0"))?,
            ffn2: candle_nn::linear(cfg.ffn, w, vb.pp("ffn").pp("1"))?,
            norm_out: Norm::new(w, vb.pp("norm_out"))?,
            head: lin(w, cfg.output, "head")?,
            positions: Tensor::from_vec(
                sinusoid_table(cfg.max_len, w),
                (cfg.max_len, w),
                vb.device(),
            )?,
            cfg: cfg.clone(),
        })
    }

    /// The sizes.
    pub fn config(&self) -> &WinchConfig {
        &self.cfg
    }

    /// Predictions `[batch, len, output]` for tokens `x: [batch, len, input]` whose positions
    /// with `mask: [batch, len]` = 0 are padding (they are never attended to).
    pub fn forward(&self, x: &Tensor, mask: &Tensor) -> Result<Tensor, ModelError> {
        let (b, t, input) = x.dims3()?;
        if input != self.cfg.input || t == 0 || t > self.cfg.max_len {
            return Err(ModelError::Shape(format!(
                "input [{b}, {t}, {input}] does not fit [batch, 1..={}, {}]",
                self.cfg.max_len, self.cfg.input
            )));
        }
        let (w, heads) = (self.cfg.width, self.cfg.heads);
        let hd = w / heads;
        let h = self
            .embed
            .forward(x)?
            .broadcast_add(&self.positions.narrow(0, 0, t)?)?;
        // Attention, pre-norm.
        let n = self.norm1.forward(&h)?;
        let split = |l: &Linear| -> candle_core::Result<Tensor> {
            l.forward(&n)?
                .reshape((b, t, heads, hd))?
                .transpose(1, 2)?
                .contiguous()
        };
        let (q, k, v) = (split(&self.q)?, split(&self.k)?, split(&self.v)?);
        let scores = (q.matmul(&k.transpose(2, 3)?.contiguous()?)? / (hd as f64).sqrt())?;
        // One additive mask, built on the host: −1e9 on future positions and padding keys.
        let keep = mask.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
        let mut add = vec![0.0f32; b * t * t];
        for (bi, rows) in add.chunks_mut(t * t).enumerate() {
            for (i, row) in rows.chunks_mut(t).enumerate() {
                for (j, v) in row.iter_mut().enumerate() {
                    if j > i || keep[bi * t + j] == 0.0 {
                        *v = -1e9;
                    }
                }
            }
        }
        let add = Tensor::from_vec(add, (b, 1, t, t), x.device())?;
        let scores = scores.broadcast_add(&add)?;
        let att = candle_nn::ops::softmax(&scores, D::Minus1)?;
        let ctx = att
            .matmul(&v)?
            .transpose(1, 2)?
            .contiguous()?
            .reshape((b, t, w))?;
        let h = (h + self.out.forward(&ctx)?)?;
        // Feed-forward, pre-norm.
        let f = self
            .ffn2
            .forward(&self.ffn1.forward(&self.norm2.forward(&h)?)?.relu()?)?;
        let h = (h + f)?;
        Ok(self.head.forward(&self.norm_out.forward(&h)?)?)
    }
}
