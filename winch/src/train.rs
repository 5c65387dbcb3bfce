//! Training and scoring the winch model: batches of standardised windows, the masked MSE on
//! the standardised change of the lengths, AdamW on flat slices, and scores beside the
//! persistence and linear-extrapolation baselines.

use buoy_base::InvalidSetting;
use buoy_dataset::{L_DIM, Rollouts, TOKEN_DIM, Windows};
use buoy_model::adam::{AdamStep, DEFAULT_BETAS, DEFAULT_EPS};
use serde::{Deserialize, Serialize};

use crate::WinchError;
use crate::model::WinchModel;

/// Scores on one set of transitions (every transition once, with its full window).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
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
    /// The same per step ahead, k = 1 … horizon (the first is the fields above).
    #[serde(default)]
    pub ahead: Vec<AheadScore>,
}

/// Standardised-change MSE of the prediction of l_{t+k} − l_t, beside persistence
/// (l̂_{t+k} = l_t) and linear extrapolation (l̂_{t+k} = l_t + k·(l_t − l_{t−1})).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AheadScore {
    /// Steps ahead.
    pub k: usize,
    /// Transitions with a step k ahead in their episode.
    pub transitions: usize,
    /// The model.
    pub dl_mse: f64,
    /// Persistence.
    pub persistence_dl_mse: f64,
    /// Linear extrapolation.
    pub linear_dl_mse: f64,
    /// The model's raw MSE of l̂_{t+k}, world units.
    pub raw_mse: f64,
}

/// A batch of `b` windows of `t` steps for a model of horizon H: standardised tokens
/// `x: [b, t, 15]`, `mask: [b, t]` (0 at left padding), standardised change targets
/// `y: [b, t, H, 3]` (l_{t+k} − l_t), `target_mask: [b, t, H]` (0 where step t + k lies past
/// the episode's end) and what the network's output is added to, `base: [b, t, H, 3]`
/// (linear extrapolation's standardised k·(l_t − l_{t−1}) for a residual model, 0
/// otherwise).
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
    /// 1 where a target exists.
    pub target_mask: Vec<f32>,
}

/// The masked MSE of the prediction `out + b.base` against `b.y` over the targets that exist,
/// and its gradient with respect to `out` into `dout` when given.
fn masked_mse(out: &[f32], b: &Batch, dout: Option<&mut Vec<f32>>) -> f64 {
    let n = b.target_mask.iter().sum::<f32>().max(1.0) as f64 * L_DIM as f64;
    let err = |i: usize| f64::from(out[i] + b.base[i] - b.y[i]);
    let mut sum = 0.0f64;
    for (k, &m) in b.target_mask.iter().enumerate() {
        if m != 0.0 {
            for j in 0..L_DIM {
                sum += err(k * L_DIM + j).powi(2);
            }
        }
    }
    if let Some(d) = dout {
        d.clear();
        d.extend((0..out.len()).map(|i| {
            if b.target_mask[i / L_DIM] != 0.0 {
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
    steps: u64,
    /// With two threads: the second half of every batch's passes.
    half: Option<Half>,
}

/// The second thread's share of a step: its pool, its workspace and gradient, and the
/// batch's whole output gathered for the loss.
struct Half {
    pool: rayon::ThreadPool,
    ws: buoy_model::Workspace,
    grad: Vec<f32>,
    out: Vec<f32>,
}

impl WinchTrainer {
    /// Wraps `model` with AdamW at `lr` and `weight_decay` (β = 0.9, 0.999; ε = 1e-8).
    pub fn new(model: WinchModel, lr: f64, weight_decay: f64) -> Result<Self, WinchError> {
        if !(lr > 0.0 && lr.is_finite() && weight_decay >= 0.0) {
            return InvalidSetting::err(
                "distill.lr",
                format!("AdamW needs lr > 0 and decay ≥ 0: lr {lr}, decay {weight_decay}"),
            );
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
            half: None,
        })
    }

    /// Runs each step on `threads` threads (1 or 2): the batch's windows are split in two,
    /// their forward and backward passes run side by side, and the two gradients are summed
    /// (the same gradient as one pass, up to the order of the sums).
    pub fn with_threads(mut self, threads: usize) -> Result<Self, WinchError> {
        self.half = match threads {
            0 | 1 => None,
            _ => Some(Half {
                // Two workers: the caller waits while they run the two halves.
                pool: rayon::ThreadPoolBuilder::new()
                    .num_threads(2)
                    .thread_name(|i| format!("buoy-distill-{i}"))
                    .build()
                    .map_err(|e| {
                        InvalidSetting::new(
                            "distill.threads",
                            format!("cannot start a thread: {e}"),
                        )
                    })?,
                ws: buoy_model::Workspace::default(),
                grad: vec![0.0; self.grad.len()],
                out: Vec::new(),
            }),
        };
        Ok(self)
    }

    /// One gradient step on `b`; returns the loss before the step.
    pub fn step(&mut self, b: &Batch) -> Result<f32, WinchError> {
        let loss = match self.half.as_mut() {
            Some(half) if b.b >= 2 => {
                Self::gradient_split(&mut self.model, half, b, &mut self.dout, &mut self.grad)?
            }
            _ => Self::gradient(&mut self.model, b, &mut self.dout, &mut self.grad)?,
        };
        if !loss.is_finite() {
            return Err(WinchError::Diverged {
                step: self.steps + 1,
                loss,
            });
        }
        self.steps += 1;
        let kernel = AdamStep::new(f64::from(self.lr), DEFAULT_BETAS, DEFAULT_EPS, self.steps);
        let decayed = 1.0 - self.lr * self.weight_decay;
        let params = self.model.net.params_mut();
        for (i, p) in params.iter_mut().enumerate() {
            if self.decay[i] {
                *p *= decayed;
            }
            kernel.apply(p, self.grad[i], &mut self.m[i], &mut self.v[i]);
        }
        Ok(loss as f32)
    }
}

impl WinchTrainer {
    /// The loss on `b` and its gradient into `grad`, on this thread.
    fn gradient(
        m: &mut WinchModel,
        b: &Batch,
        dout: &mut Vec<f32>,
        grad: &mut [f32],
    ) -> Result<f64, WinchError> {
        m.net.forward(&b.x, &b.mask, b.b, b.t, &mut m.ws)?;
        check_shape(b, m.ws.output().len())?;
        let loss = masked_mse(m.ws.output(), b, Some(dout));
        if loss.is_finite() {
            grad.fill(0.0);
            m.net.backward(&mut m.ws, dout, grad)?;
        }
        Ok(loss)
    }

    /// The same with the batch's windows split between this thread and `half`'s: the first
    /// ⌊b/2⌋ windows here, the rest there; the outputs gathered for the loss, the two
    /// gradients summed into `grad`.
    fn gradient_split(
        m: &mut WinchModel,
        half: &mut Half,
        b: &Batch,
        dout: &mut Vec<f32>,
        grad: &mut [f32],
    ) -> Result<f64, WinchError> {
        let (h, t) = (b.b / 2, b.t);
        let x_split = h * t * m.net.config().input;
        if b.x.len() != b.b * t * m.net.config().input || b.mask.len() != b.b * t {
            // A malformed batch: the one-thread pass reports what is wrong with it.
            return Self::gradient(m, b, dout, grad);
        }
        let (x0, x1) = b.x.split_at(x_split);
        let (k0, k1) = b.mask.split_at(h * t);
        let (net, ws0) = (&m.net, &mut m.ws);
        let (ws1, grad1) = (&mut half.ws, &mut half.grad);
        let (f0, f1) = half.pool.join(
            || net.forward(x0, k0, h, t, ws0),
            || net.forward(x1, k1, b.b - h, t, ws1),
        );
        f0?;
        f1?;
        half.out.clear();
        half.out.extend_from_slice(ws0.output());
        half.out.extend_from_slice(ws1.output());
        check_shape(b, half.out.len())?;
        let loss = masked_mse(&half.out, b, Some(dout));
        if !loss.is_finite() {
            return Ok(loss);
        }
        let (d0, d1) = dout.split_at(ws0.output().len());
        grad.fill(0.0);
        grad1.fill(0.0);
        let (g0, g1) = half.pool.join(
            || net.backward(ws0, d0, grad),
            || net.backward(ws1, d1, grad1),
        );
        g0?;
        g1?;
        for (g, o) in grad.iter_mut().zip(grad1.iter()) {
            *g += o;
        }
        Ok(loss)
    }
}

/// A batch whose targets do not match the predictions is refused.
fn check_shape(b: &Batch, predictions: usize) -> Result<(), WinchError> {
    if b.y.len() != predictions {
        return Err(WinchError::Shape {
            targets: b.y.len(),
            predictions,
        });
    }
    Ok(())
}

/// l at row `r + k` when that row is in `r`'s episode.
fn ahead(data: &Rollouts, r: usize, k: usize) -> Option<[f32; L_DIM]> {
    (r + k < data.rows() && data.episode[r + k] == data.episode[r]).then(|| data.lengths(r + k))
}

/// Fills `out` with the windows `windows` of `data`, standardised by `m`'s statistics.
pub(crate) fn batch_into(
    data: &Rollouts,
    windows: &[buoy_dataset::Window],
    m: &WinchModel,
    out: &mut Batch,
) {
    let (b, t, h) = (windows.len(), m.tau, m.horizon);
    out.b = b;
    out.t = t;
    out.x.clear();
    out.x.resize(b * t * TOKEN_DIM, 0.0);
    out.mask.clear();
    out.mask.resize(b * t, 0.0);
    out.y.clear();
    out.y.resize(b * t * h * L_DIM, 0.0);
    out.base.clear();
    out.base.resize(b * t * h * L_DIM, 0.0);
    out.target_mask.clear();
    out.target_mask.resize(b * t * h, 0.0);
    for (i, w) in windows.iter().enumerate() {
        for (p, r) in w.rows.iter().enumerate() {
            let Some(r) = *r else { continue };
            let mut tok = data.token(r);
            m.tokens.apply(&mut tok);
            out.x[(i * t + p) * TOKEN_DIM..(i * t + p + 1) * TOKEN_DIM].copy_from_slice(&tok);
            out.mask[i * t + p] = 1.0;
            let l0 = data.lengths(r);
            // The step's change (0, i.e. persistence, when the window holds no row before r).
            let prev = (p >= 1).then(|| w.rows[p - 1]).flatten();
            let lp = prev.map_or(l0, |q| data.lengths(q));
            for k in 1..=h {
                let Some(lk) = ahead(data, r, k) else { break };
                let at = ((i * t + p) * h + k - 1) * L_DIM;
                let mut d: [f32; L_DIM] = std::array::from_fn(|j| lk[j] - l0[j]);
                m.standardise_change(k, &mut d);
                out.y[at..at + L_DIM].copy_from_slice(&d);
                if m.residual {
                    let mut lin: [f32; L_DIM] = std::array::from_fn(|j| k as f32 * (l0[j] - lp[j]));
                    m.standardise_change(k, &mut lin);
                    out.base[at..at + L_DIM].copy_from_slice(&lin);
                }
                out.target_mask[(i * t + p) * h + k - 1] = 1.0;
            }
        }
    }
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

/// Scores `windows` of `data` (the last position of each window is its transition), per step
/// ahead; the k = 1 figures also fill the top-level fields.
pub fn score(data: &Rollouts, windows: &Windows, m: &mut WinchModel) -> Result<Scores, WinchError> {
    let h = m.horizon;
    // Per step ahead: Σ raw², Σ model², Σ persistence², Σ linear², and the raw ones of the
    // baselines for k = 1; counts.
    let mut acc = vec![[0.0f64; 6]; h];
    let mut counts = vec![0usize; h];
    let mut b = Batch::default();
    let t = m.tau;
    for chunk in windows.windows.chunks(256) {
        batch_into(data, chunk, m, &mut b);
        m.net.forward(&b.x, &b.mask, b.b, b.t, &mut m.ws)?;
        let out = m.ws.output();
        for (i, w) in chunk.iter().enumerate() {
            let Some(r) = w.rows[t - 1] else { continue };
            let l0 = data.lengths(r);
            // The row before (none at an episode's first row: extrapolation is persistence).
            let prev = match (t >= 2).then(|| w.rows[t - 2]).flatten() {
                Some(q) => data.lengths(q),
                None => l0,
            };
            for k in 1..=h {
                let Some(lk) = ahead(data, r, k) else { break };
                let at = ((i * t + t - 1) * h + k - 1) * L_DIM;
                let mut dl_true: [f32; L_DIM] = std::array::from_fn(|j| lk[j] - l0[j]);
                let dl_pred: [f32; L_DIM] = std::array::from_fn(|j| out[at + j] + b.base[at + j]);
                let mut raw_pred = dl_pred;
                m.unstandardise_change(k, &mut raw_pred);
                let raw_lin: [f32; L_DIM] = std::array::from_fn(|j| k as f32 * (l0[j] - prev[j]));
                let mut dl_lin = raw_lin;
                m.standardise_change(k, &mut dl_true);
                m.standardise_change(k, &mut dl_lin);
                let mut dl_zero = [0.0f32; L_DIM];
                m.standardise_change(k, &mut dl_zero);
                let a = &mut acc[k - 1];
                for j in 0..L_DIM {
                    let truth = f64::from(lk[j]);
                    let sq = |v: f64| v * v;
                    a[0] += sq(f64::from(l0[j] + raw_pred[j]) - truth);
                    a[1] += sq(f64::from(dl_pred[j] - dl_true[j]));
                    a[2] += sq(f64::from(l0[j]) - truth);
                    a[3] += sq(f64::from(dl_zero[j] - dl_true[j]));
                    a[4] += sq(f64::from(l0[j] + raw_lin[j]) - truth);
                    a[5] += sq(f64::from(dl_lin[j] - dl_true[j]));
                }
                counts[k - 1] += 1;
            }
        }
    }
    let mean = |k: usize, i: usize| acc[k][i] / (counts[k] * L_DIM).max(1) as f64;
    Ok(Scores {
        transitions: counts[0],
        raw_mse: mean(0, 0),
        dl_mse: mean(0, 1),
        persistence_raw_mse: mean(0, 2),
        persistence_dl_mse: mean(0, 3),
        linear_raw_mse: mean(0, 4),
        linear_dl_mse: mean(0, 5),
        ahead: (0..h)
            .map(|k| AheadScore {
                k: k + 1,
                transitions: counts[k],
                dl_mse: mean(k, 1),
                persistence_dl_mse: mean(k, 3),
                linear_dl_mse: mean(k, 5),
                raw_mse: mean(k, 0),
            })
            .collect(),
    })
}

#[cfg(test)]
mod tests {
    use buoy_dataset::Standardizer;
    use buoy_model::WinchConfig;

    use super::*;

    fn trainer(threads: usize) -> WinchTrainer {
        let identity = |dim: usize| Standardizer {
            mean: vec![0.0; dim],
            std: vec![1.0; dim],
        };
        let cfg = WinchConfig {
            width: 16,
            heads: 2,
            ffn: 32,
            ..WinchConfig::default()
        };
        let model =
            WinchModel::fresh(&cfg, identity(TOKEN_DIM), identity(L_DIM), 12, 3).expect("model");
        WinchTrainer::new(model, 1e-3, 0.01)
            .and_then(|t| t.with_threads(threads))
            .expect("trainer")
    }

    /// Seven windows of 12 steps, the first two left-padded, some targets missing.
    fn batch() -> Batch {
        let (b, t) = (7, 12);
        let wave = |n: usize, f: f32| (0..n).map(|i| (i as f32 * f).sin()).collect::<Vec<f32>>();
        let mut mask = vec![1.0; b * t];
        mask[..3].fill(0.0);
        mask[t..t + 5].fill(0.0);
        let mut target_mask = vec![1.0; b * t];
        target_mask[b * t - 4..].fill(0.0);
        Batch {
            b,
            t,
            x: wave(b * t * TOKEN_DIM, 0.37),
            mask,
            y: wave(b * t * L_DIM, 0.11),
            base: wave(b * t * L_DIM, 0.05),
            target_mask,
        }
    }

    #[test]
    fn a_gradient_split_over_two_threads_is_the_one_thread_gradient() {
        let (mut one, mut two) = (trainer(1), trainer(2));
        let b = batch();
        let n = one.grad.len();
        let (mut g1, mut g2) = (vec![0.0; n], vec![0.0; n]);
        let (mut d1, mut d2) = (Vec::new(), Vec::new());
        let l1 = WinchTrainer::gradient(&mut one.model, &b, &mut d1, &mut g1).expect("one");
        let half = two.half.as_mut().expect("two threads");
        let l2 =
            WinchTrainer::gradient_split(&mut two.model, half, &b, &mut d2, &mut g2).expect("two");
        assert!((l1 - l2).abs() <= 1e-9 * l1.abs(), "{l1} vs {l2}");
        assert_eq!(d1, d2, "the same output gradient");
        let scale = g1.iter().fold(0.0f32, |m, g| m.max(g.abs()));
        assert!(scale > 0.0);
        for (i, (a, b)) in g1.iter().zip(&g2).enumerate() {
            assert!((a - b).abs() <= 1e-5 * scale, "parameter {i}: {a} vs {b}");
        }
        // Both steps train: the loss falls over a few steps either way.
        let first = two.step(&b).expect("step");
        let mut last = first;
        for _ in 0..20 {
            last = two.step(&b).expect("step");
        }
        assert!(last < first, "{first} -> {last}");
    }
}
