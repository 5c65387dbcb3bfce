//! Recording a trained policy's greedy rollouts as the winch model's dataset: Env1 and Env2
//! episodes (seeds `seed + k`) and the held-out paths, each episode as rows t = 0..horizon of
//! u_t, l_t and the action that led to t, one safetensors file per source.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use buoy_dataset::{Meta, Rollouts};
use buoy_learner::saved::SavedPolicy;
use buoy_model::PolicyRunner;
use buoy_sim::{Env, EnvConfig, Mode};
use serde::Serialize;

use crate::{WinchError, io};

/// One recorded state: u_t, l_t and the action that led to it.
type Row = ([f64; 12], [f64; 3], i32);

/// Environments stepped together (one batched forward pass per step).
const BATCH: usize = 256;

/// Runs `episodes` greedy episodes of `mode` (seeds `seed + k`) and records every state;
/// returns them with the mean tracking error. `progress` gets the episodes done so far.
pub fn rollouts(
    runner: &PolicyRunner,
    env_cfg: &Arc<EnvConfig>,
    mode: Mode,
    episodes: usize,
    seed: u64,
    meta: Meta,
    mut progress: impl FnMut(usize),
) -> Result<(Rollouts, f64), WinchError> {
    let dim = env_cfg.policy_obs_dim();
    let mut out = Rollouts::new(meta);
    let mut error_sum = 0.0;
    let mut done = 0;
    for first in (0..episodes).step_by(BATCH) {
        let ids: Vec<usize> = (first..episodes.min(first + BATCH)).collect();
        let mut envs = ids
            .iter()
            .map(|&k| Env::new(env_cfg.clone(), mode, seed + k as u64))
            .collect::<Result<Vec<_>, _>>()?;
        let n = envs.len();
        // Rows are appended episode by episode, so gather each episode's rows first.
        let mut rows: Vec<Vec<Row>> = envs
            .iter()
            .map(|e| vec![(e.winch_input(), e.lengths().l(), -1)])
            .collect();
        let mut streaks = vec![0u32; n];
        let mut obs = vec![0.0f32; n * dim];
        for _ in 0..env_cfg.horizon {
            for ((env, row), &s) in envs.iter().zip(obs.chunks_mut(dim)).zip(&streaks) {
                buoy_sim::env::write_policy_obs(env_cfg, &env.observation(), s, row);
            }
            let actions = runner.greedy(&obs, n)?;
            for (i, env) in envs.iter_mut().enumerate() {
                let st = env.step(actions[i])?;
                streaks[i] = st.streak;
                error_sum += st.error();
                rows[i].push((st.winch_input(), st.l(), actions[i] as i32));
            }
        }
        for (i, ep) in rows.into_iter().enumerate() {
            for (t, (u, l, a)) in ep.iter().enumerate() {
                out.push(u, l, *a, ids[i] as i32, t as i32);
            }
        }
        done += n;
        progress(done);
    }
    let steps = (episodes.max(1) as f64) * f64::from(env_cfg.horizon);
    Ok((out, error_sum / steps))
}

/// One recorded source.
#[derive(Clone, Debug, Serialize)]
pub struct Source {
    /// Episodes recorded.
    pub episodes: usize,
    /// Rows written.
    pub rows: usize,
    /// The policy's mean tracking error while recording.
    pub tracking_error: f64,
    /// The file.
    pub file: String,
}

/// What a collection wrote (also saved as `dataset.json` in the output folder).
#[derive(Clone, Debug, Serialize)]
pub struct CollectReport {
    /// The output folder.
    pub out: String,
    /// The policy's checkpoint folder.
    pub policy: String,
    /// The policy's version.
    pub policy_version: u64,
    /// Per source: `env1`, `env2`, `path1`, `path2`.
    pub sources: std::collections::BTreeMap<String, Source>,
}

/// The default output folder: `dataset/` in a run folder, else `./dataset`.
pub fn default_out(checkpoint: &Path) -> PathBuf {
    if checkpoint.join("checkpoints").is_dir() {
        checkpoint.join("dataset")
    } else {
        PathBuf::from("dataset")
    }
}

/// Records `episodes` Env1 and Env2 episodes and one episode of each path with `policy` into
/// `out` (`<source>.safetensors` and `dataset.json`). `progress(source, done, of)` follows.
pub fn collect(
    policy: &SavedPolicy,
    episodes: usize,
    seed: u64,
    out: &Path,
    mut progress: impl FnMut(&str, usize, usize),
) -> Result<CollectReport, WinchError> {
    std::fs::create_dir_all(out).map_err(io(out))?;
    let mut report = CollectReport {
        out: out.display().to_string(),
        policy: policy.files.dir.display().to_string(),
        policy_version: policy.runner.version(),
        sources: Default::default(),
    };
    let sources: [(Mode, usize); 4] = [
        (Mode::Env1, episodes),
        (Mode::Env2, episodes),
        (Mode::Path1, 1),
        (Mode::Path2, 1),
    ];
    for (mode, n) in sources {
        let meta = Meta {
            source: mode.name().to_string(),
            env_config: policy.env.to_toml_string(),
            policy_checkpoint: report.policy.clone(),
            policy_version: report.policy_version,
            seed,
        };
        let (r, err) = rollouts(&policy.runner, &policy.env, mode, n, seed, meta, |done| {
            progress(mode.name(), done, n)
        })?;
        let path = out.join(format!("{}.safetensors", mode.name()));
        r.write(&path)?;
        tracing::info!(source = mode.name(), episodes = n, rows = r.rows(), tracking_error = err, path = %path.display(), "recorded");
        report.sources.insert(
            mode.name().to_string(),
            Source {
                episodes: n,
                rows: r.rows(),
                tracking_error: err,
                file: path.display().to_string(),
            },
        );
    }
    buoy_base::durable::write_file(
        &out.join("dataset.json"),
        &serde_json::to_vec_pretty(&report)?,
    )?;
    Ok(report)
}
