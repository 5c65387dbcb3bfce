//! `buoy-dataset`: rollouts of a trained buoy policy, recorded for distilling the winch model.
//!
//! One file per source (`env1.safetensors`, `env2.safetensors`, `path1.safetensors`, …), each a
//! plain safetensors file that Python's `safetensors.numpy.load_file` reads as it is:
//!
//! | tensor | dtype | shape | what |
//! | --- | --- | --- | --- |
//! | `u` | F32 | `[rows, 12]` | u_t = s_t followed by h_r |
//! | `l` | F32 | `[rows, 3]` | l_t = [L_AB, L_BC(A), L_BC(L)] |
//! | `action` | I32 | `[rows]` | the discrete action that led to row t (−1 on an episode's first row, and for continuous actions) |
//! | `command` | F32 | `[rows, 2]` | the push on the unit disc that led to row t, either kind (0 on first rows; files without it are discrete and get it from `action`) |
//! | `episode` | I32 | `[rows]` | episode index within the file |
//! | `step` | I32 | `[rows]` | t = 0..=T within the episode |
//!
//! Rows of an episode are consecutive, t = 0 first. The metadata holds the format version,
//! the source, the environment config (TOML), the policy's checkpoint and version and the
//! episode count ([`Meta`]).
//!
//! [`Windows`] cuts episodes into sequences of τ rows ending at every row that has a next row,
//! left-padded at episode starts with a mask; [`split_episodes`] splits by episode with a seed;
//! [`Standardizer`] holds per-feature mean and standard deviation computed on a training split.

use std::collections::HashMap;
use std::path::Path;

use rand_core::{RngCore, SeedableRng};
use serde::{Deserialize, Serialize};

/// Values of u_t.
pub const U_DIM: usize = 12;
/// Values of l_t.
pub const L_DIM: usize = 3;
/// Values of a recorded push.
pub const COMMAND_DIM: usize = 2;
/// Values of a model token [u_t, l_t].
pub const TOKEN_DIM: usize = U_DIM + L_DIM;
/// The format this crate writes and reads.
pub const FORMAT: &str = "buoy-dataset-v1";

/// Everything that can be wrong with a dataset file.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The file could not be read or written.
    #[error("{path}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The rows contradict themselves.
    #[error("{path}: {problem}")]
    Inconsistent {
        /// The file.
        path: String,
        /// What is wrong.
        problem: Inconsistent,
    },
    /// The file is not a valid dataset.
    #[error("{path}: {reason}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
}

/// How a set of rollouts can contradict itself.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Inconsistent {
    /// Value columns of another length than the rows.
    #[error("u has {u} values and l {l} for {rows} rows")]
    ColumnSizes {
        /// Values in `u`.
        u: usize,
        /// Values in `l`.
        l: usize,
        /// Rows.
        rows: usize,
    },
    /// Episode, step or command columns of another length than the rows.
    #[error("episode, step and command columns do not match the rows")]
    IndexColumns,
    /// NaN or infinite values.
    #[error("non-finite values")]
    NonFinite,
    /// An episode whose steps do not count 0, 1, 2, … .
    #[error("episode {episode} is not consecutive from t = 0 (row {row})")]
    NotConsecutive {
        /// The episode.
        episode: i32,
        /// The first row out of order.
        row: usize,
    },
}

/// A file's metadata.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Meta {
    /// `env1`, `env2`, `path1` or `path2`.
    pub source: String,
    /// The environment config the rollouts ran with (TOML).
    pub env_config: String,
    /// The policy's checkpoint folder.
    pub policy_checkpoint: String,
    /// The policy's version.
    pub policy_version: u64,
    /// Seed of the first episode (episode k used `seed + k`).
    pub seed: u64,
}

/// Recorded rollouts of one source.
#[derive(Clone, Debug, PartialEq)]
pub struct Rollouts {
    /// Metadata.
    pub meta: Meta,
    /// u rows, row-major `[rows, 12]`.
    pub u: Vec<f32>,
    /// l rows, row-major `[rows, 3]`.
    pub l: Vec<f32>,
    /// Discrete action per row (−1 on first rows and for continuous actions).
    pub action: Vec<i32>,
    /// The push on the unit disc per row, `[rows, 2]` (0 on first rows).
    pub command: Vec<f32>,
    /// Episode per row.
    pub episode: Vec<i32>,
    /// Step t per row.
    pub step: Vec<i32>,
}

impl Rollouts {
    /// Empty rollouts with `meta`.
    pub fn new(meta: Meta) -> Self {
        Self {
            meta,
            u: Vec::new(),
            l: Vec::new(),
            action: Vec::new(),
            command: Vec::new(),
            episode: Vec::new(),
            step: Vec::new(),
        }
    }

    /// Rows held.
    pub fn rows(&self) -> usize {
        self.action.len()
    }

    /// Appends one row: `action` is what led to it with the push it made (none on an
    /// episode's first row).
    pub fn push(
        &mut self,
        u: &[f64; U_DIM],
        l: &[f64; L_DIM],
        action: Option<(buoy_sim::Action, [f64; 2])>,
        episode: i32,
        step: i32,
    ) {
        self.u.extend(u.iter().map(|&v| v as f32));
        self.l.extend(l.iter().map(|&v| v as f32));
        self.action
            .push(action.and_then(|(a, _)| a.index()).map_or(-1, |i| i as i32));
        let push = action.map_or([0.0; 2], |(_, push)| push);
        self.command.extend(push.iter().map(|&v| v as f32));
        self.episode.push(episode);
        self.step.push(step);
    }

    /// Episodes: (first row, row count), in file order.
    pub fn episodes(&self) -> Vec<(usize, usize)> {
        let mut out: Vec<(usize, usize)> = Vec::new();
        for (i, &e) in self.episode.iter().enumerate() {
            match out.last_mut() {
                Some((start, n)) if self.episode[*start] == e => *n += 1,
                _ => out.push((i, 1)),
            }
        }
        out
    }

    /// Checks the invariants the reader relies on.
    pub fn validate(&self) -> Result<(), Inconsistent> {
        let n = self.rows();
        if self.u.len() != n * U_DIM || self.l.len() != n * L_DIM {
            return Err(Inconsistent::ColumnSizes {
                u: self.u.len(),
                l: self.l.len(),
                rows: n,
            });
        }
        if self.episode.len() != n || self.step.len() != n || self.command.len() != n * COMMAND_DIM
        {
            return Err(Inconsistent::IndexColumns);
        }
        if self
            .u
            .iter()
            .chain(&self.l)
            .chain(&self.command)
            .any(|v| !v.is_finite())
        {
            return Err(Inconsistent::NonFinite);
        }
        for (start, len) in self.episodes() {
            for k in 0..len {
                if self.step[start + k] != k as i32 {
                    return Err(Inconsistent::NotConsecutive {
                        episode: self.episode[start],
                        row: start + k,
                    });
                }
            }
        }
        Ok(())
    }

    /// Writes the file (via a temporary name and a rename).
    pub fn write(&self, path: &Path) -> Result<(), DatasetError> {
        let p = path.display().to_string();
        self.validate()
            .map_err(|problem| DatasetError::Inconsistent {
                path: p.clone(),
                problem,
            })?;
        let f32b = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let i32b = |v: &[i32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let n = self.rows();
        let cols: Vec<(&str, safetensors::Dtype, Vec<usize>, Vec<u8>)> = vec![
            (
                "action",
                safetensors::Dtype::I32,
                vec![n],
                i32b(&self.action),
            ),
            (
                "command",
                safetensors::Dtype::F32,
                vec![n, COMMAND_DIM],
                f32b(&self.command),
            ),
            (
                "episode",
                safetensors::Dtype::I32,
                vec![n],
                i32b(&self.episode),
            ),
            ("l", safetensors::Dtype::F32, vec![n, L_DIM], f32b(&self.l)),
            ("step", safetensors::Dtype::I32, vec![n], i32b(&self.step)),
            ("u", safetensors::Dtype::F32, vec![n, U_DIM], f32b(&self.u)),
        ];
        let views = cols
            .iter()
            .map(|(name, dt, shape, bytes)| {
                safetensors::tensor::TensorView::new(*dt, shape.clone(), bytes)
                    .map(|v| (name.to_string(), v))
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| DatasetError::Invalid {
                path: p.clone(),
                reason: e.to_string(),
            })?;
        let meta = HashMap::from([
            ("format".to_string(), FORMAT.to_string()),
            (
                "meta".to_string(),
                serde_json::to_string(&self.meta).unwrap_or_default(),
            ),
            ("episodes".to_string(), self.episodes().len().to_string()),
        ]);
        let bytes =
            safetensors::serialize(views, Some(meta)).map_err(|e| DatasetError::Invalid {
                path: p.clone(),
                reason: e.to_string(),
            })?;
        buoy_base::durable::write_file(path, &bytes).map_err(|e| DatasetError::Io {
            path: e.path.display().to_string(),
            source: e.source,
        })
    }

    /// Reads a file written by [`Rollouts::write`].
    pub fn read(path: &Path) -> Result<Self, DatasetError> {
        let p = path.display().to_string();
        let bad = |reason: String| DatasetError::Invalid {
            path: p.clone(),
            reason,
        };
        let bytes = std::fs::read(path).map_err(|source| DatasetError::Io {
            path: p.clone(),
            source,
        })?;
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes)
            .map_err(|e| bad(format!("truncated or not a safetensors file: {e}")))?;
        let md = header.metadata().clone().unwrap_or_default();
        if md.get("format").map(String::as_str) != Some(FORMAT) {
            return Err(bad(format!(
                "not a {FORMAT} file (format {:?})",
                md.get("format")
            )));
        }
        let meta: Meta = serde_json::from_str(md.get("meta").map_or("", String::as_str))
            .map_err(|e| bad(format!("bad metadata: {e}")))?;
        let st = safetensors::SafeTensors::deserialize(&bytes)
            .map_err(|e| bad(format!("truncated or corrupt: {e}")))?;
        let get =
            |name: &str, dt: safetensors::Dtype| -> Result<(Vec<usize>, Vec<u8>), DatasetError> {
                let v = st
                    .tensor(name)
                    .map_err(|_| bad(format!("no `{name}` tensor")))?;
                if v.dtype() != dt {
                    return Err(bad(format!("`{name}` is {:?}, expected {dt:?}", v.dtype())));
                }
                Ok((v.shape().to_vec(), v.data().to_vec()))
            };
        let f32s = |b: &[u8]| -> Vec<f32> {
            b.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect()
        };
        let i32s = |b: &[u8]| -> Vec<i32> {
            b.chunks_exact(4)
                .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect()
        };
        let (us, u) = get("u", safetensors::Dtype::F32)?;
        let (ls, l) = get("l", safetensors::Dtype::F32)?;
        let (_, a) = get("action", safetensors::Dtype::I32)?;
        let (_, e) = get("episode", safetensors::Dtype::I32)?;
        let (_, s) = get("step", safetensors::Dtype::I32)?;
        if us.get(1) != Some(&U_DIM) || ls.get(1) != Some(&L_DIM) {
            return Err(bad(format!(
                "u is {us:?} and l {ls:?}; expected [rows, {U_DIM}] and [rows, {L_DIM}]"
            )));
        }
        let action = i32s(&a);
        // Files written before continuous actions have no `command`: their actions are
        // indices into the paper's five, and the push is the index's.
        let command = match st.tensor("command") {
            Ok(v) if v.dtype() == safetensors::Dtype::F32 => f32s(v.data()),
            Ok(v) => return Err(bad(format!("`command` is {:?}, expected F32", v.dtype()))),
            Err(_) => action
                .iter()
                .flat_map(|&i| match u32::try_from(i) {
                    Ok(i) => buoy_sim::action::PAPER
                        .point(i as usize)
                        .unwrap_or_default()
                        .map(|v| v as f32),
                    Err(_) => [0.0; 2],
                })
                .collect(),
        };
        let r = Self {
            meta,
            u: f32s(&u),
            l: f32s(&l),
            action,
            command,
            episode: i32s(&e),
            step: i32s(&s),
        };
        r.validate().map_err(|problem| DatasetError::Inconsistent {
            path: p.clone(),
            problem,
        })?;
        Ok(r)
    }

    /// The model token [u_t, l_t] of `row`.
    pub fn token(&self, row: usize) -> [f32; TOKEN_DIM] {
        std::array::from_fn(|i| {
            if i < U_DIM {
                self.u[row * U_DIM + i]
            } else {
                self.l[row * L_DIM + i - U_DIM]
            }
        })
    }

    /// l of `row`.
    pub fn lengths(&self, row: usize) -> [f32; L_DIM] {
        std::array::from_fn(|i| self.l[row * L_DIM + i])
    }
}

/// Splits episode indices (0..episodes) into (train, validation) with `val_fraction` of them
/// (at least one when there are two or more) in validation, shuffled by `seed`.
pub fn split_episodes(episodes: usize, val_fraction: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
    let mut ids: Vec<usize> = (0..episodes).collect();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    for i in (1..ids.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        ids.swap(i, j);
    }
    let mut n_val = (episodes as f64 * val_fraction).round() as usize;
    if episodes >= 2 {
        n_val = n_val.clamp(1, episodes - 1);
    } else {
        n_val = 0;
    }
    let val = ids[..n_val].to_vec();
    let mut train = ids[n_val..].to_vec();
    train.sort_unstable();
    let mut val = val;
    val.sort_unstable();
    (train, val)
}

/// One training sequence: `tau` positions, left-padded.
#[derive(Clone, Debug, PartialEq)]
pub struct Window {
    /// Row of each position (`None` for padding).
    pub rows: Vec<Option<usize>>,
}

impl Window {
    /// 1 where the position holds a row, 0 for padding.
    pub fn mask(&self) -> Vec<f32> {
        self.rows
            .iter()
            .map(|r| f32::from(u8::from(r.is_some())))
            .collect()
    }
}

/// The windows of some episodes: one ending at every row that has a next row (whose l is the
/// target), each holding that row and up to τ − 1 rows before it in the same episode.
#[derive(Clone, Debug)]
pub struct Windows {
    /// Sequence length τ.
    pub tau: usize,
    /// The windows.
    pub windows: Vec<Window>,
}

impl Windows {
    /// Windows over the episodes `which` (indices into `data.episodes()`).
    pub fn new(data: &Rollouts, which: &[usize], tau: usize) -> Self {
        let eps = data.episodes();
        let mut windows = Vec::new();
        for &e in which {
            let Some(&(start, len)) = eps.get(e) else {
                continue;
            };
            for end in 0..len.saturating_sub(1) {
                let rows = (0..tau)
                    .map(|k| {
                        let back = tau - 1 - k;
                        (end >= back).then(|| start + end - back)
                    })
                    .collect();
                windows.push(Window { rows });
            }
        }
        Self { tau, windows }
    }

    /// Shuffles the windows with `seed`.
    pub fn shuffle(&mut self, seed: u64) {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        for i in (1..self.windows.len()).rev() {
            let j = (rng.next_u64() % (i as u64 + 1)) as usize;
            self.windows.swap(i, j);
        }
    }
}

/// Per-feature mean and standard deviation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Standardizer {
    /// Means.
    pub mean: Vec<f64>,
    /// Standard deviations (at least 1e-6).
    pub std: Vec<f64>,
}

impl Standardizer {
    /// Statistics of the rows `rows` of `dim` features each (row-major `values`).
    pub fn fit<'a>(dim: usize, rows: impl Iterator<Item = &'a [f32]>) -> Self {
        let mut n = 0usize;
        let mut sum = vec![0.0f64; dim];
        let mut sq = vec![0.0f64; dim];
        for r in rows {
            n += 1;
            for (i, &v) in r.iter().enumerate().take(dim) {
                sum[i] += f64::from(v);
                sq[i] += f64::from(v) * f64::from(v);
            }
        }
        let n = n.max(1) as f64;
        let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
        let std = sq
            .iter()
            .zip(&mean)
            .map(|(q, m)| (q / n - m * m).max(0.0).sqrt().max(1e-6))
            .collect();
        Self { mean, std }
    }

    /// (v − mean) / std, feature by feature.
    pub fn apply(&self, v: &mut [f32]) {
        for ((x, m), s) in v.iter_mut().zip(&self.mean).zip(&self.std) {
            *x = ((f64::from(*x) - m) / s) as f32;
        }
    }

    /// The inverse of [`Standardizer::apply`].
    pub fn invert(&self, v: &mut [f32]) {
        for ((x, m), s) in v.iter_mut().zip(&self.mean).zip(&self.std) {
            *x = (f64::from(*x) * s + m) as f32;
        }
    }
}
