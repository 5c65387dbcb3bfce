//! Distilling the buoy policy's rollouts into the winch transformer (behaviour cloning of the
//! cable lengths): windows of τ steps, standardised inputs, a masked MSE on the standardised
//! next-length change, AdamW, early stopping on the validation split, and scores beside the
//! persistence and linear-extrapolation baselines.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use buoy_dataset::{L_DIM, Rollouts, Standardizer, TOKEN_DIM, U_DIM, Windows, split_episodes};
use buoy_model::weights::{decode_tensors, encode_tensors};
use buoy_model::{WinchConfig, WinchNet, Workspace};
use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::metrics::{Gauges, ScalarLog};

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
            model: WinchConfig::default(),
        }
    }
}

impl DistillConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), String> {
        if self.tau == 0 || self.tau > self.model.max_len {
            return Err(format!("distill.tau must be in 1..={}", self.model.max_len));
        }
        if self.batch_size == 0 || self.max_epochs == 0 {
            return Err("distill.batch_size and max_epochs must be at least 1".into());
        }
        if !(self.lr > 0.0 && self.lr.is_finite() && self.weight_decay >= 0.0) {
            return Err("distill.lr must be positive and weight_decay non-negative".into());
        }
        if !(0.0..1.0).contains(&self.val_fraction) {
            return Err("distill.val_fraction must be in [0, 1)".into());
        }
        if self.model.input != TOKEN_DIM || self.model.output != L_DIM {
            return Err(format!(
                "distill.model must take {TOKEN_DIM} inputs and give {L_DIM} outputs"
            ));
        }
        self.model.validate().map_err(|e| e.to_string())
    }
}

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

/// A trained winch model with its standardisation.
#[derive(Clone)]
pub struct WinchModel {
    /// The network.
    pub net: WinchNet,
    /// Input-token statistics.
    pub tokens: Standardizer,
    /// Δl statistics.
    pub delta: Standardizer,
    /// Window length.
    pub tau: usize,
    ws: Workspace,
}

impl std::fmt::Debug for WinchModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WinchModel")
            .field("tau", &self.tau)
            .finish()
    }
}

impl WinchModel {
    /// An untrained model with the given statistics (weights seeded by `seed`).
    pub fn fresh(
        cfg: &WinchConfig,
        tokens: Standardizer,
        delta: Standardizer,
        tau: usize,
        seed: u64,
    ) -> Result<Self, String> {
        Ok(Self {
            net: WinchNet::new(cfg, seed).map_err(|e| e.to_string())?,
            tokens,
            delta,
            tau,
            ws: Workspace::default(),
        })
    }

    /// Trainable values.
    pub fn parameter_count(&self) -> usize {
        self.net.params().len()
    }

    /// The weights and statistics as safetensors bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>, String> {
        let tensors = self
            .net
            .named()
            .into_iter()
            .map(|(n, shape, v)| Ok((n.to_string(), Tensor::from_slice(v, shape, &Device::Cpu)?)))
            .collect::<candle_core::Result<Vec<_>>>()
            .map_err(|e| e.to_string())?;
        let meta = HashMap::from([
            ("format".to_string(), "buoy-winch-v1".to_string()),
            (
                "config".to_string(),
                serde_json::to_string(self.net.config()).map_err(|e| e.to_string())?,
            ),
            (
                "tokens".to_string(),
                serde_json::to_string(&self.tokens).map_err(|e| e.to_string())?,
            ),
            (
                "delta".to_string(),
                serde_json::to_string(&self.delta).map_err(|e| e.to_string())?,
            ),
            ("tau".to_string(), self.tau.to_string()),
        ]);
        encode_tensors(&tensors, meta).map_err(|e| e.to_string())
    }

    /// Loads bytes written by [`WinchModel::to_bytes`].
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, String> {
        let (tensors, meta) = decode_tensors(bytes, &Device::Cpu).map_err(|e| e.to_string())?;
        if meta.get("format").map(String::as_str) != Some("buoy-winch-v1") {
            return Err("not buoy-winch-v1 weights".into());
        }
        let get = |k: &str| meta.get(k).ok_or_else(|| format!("winch weights lack {k}"));
        let cfg: WinchConfig = serde_json::from_str(get("config")?).map_err(|e| e.to_string())?;
        let tokens: Standardizer =
            serde_json::from_str(get("tokens")?).map_err(|e| e.to_string())?;
        let delta: Standardizer = serde_json::from_str(get("delta")?).map_err(|e| e.to_string())?;
        let tau: usize = get("tau")?.parse().map_err(|_| "bad tau".to_string())?;
        if tau == 0 || tau > cfg.max_len {
            return Err(format!(
                "winch weights: tau {tau} outside 1..={}",
                cfg.max_len
            ));
        }
        if tokens.mean.len() != TOKEN_DIM
            || tokens.std.len() != TOKEN_DIM
            || delta.mean.len() != L_DIM
            || delta.std.len() != L_DIM
        {
            return Err("winch weights: statistics of the wrong size".into());
        }
        let mut m = Self::fresh(&cfg, tokens, delta, tau, 0)?;
        let names: Vec<String> = m
            .net
            .named()
            .iter()
            .map(|(n, _, _)| n.to_string())
            .collect();
        for name in names {
            let t = tensors
                .get(&name)
                .ok_or_else(|| format!("winch weights lack {name}"))?;
            let v: Vec<f32> = t
                .flatten_all()
                .and_then(|t| t.to_vec1())
                .map_err(|e| format!("{name}: {e}"))?;
            if v.iter().any(|x| !x.is_finite()) {
                return Err(format!("winch weights: {name} holds non-finite values"));
            }
            m.net.set(&name, t.dims(), &v).map_err(|e| e.to_string())?;
        }
        Ok(m)
    }

    /// Predicted l_{t+1} after the last row of `history` (rows of [u_t, l_t], oldest first;
    /// the last `tau` are used).
    pub fn predict_next(&mut self, history: &[[f32; TOKEN_DIM]]) -> Result<[f32; L_DIM], String> {
        let last = history.last().ok_or("empty history")?;
        let from = history.len().saturating_sub(self.tau);
        let rows = &history[from..];
        let mut x = Vec::with_capacity(rows.len() * TOKEN_DIM);
        for r in rows {
            let mut v = *r;
            self.tokens.apply(&mut v);
            x.extend_from_slice(&v);
        }
        let v = self
            .net
            .predict_last(&x, rows.len(), &mut self.ws)
            .map_err(|e| e.to_string())?;
        let mut dl = [v[0], v[1], v[2]];
        self.delta.invert(&mut dl);
        Ok(std::array::from_fn(|i| last[TOKEN_DIM - L_DIM + i] + dl[i]))
    }
}

/// A batch of `b` windows of `t` steps: standardised tokens `x: [b, t, 15]`, `mask: [b, t]`
/// (0 at left padding) and standardised Δl targets `y: [b, t, 3]`.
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
}

/// The masked MSE of `pred` against `b.y`, and its gradient into `dpred` when given.
fn masked_mse(pred: &[f32], b: &Batch, dpred: Option<&mut Vec<f32>>) -> f64 {
    let n = b.mask.iter().sum::<f32>().max(1.0) as f64 * L_DIM as f64;
    let mut sum = 0.0f64;
    for (k, &m) in b.mask.iter().enumerate() {
        if m != 0.0 {
            for j in 0..L_DIM {
                let e = f64::from(pred[k * L_DIM + j] - b.y[k * L_DIM + j]);
                sum += e * e;
            }
        }
    }
    if let Some(d) = dpred {
        d.clear();
        d.extend(pred.iter().zip(&b.y).enumerate().map(|(i, (p, y))| {
            if b.mask[i / L_DIM] != 0.0 {
                (2.0 * f64::from(p - y) / n) as f32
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
    pub fn new(model: WinchModel, lr: f64, weight_decay: f64) -> Result<Self, String> {
        if !(lr > 0.0 && lr.is_finite() && weight_decay >= 0.0) {
            return Err(format!(
                "bad AdamW settings: lr {lr}, weight decay {weight_decay}"
            ));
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
    pub fn step(&mut self, b: &Batch) -> Result<f32, String> {
        let m = &mut self.model;
        m.net
            .forward(&b.x, &b.mask, b.b, b.t, &mut m.ws)
            .map_err(|e| e.to_string())?;
        if b.y.len() != m.ws.output().len() {
            return Err(format!(
                "{} targets for {} predictions",
                b.y.len(),
                m.ws.output().len()
            ));
        }
        let loss = masked_mse(m.ws.output(), b, Some(&mut self.dout));
        if !loss.is_finite() {
            return Err(format!("training loss became {loss}"));
        }
        self.grad.fill(0.0);
        m.net
            .backward(&mut m.ws, &self.dout, &mut self.grad)
            .map_err(|e| e.to_string())?;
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
fn batch_into(data: &Rollouts, windows: &[buoy_dataset::Window], m: &WinchModel, out: &mut Batch) {
    let (b, t) = (windows.len(), m.tau);
    out.b = b;
    out.t = t;
    out.x.clear();
    out.x.resize(b * t * TOKEN_DIM, 0.0);
    out.mask.clear();
    out.mask.resize(b * t, 0.0);
    out.y.clear();
    out.y.resize(b * t * L_DIM, 0.0);
    for (i, w) in windows.iter().enumerate() {
        for (k, r) in w.rows.iter().enumerate() {
            let Some(r) = *r else { continue };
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

/// Mean masked loss of `m` on `windows` (in chunks of 256).
fn mean_loss(
    data: &Rollouts,
    windows: &[buoy_dataset::Window],
    m: &mut WinchModel,
) -> Result<f64, String> {
    let (mut sum, mut n) = (0.0, 0usize);
    let mut b = Batch::default();
    for chunk in windows.chunks(256) {
        batch_into(data, chunk, m, &mut b);
        m.net
            .forward(&b.x, &b.mask, b.b, b.t, &mut m.ws)
            .map_err(|e| e.to_string())?;
        sum += masked_mse(m.ws.output(), &b, None) * chunk.len() as f64;
        n += chunk.len();
    }
    Ok(if n == 0 { f64::NAN } else { sum / n as f64 })
}

/// Scores `windows` of `data` (the last position of each window is its transition).
pub fn score(data: &Rollouts, windows: &Windows, m: &mut WinchModel) -> Result<Scores, String> {
    let mut s = Scores::default();
    let mut acc = [0.0f64; 6];
    let mut b = Batch::default();
    let t = m.tau;
    for chunk in windows.windows.chunks(256) {
        batch_into(data, chunk, m, &mut b);
        m.net
            .forward(&b.x, &b.mask, b.b, b.t, &mut m.ws)
            .map_err(|e| e.to_string())?;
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
            let dl_pred: [f32; L_DIM] = std::array::from_fn(|j| last[i * L_DIM + j]);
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

/// Where a distillation is.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    /// Current epoch (from 1).
    pub epoch: usize,
    /// Training windows done in this epoch.
    pub windows: usize,
    /// Training windows per epoch.
    pub windows_per_epoch: usize,
    /// Mean training loss of this epoch so far.
    pub train_loss: f64,
    /// The epoch's validation loss, once it has ended.
    pub val_loss: Option<f64>,
}

/// The outcome of a distillation.
#[derive(Clone, Debug, Serialize)]
pub struct DistillReport {
    /// Epochs run.
    pub epochs: usize,
    /// The epoch whose weights were kept (best validation loss).
    pub best_epoch: usize,
    /// (epoch, mean training loss, validation loss) per epoch.
    pub curve: Vec<(usize, f64, f64)>,
    /// Scores on the training split.
    pub train: Scores,
    /// Scores on the validation split.
    pub val: Scores,
    /// Scores on each held-out source (the unfamiliar paths).
    pub heldout: HashMap<String, Scores>,
    /// Training wall time.
    pub wall_s: f64,
    /// Training windows per second.
    pub windows_per_s: f64,
    /// The saved model.
    pub model_path: PathBuf,
}

/// Trains on `train_sets` (their episodes split into training and validation), scores on
/// `heldout`, writes `out/model.safetensors`, `out/report.json`, `out/metrics.csv` and event
/// files, and reports [`Progress`] every 100 steps and after every epoch.
pub fn distill(
    cfg: &DistillConfig,
    train_sets: &[Rollouts],
    heldout: &[Rollouts],
    out: &Path,
    mut progress: impl FnMut(Progress),
) -> Result<DistillReport, String> {
    cfg.validate()?;
    let data = merge(train_sets)?;
    let n_eps = data.episodes().len();
    let (train_eps, val_eps) = split_episodes(n_eps, cfg.val_fraction, cfg.seed);
    let mut train_w = Windows::new(&data, &train_eps, cfg.tau);
    let val_w = Windows::new(&data, &val_eps, cfg.tau);
    if train_w.windows.is_empty() {
        return Err("the dataset has no training transitions".into());
    }
    // Statistics from training rows only.
    let eps = data.episodes();
    let train_rows: Vec<usize> = train_eps
        .iter()
        .flat_map(|&e| eps[e].0..eps[e].0 + eps[e].1)
        .collect();
    let toks: Vec<[f32; TOKEN_DIM]> = train_rows.iter().map(|&r| data.token(r)).collect();
    let tokens = Standardizer::fit(TOKEN_DIM, toks.iter().map(|t| &t[..]));
    let deltas: Vec<[f32; L_DIM]> = train_rows
        .iter()
        .filter(|&&r| r + 1 < data.rows() && data.episode[r + 1] == data.episode[r])
        .map(|&r| {
            let (a, b) = (data.lengths(r), data.lengths(r + 1));
            std::array::from_fn(|j| b[j] - a[j])
        })
        .collect();
    let delta = Standardizer::fit(L_DIM, deltas.iter().map(|d| &d[..]));
    let m = WinchModel::fresh(&cfg.model, tokens, delta, cfg.tau, cfg.seed)?;
    let mut trainer = WinchTrainer::new(m, cfg.lr, cfg.weight_decay)?;
    std::fs::create_dir_all(out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    let mut log = ScalarLog::open(out, Arc::new(Gauges::default())).map_err(|e| e.to_string())?;
    let start = Instant::now();
    let (mut best, mut best_epoch, mut best_bytes) = (f64::INFINITY, 0, trainer.model.to_bytes()?);
    let mut curve = Vec::new();
    let mut trained = 0usize;
    let mut step = 0u64;
    for epoch in 1..=cfg.max_epochs {
        train_w.shuffle(cfg.seed.wrapping_add(epoch as u64));
        let take = cfg
            .windows_per_epoch
            .unwrap_or(usize::MAX)
            .min(train_w.windows.len());
        let (mut sum, mut n) = (0.0, 0usize);
        let mut b = Batch::default();
        for chunk in train_w.windows[..take].chunks(cfg.batch_size) {
            batch_into(&data, chunk, &trainer.model, &mut b);
            let l = trainer
                .step(&b)
                .map_err(|e| format!("epoch {epoch}: {e}"))?;
            if !l.is_finite() {
                return Err(format!("training loss became {l} in epoch {epoch}"));
            }
            sum += f64::from(l);
            n += 1;
            step += 1;
            trained += chunk.len();
            if n % 100 == 0 {
                progress(Progress {
                    epoch,
                    windows: n * cfg.batch_size,
                    windows_per_epoch: take,
                    train_loss: sum / n as f64,
                    val_loss: None,
                });
            }
        }
        let train_loss = sum / n.max(1) as f64;
        let vl = if val_w.windows.is_empty() {
            train_loss
        } else {
            mean_loss(&data, &val_w.windows, &mut trainer.model)?
        };
        curve.push((epoch, train_loss, vl));
        let wall = start.elapsed().as_secs_f64();
        log.write(
            step,
            wall,
            &[("distill/train_loss", train_loss), ("distill/val_loss", vl)],
        )
        .map_err(|e| e.to_string())?;
        let _ = log.flush();
        progress(Progress {
            epoch,
            windows: take,
            windows_per_epoch: take,
            train_loss,
            val_loss: Some(vl),
        });
        if vl < best {
            best = vl;
            best_epoch = epoch;
            best_bytes = trainer.model.to_bytes()?;
        } else if epoch - best_epoch >= cfg.patience {
            break;
        }
    }
    let wall_s = start.elapsed().as_secs_f64();
    let mut m = WinchModel::from_bytes(&best_bytes)?;
    let model_path = out.join("model.safetensors");
    std::fs::write(&model_path, &best_bytes)
        .map_err(|e| format!("{}: {e}", model_path.display()))?;
    let mut report = DistillReport {
        epochs: curve.len(),
        best_epoch,
        curve,
        train: score(&data, &Windows::new(&data, &train_eps, cfg.tau), &mut m)?,
        val: score(&data, &val_w, &mut m)?,
        heldout: HashMap::new(),
        wall_s,
        windows_per_s: trained as f64 / wall_s.max(1e-9),
        model_path,
    };
    for h in heldout {
        let all: Vec<usize> = (0..h.episodes().len()).collect();
        report.heldout.insert(
            h.meta.source.clone(),
            score(h, &Windows::new(h, &all, cfg.tau), &mut m)?,
        );
    }
    std::fs::write(
        out.join("report.json"),
        serde_json::to_vec_pretty(&report).map_err(|e| e.to_string())?,
    )
    .map_err(|e| format!("cannot write the report: {e}"))?;
    Ok(report)
}

/// Concatenates rollouts, renumbering episodes so they stay distinct.
fn merge(sets: &[Rollouts]) -> Result<Rollouts, String> {
    let first = sets.first().ok_or("no training data")?;
    let mut all = Rollouts::new(first.meta.clone());
    let mut base = 0i32;
    for s in sets {
        let n_eps = s.episodes().len() as i32;
        let eps = s.episodes();
        for (k, &(start, len)) in eps.iter().enumerate() {
            for r in start..start + len {
                all.u.extend_from_slice(&s.u[r * U_DIM..(r + 1) * U_DIM]);
                all.l.extend_from_slice(&s.l[r * L_DIM..(r + 1) * L_DIM]);
                all.action.push(s.action[r]);
                all.episode.push(base + k as i32);
                all.step.push(s.step[r]);
            }
        }
        base += n_eps;
    }
    all.validate()?;
    Ok(all)
}

#[cfg(test)]
mod tests {
    use super::*;
    use buoy_dataset::Meta;

    /// Episodes whose lengths follow l_{t+1} = l_t + 0.05·u_0(t): predictable from the token,
    /// invisible to persistence.
    fn synthetic(episodes: usize, source: &str) -> Rollouts {
        let mut r = Rollouts::new(Meta {
            source: source.into(),
            env_config: String::new(),
            policy_checkpoint: String::new(),
            policy_version: 1,
            seed: 0,
        });
        for e in 0..episodes {
            let mut l = [1.0f64, 2.0, 3.0];
            for t in 0..20 {
                let drive = ((e * 7 + t * 3) as f64 * 0.7).sin();
                let u: [f64; 12] =
                    std::array::from_fn(|i| if i == 0 { drive } else { 0.1 * i as f64 });
                r.push(&u, &l, if t == 0 { -1 } else { 1 }, e as i32, t as i32);
                for v in &mut l {
                    *v += 0.05 * drive;
                }
            }
        }
        r
    }

    #[test]
    fn distillation_learns_what_persistence_cannot_and_saves_a_loadable_model() {
        let out = std::env::temp_dir().join(format!("buoy-distill-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let cfg = DistillConfig {
            tau: 8,
            batch_size: 16,
            lr: 3e-3,
            max_epochs: 15,
            patience: 15,
            model: WinchConfig {
                max_len: 8,
                ..WinchConfig::default()
            },
            ..DistillConfig::default()
        };
        let report = distill(
            &cfg,
            &[synthetic(30, "env2")],
            &[synthetic(2, "path1")],
            &out,
            |_| {},
        )
        .expect("distill");
        let first = report.curve[0].1;
        let last = report.curve.last().map_or(f64::NAN, |c| c.1);
        assert!(last < first * 0.5, "training loss {first} -> {last}");
        let held = report.heldout["path1"];
        assert!(held.dl_mse < 0.5 * held.persistence_dl_mse, "{held:?}");
        assert!(held.raw_mse < held.persistence_raw_mse, "{held:?}");
        // The saved model reloads and predicts what the report scored.
        let mut m = WinchModel::from_bytes(&std::fs::read(&report.model_path).expect("read"))
            .expect("load");
        let data = synthetic(1, "x");
        let hist: Vec<[f32; TOKEN_DIM]> = (0..5).map(|r| data.token(r)).collect();
        let next = m.predict_next(&hist).expect("predict");
        let truth = data.lengths(5);
        for j in 0..L_DIM {
            assert!((next[j] - truth[j]).abs() < 0.05, "{next:?} vs {truth:?}");
        }
        assert!(out.join("report.json").is_file() && out.join("metrics.csv").is_file());
        let _ = std::fs::remove_dir_all(&out);
    }
}
