//! Training and scoring the winch model: batches of standardised windows, the masked MSE on
//! the standardised change of the lengths, AdamW on flat slices, and scores beside the
//! persistence and linear-extrapolation baselines.

use buoy_dataset::{L_DIM, Rollouts, TOKEN_DIM, Windows};
use serde::{Deserialize, Serialize};

use crate::WinchError;
use crate::model::WinchModel;

/// Scores on one set of transitions (every transition once, with its full window).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Scores {
    /// Transitions scored.
    pub transitions: usize,
    /// MSE of l̂_{t+1} in world units.
    pub raw_mse: f64,
    /// MSE of the standardised Δl.
    pub dl_mse: f64,
    /// Persistence (l̂_{t+1} = l_t): raw MSE.
    pub persistence_raw_mse: f64,
    /// Persistence: standardised-Δl MSE.
    pub persistence_dl_mse: f64,
    /// Linear extrapolation (l̂_{t+1} = 2 l_t − l_{t−1}): raw MSE.
    pub linear_raw_mse: f64,
    /// Linear extrapolation: standardised-Δl MSE.
    pub linear_dl_mse: f64,
}

/// A batch of `b` windows of `t` steps: standardised tokens `x: [b, t, 15]`, `mask: [b, t]`
/// (0 at left padding), standardised Δl targets `y: [b, t, 3]` and what the network's output
/// is added to, `base: [b, t, 3]` (linear extrapolation's standardised Δl for a residual
/// model, 0 otherwise).
#[derive(Clone, Debug, Default)]
pub struct Batch {
    /// Windows.
    pub b: usize,
    /// Steps per window.
    pub t: usize,
    /// Standardised tokens.
    pub x: Vec<f32>,
    /// 1 where a position holds a real step.
    pub mask: Vec<f32>,
    /// Standardised next-length changes.
    pub y: Vec<f32>,
    /// Added to the network's output to give the prediction.
    pub base: Vec<f32>,
}

/// The masked MSE of the prediction `out + b.base` against `b.y`, and its gradient with
/// respect to `out` into `dout` when given.
fn masked_mse(out: &[f32], b: &Batch, dout: Option<&mut Vec<f32>>) -> f64 {
    let n = b.mask.iter().sum::<f32>().max(1.0) as f64 * L_DIM as f64;
    let err = |i: usize| f64::from(out[i] + b.base[i] - b.y[i]);
    let mut sum = 0.0f64;
    for (k, &m) in b.mask.iter().enumerate() {
        if m != 0.0 {
            for j in 0..L_DIM {
                sum += err(k * L_DIM + j).powi(2);
            }
        }
    }
    if let Some(d) = dout {
        d.clear();
        d.extend((0..out.len()).map(|i| {
            if b.mask[i / L_DIM] != 0.0 {
                (2.0 * err(i) / n) as f32
            } else {
                0.0
            }
        }));
    }
    sum / n
}

/// A model and its AdamW optimiser (decoupled weight decay on the linear weights, as
/// candle-nn's and PyTorch's AdamW): one [`WinchTrainer::step`] per batch.
pub struct WinchTrainer {
    /// The model being trained.
    pub model: WinchModel,
    lr: f32,
    weight_decay: f32,
    decay: Vec<bool>,
    grad: Vec<f32>,
    m: Vec<f32>,
    v: Vec<f32>,
    dout: Vec<f32>,
    steps: i32,
}

impl WinchTrainer {
    /// Wraps `model` with AdamW at `lr` and `weight_decay` (β = 0.9, 0.999; ε = 1e-8).
    pub fn new(model: WinchModel, lr: f64, weight_decay: f64) -> Result<Self, WinchError> {
        if !(lr > 0.0 && lr.is_finite() && weight_decay >= 0.0) {
            return Err(WinchError::InvalidConfig {
                key: "distill.lr",
                problem: format!("AdamW needs lr > 0 and decay ≥ 0: lr {lr}, decay {weight_decay}"),
            });
        }
        let n = model.net.params().len();
        Ok(Self {
            decay: model.net.decay_mask(),
            model,
            lr: lr as f32,
            weight_decay: weight_decay as f32,
            grad: vec![0.0; n],
            m: vec![0.0; n],
            v: vec![0.0; n],
            dout: Vec::new(),
            steps: 0,
        })
    }

    /// One gradient step on `b`; returns the loss before the step.
    pub fn step(&mut self, b: &Batch) -> Result<f32, WinchError> {
        let m = &mut self.model;
        m.net.forward(&b.x, &b.mask, b.b, b.t, &mut m.ws)?;
        if b.y.len() != m.ws.output().len() {
            return Err(WinchError::Shape {
                targets: b.y.len(),
                predictions: m.ws.output().len(),
            });
        }
        let loss = masked_mse(m.ws.output(), b, Some(&mut self.dout));
        if !loss.is_finite() {
            return Err(WinchError::Diverged {
                step: self.steps as u64 + 1,
                loss,
            });
        }
        self.grad.fill(0.0);
        m.net.backward(&mut m.ws, &self.dout, &mut self.grad)?;
        self.steps += 1;
        let (b1, b2, eps) = (0.9f32, 0.999f32, 1e-8f32);
        let c1 = 1.0 - b1.powi(self.steps);
        let c2 = 1.0 - b2.powi(self.steps);
        let (lr, wd) = (self.lr, self.weight_decay);
        let params = m.net.params_mut();
        for (i, p) in params.iter_mut().enumerate() {
            let g = self.grad[i];
            let mi = b1 * self.m[i] + (1.0 - b1) * g;
            let vi = b2 * self.v[i] + (1.0 - b2) * g * g;
            self.m[i] = mi;
            self.v[i] = vi;
            if self.decay[i] {
                *p *= 1.0 - lr * wd;
            }
            *p -= lr * (mi / c1) / ((vi / c2).sqrt() + eps);
        }
        Ok(loss as f32)
    }
}

/// Fills `out` with the windows `windows` of `data`, standardised by `m`'s statistics.
pub(crate) fn batch_into(
    data: &Rollouts,
    windows: &[buoy_dataset::Window],
    m: &WinchModel,
    out: &mut Batch,
) {
    let (b, t) = (windows.len(), m.tau);
    out.b = b;
    out.t = t;
    out.x.clear();
    out.x.resize(b * t * TOKEN_DIM, 0.0);
    out.mask.clear();
    out.mask.resize(b * t, 0.0);
    out.y.clear();
    out.y.resize(b * t * L_DIM, 0.0);
    out.base.clear();
    out.base.resize(b * t * L_DIM, 0.0);
    for (i, w) in windows.iter().enumerate() {
        for (k, r) in w.rows.iter().enumerate() {
            let Some(r) = *r else { continue };
            if m.residual {
                let prev = (k >= 1).then(|| w.rows[k - 1]).flatten();
                let lin = linear_delta(data, r, prev, m);
                out.base[(i * t + k) * L_DIM..(i * t + k + 1) * L_DIM].copy_from_slice(&lin);
            }
            let mut tok = data.token(r);
            m.tokens.apply(&mut tok);
            out.x[(i * t + k) * TOKEN_DIM..(i * t + k + 1) * TOKEN_DIM].copy_from_slice(&tok);
            let (l0, l1) = (data.lengths(r), data.lengths(r + 1));
            let mut d: [f32; L_DIM] = std::array::from_fn(|j| l1[j] - l0[j]);
            m.delta.apply(&mut d);
            out.y[(i * t + k) * L_DIM..(i * t + k + 1) * L_DIM].copy_from_slice(&d);
            out.mask[i * t + k] = 1.0;
        }
    }
}

/// Linear extrapolation's standardised Δl at row `r`: l_r − l_prev (0, i.e. persistence, when
/// the window holds no row before `r`).
fn linear_delta(data: &Rollouts, r: usize, prev: Option<usize>, m: &WinchModel) -> [f32; L_DIM] {
    let l0 = data.lengths(r);
    let lp = prev.map_or(l0, |p| data.lengths(p));
    let mut d: [f32; L_DIM] = std::array::from_fn(|j| l0[j] - lp[j]);
    m.delta.apply(&mut d);
    d
}

/// Mean masked loss of `m` on `windows` (in chunks of 256).
pub(crate) fn mean_loss(
    data: &Rollouts,
    windows: &[buoy_dataset::Window],
    m: &mut WinchModel,
) -> Result<f64, WinchError> {
    let (mut sum, mut n) = (0.0, 0usize);
    let mut b = Batch::default();
    for chunk in windows.chunks(256) {
        batch_into(data, chunk, m, &mut b);
        m.net.forward(&b.x, &b.mask, b.b, b.t, &mut m.ws)?;
        sum += masked_mse(m.ws.output(), &b, None) * chunk.len() as f64;
        n += chunk.len();
    }
    Ok(if n == 0 { f64::NAN } else { sum / n as f64 })
}

/// Scores `windows` of `data` (the last position of each window is its transition).
pub fn score(data: &Rollouts, windows: &Windows, m: &mut WinchModel) -> Result<Scores, WinchError> {
    let mut s = Scores::default();
    let mut acc = [0.0f64; 6];
    let mut b = Batch::default();
    let t = m.tau;
    for chunk in windows.windows.chunks(256) {
        batch_into(data, chunk, m, &mut b);
        m.net.forward(&b.x, &b.mask, b.b, b.t, &mut m.ws)?;
        let out = m.ws.output();
        let last: Vec<f32> = (0..chunk.len())
            .flat_map(|i| {
                out[(i * t + t - 1) * L_DIM..(i * t + t) * L_DIM]
                    .iter()
                    .copied()
            })
            .collect();
        for (i, w) in chunk.iter().enumerate() {
            let Some(r) = w.rows[t - 1] else { continue };
            let (l0, l1) = (data.lengths(r), data.lengths(r + 1));
            // The row before (none at an episode's first row: extrapolation is persistence).
            let prev = match (t >= 2).then(|| w.rows[t - 2]).flatten() {
                Some(p) => data.lengths(p),
                None => l0,
            };
            let mut dl_true: [f32; L_DIM] = std::array::from_fn(|j| l1[j] - l0[j]);
            let base = &b.base[(i * t + t - 1) * L_DIM..(i * t + t) * L_DIM];
            let dl_pred: [f32; L_DIM] = std::array::from_fn(|j| last[i * L_DIM + j] + base[j]);
            let mut dl_lin: [f32; L_DIM] = std::array::from_fn(|j| l0[j] - prev[j]);
            let mut raw_pred = dl_pred;
            m.delta.invert(&mut raw_pred);
            m.delta.apply(&mut dl_true);
            let mut dl_zero = [0.0f32; L_DIM];
            m.delta.apply(&mut dl_zero);
            let raw_lin = dl_lin;
            m.delta.apply(&mut dl_lin);
            for j in 0..L_DIM {
                let truth = f64::from(l1[j]);
                let sq = |v: f64| v * v;
                acc[0] += sq(f64::from(l0[j] + raw_pred[j]) - truth);
                acc[1] += sq(f64::from(dl_pred[j] - dl_true[j]));
                acc[2] += sq(f64::from(l0[j]) - truth);
                acc[3] += sq(f64::from(dl_zero[j] - dl_true[j]));
                acc[4] += sq(f64::from(l0[j] + raw_lin[j]) - truth);
                acc[5] += sq(f64::from(dl_lin[j] - dl_true[j]));
            }
            s.transitions += 1;
        }
    }
    let n = (s.transitions * L_DIM).max(1) as f64;
    s.raw_mse = acc[0] / n;
    s.dl_mse = acc[1] / n;
    s.persistence_raw_mse = acc[2] / n;
    s.persistence_dl_mse = acc[3] / n;
    s.linear_raw_mse = acc[4] / n;
    s.linear_dl_mse = acc[5] / n;
    Ok(s)
}
