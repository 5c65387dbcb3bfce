//! Recording a trained policy's greedy rollouts as the winch model's dataset: Env1 and Env2
//! episodes (seeds `seed + k`) and the held-out paths, each episode as rows t = 0..horizon of
//! u_t, l_t and the action that led to t, one safetensors file per source.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use buoy_artifacts::saved::SavedPolicy;
use buoy_dataset::{Meta, Rollouts};
use buoy_model::PolicyRunner;
use buoy_sim::{Acting, Action, Agent, EnvConfig, EpisodeRunner, Mode, Transition, VecEnv};
use serde::Serialize;

use crate::{WinchError, io};

/// One recorded state: u_t, l_t and the action that led to it with its push (none at t = 0).
type Row = ([f64; 12], [f64; 3], Option<(Action, [f64; 2])>);

/// Environments stepped together (one batched forward pass per step).
const BATCH: usize = 256;

/// The greedy policy recording every state it visits, episode by episode.
struct Recorder<'a> {
    runner: &'a PolicyRunner,
    rows: Vec<Vec<Row>>,
    error_sum: f64,
}

impl Agent for Recorder<'_> {
    type Error = WinchError;

    fn act(&mut self, acting: &Acting<'_>, actions: &mut Vec<Action>) -> Result<(), WinchError> {
        actions.extend(self.runner.greedy(acting.obs, acting.envs())?);
        Ok(())
    }

    fn observe(&mut self, env: usize, t: &Transition<'_>) -> Result<(), WinchError> {
        self.error_sum += t.step.error();
        self.rows[env].push((
            t.step.winch_input(),
            t.step.l(),
            Some((t.action, t.step.push)),
        ));
        Ok(())
    }
}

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
    let mut out = Rollouts::new(meta);
    let mut error_sum = 0.0;
    let mut done = 0;
    for first in (0..episodes).step_by(BATCH) {
        let ids: Vec<usize> = (first..episodes.min(first + BATCH)).collect();
        let specs: Vec<(Mode, u64)> = ids.iter().map(|&k| (mode, seed + k as u64)).collect();
        let envs = VecEnv::with_seeds(env_cfg.clone(), &specs, 1)?;
        // Each episode starts with its t = 0 row (no action led to it).
        let rows = (0..envs.len())
            .map(|i| {
                let (u, l) = envs.state(i).unwrap_or_default();
                vec![(u, l.l(), None)]
            })
            .collect();
        let mut rec = Recorder {
            runner,
            rows,
            error_sum: 0.0,
        };
        EpisodeRunner::new(envs).run(&mut rec, env_cfg.horizon)?;
        error_sum += rec.error_sum;
        for (i, ep) in rec.rows.into_iter().enumerate() {
            for (t, (u, l, a)) in ep.iter().enumerate() {
                out.push(u, l, *a, ids[i] as i32, t as i32);
            }
        }
        done += ids.len();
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

impl std::fmt::Display for CollectReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (name, s) in &self.sources {
            writeln!(
                f,
                "{name:>5}  {:>4} episodes  {:>6} rows  tracking error {:.4}",
                s.episodes, s.rows, s.tracking_error
            )?;
        }
        write!(f, "written to {}", self.out)
    }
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
    progress: &mut dyn FnMut(&str, usize, usize),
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
