//! The distilled winch model: the transformer with the standardisation of its inputs and
//! outputs, saved and loaded as one safetensors file (`buoy-winch-v1`), and its decision: the
//! next `horizon` steps' cable lengths after a history of [u_t, l_t] rows.

use std::collections::HashMap;

use buoy_dataset::{L_DIM, Standardizer, TOKEN_DIM};
use buoy_model::weights::{decode_tensors, encode_tensors};
use buoy_model::{WinchConfig, WinchNet, Workspace};
use candle_core::{Device, Tensor};

use crate::{BadWeights, WinchError};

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
    /// Whether the network predicts the residual over linear extrapolation (its output is
    /// added to the standardised k·(l_t − l_{t−1})) rather than the standardised change itself.
    pub residual: bool,
    /// Steps ahead it predicts: l_{t+1} … l_{t+horizon} (1: the paper's next step). The
    /// network's output is `horizon` blocks of the three lengths' changes l_{t+k} − l_t, each
    /// standardised with its own statistics (`delta` holds 3 per step ahead).
    pub horizon: usize,
    pub(crate) ws: Workspace,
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
    ) -> Result<Self, WinchError> {
        let horizon = (cfg.output / L_DIM).max(1);
        Ok(Self {
            net: WinchNet::new(cfg, seed)?,
            tokens,
            delta,
            tau,
            residual: false,
            horizon,
            ws: Workspace::default(),
        })
    }

    /// Standardises the change `v` = l_{t+k} − l_t (k = 1 … horizon) with step k's
    /// statistics.
    pub fn standardise_change(&self, k: usize, v: &mut [f32; L_DIM]) {
        let at = (k - 1) * L_DIM;
        for (j, x) in v.iter_mut().enumerate() {
            *x = ((f64::from(*x) - self.delta.mean[at + j]) / self.delta.std[at + j]) as f32;
        }
    }

    /// The inverse of [`WinchModel::standardise_change`].
    pub fn unstandardise_change(&self, k: usize, v: &mut [f32; L_DIM]) {
        let at = (k - 1) * L_DIM;
        for (j, x) in v.iter_mut().enumerate() {
            *x = (f64::from(*x) * self.delta.std[at + j] + self.delta.mean[at + j]) as f32;
        }
    }

    /// Trainable values.
    pub fn parameter_count(&self) -> usize {
        self.net.params().len()
    }

    /// The weights and statistics as safetensors bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>, WinchError> {
        let tensors = self
            .net
            .named()
            .into_iter()
            .map(|(n, shape, v)| Ok((n.to_string(), Tensor::from_slice(v, shape, &Device::Cpu)?)))
            .collect::<candle_core::Result<Vec<_>>>()?;
        let meta = HashMap::from([
            ("format".to_string(), "buoy-winch-v1".to_string()),
            (
                "config".to_string(),
                serde_json::to_string(self.net.config())?,
            ),
            ("tokens".to_string(), serde_json::to_string(&self.tokens)?),
            ("delta".to_string(), serde_json::to_string(&self.delta)?),
            ("tau".to_string(), self.tau.to_string()),
            (
                "predicts".to_string(),
                if self.residual {
                    "residual_over_linear"
                } else {
                    "delta"
                }
                .to_string(),
            ),
        ]);
        Ok(encode_tensors(&tensors, meta)?)
    }

    /// Loads bytes written by [`WinchModel::to_bytes`].
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, WinchError> {
        let bad = |p: BadWeights| WinchError::BadWeights(p);
        let (tensors, meta) = decode_tensors(bytes, &Device::Cpu)?;
        if meta.get("format").map(String::as_str) != Some("buoy-winch-v1") {
            return Err(bad(BadWeights::NotWinchWeights));
        }
        let get = |k: &'static str| meta.get(k).ok_or(bad(BadWeights::Missing(k.into())));
        let cfg: WinchConfig = serde_json::from_str(get("config")?)?;
        let tokens: Standardizer = serde_json::from_str(get("tokens")?)?;
        let delta: Standardizer = serde_json::from_str(get("delta")?)?;
        let tau: usize = get("tau")?
            .parse()
            .map_err(|_| bad(BadWeights::Missing("a numeric tau".into())))?;
        if tau == 0 || tau > cfg.max_len {
            return Err(bad(BadWeights::Tau {
                tau,
                max: cfg.max_len,
            }));
        }
        // Files written before the horizon predict one step.
        if !cfg.output.is_multiple_of(L_DIM)
            || tokens.mean.len() != TOKEN_DIM
            || tokens.std.len() != TOKEN_DIM
            || delta.mean.len() != cfg.output
            || delta.std.len() != cfg.output
        {
            return Err(bad(BadWeights::StatisticsSize));
        }
        // Files written before the residual form predict Δl.
        let residual = match meta.get("predicts").map(String::as_str) {
            None | Some("delta") => false,
            Some("residual_over_linear") => true,
            Some(_) => return Err(bad(BadWeights::Missing("a known `predicts`".into()))),
        };
        let mut m = Self::fresh(&cfg, tokens, delta, tau, 0)?;
        m.residual = residual;
        let names: Vec<String> = m
            .net
            .named()
            .iter()
            .map(|(n, _, _)| n.to_string())
            .collect();
        for name in names {
            let t = tensors
                .get(&name)
                .ok_or_else(|| bad(BadWeights::Missing(name.clone())))?;
            let v: Vec<f32> = t.flatten_all().and_then(|t| t.to_vec1())?;
            if v.iter().any(|x| !x.is_finite()) {
                return Err(bad(BadWeights::NonFinite(name)));
            }
            m.net.set(&name, t.dims(), &v)?;
        }
        Ok(m)
    }

    /// Predicted l_{t+1} after the last row of `history` (rows of [u_t, l_t], oldest first;
    /// the last `tau` are used).
    pub fn predict_next(
        &mut self,
        history: &[[f32; TOKEN_DIM]],
    ) -> Result<[f32; L_DIM], WinchError> {
        Ok(self.predict_ahead(history)?[0])
    }

    /// Predicted l_{t+1} … l_{t+horizon} after the last row of `history` (rows of
    /// [u_t, l_t], oldest first; the last `tau` are used).
    pub fn predict_ahead(
        &mut self,
        history: &[[f32; TOKEN_DIM]],
    ) -> Result<Vec<[f32; L_DIM]>, WinchError> {
        let last = history.last().ok_or(WinchError::EmptyHistory)?;
        let from = history.len().saturating_sub(self.tau);
        let rows = &history[from..];
        let mut x = Vec::with_capacity(rows.len() * TOKEN_DIM);
        for r in rows {
            let mut v = *r;
            self.tokens.apply(&mut v);
            x.extend_from_slice(&v);
        }
        let out = self
            .net
            .predict_last(&x, rows.len(), &mut self.ws)?
            .to_vec();
        let l_now: [f32; L_DIM] = std::array::from_fn(|j| last[TOKEN_DIM - L_DIM + j]);
        // The step's change l_t − l_{t−1} (none at the first row: extrapolation is
        // persistence).
        let step: [f32; L_DIM] = match rows.len() {
            n if n >= 2 => std::array::from_fn(|j| l_now[j] - rows[n - 2][TOKEN_DIM - L_DIM + j]),
            _ => [0.0; L_DIM],
        };
        let mut ahead = Vec::with_capacity(self.horizon);
        for k in 1..=self.horizon {
            let block = &out[(k - 1) * L_DIM..k * L_DIM];
            let mut dl: [f32; L_DIM] = std::array::from_fn(|j| block[j]);
            if self.residual {
                let mut lin: [f32; L_DIM] = std::array::from_fn(|j| k as f32 * step[j]);
                self.standardise_change(k, &mut lin);
                for j in 0..L_DIM {
                    dl[j] += lin[j];
                }
            }
            self.unstandardise_change(k, &mut dl);
            ahead.push(std::array::from_fn(|j| l_now[j] + dl[j]));
        }
        Ok(ahead)
    }
}
