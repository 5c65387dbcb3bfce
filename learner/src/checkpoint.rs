//! Learner checkpoints: one folder per checkpoint, written whole or not at all.
//!
//! ```text
//! checkpoints/
//!   update-000000012000/   policy, critics, targets, optim (.safetensors), state.json,
//!                          config.toml, manifest.json (size and CRC-32 of every file)
//!   latest                 the name of the newest complete checkpoint
//!   best/                  the best-scoring policy so far: policy.safetensors, eval.json,
//!                          config.toml, manifest.json
//! ```
//!
//! A checkpoint is written into `<name>.tmp`, synced, and renamed; `latest` is replaced by
//! rename too, so a crash leaves the previous checkpoint intact. Loading checks every file
//! against the manifest, so a truncated or altered file is named in the error, and a resume
//! ([`load_resumable`]) passes over an unreadable newest checkpoint to the newest good one.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use buoy_artifacts::folder::{
    CheckpointError, PolicyFiles, io, load_policy, read_checked, resolve, write_folder,
};

use crate::sac::AgentState;

/// Counters saved with a checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LearnerState {
    /// SAC updates done.
    pub updates: u64,
    /// Newest published policy version.
    pub policy_version: u64,
    /// Environment steps reported by actors.
    pub env_steps: u64,
    /// Episodes reported by actors.
    pub episodes: u64,
    /// Training wall time so far (seconds, summed over resumes).
    pub wall_s: f64,
    /// Best validation error seen so far (`EvalReport::validation_error`), if any evaluation
    /// ran.
    pub best_score: Option<f64>,
    /// When both path errors first reached the target: (wall_s, env_steps, updates).
    pub target_reached: Option<(f64, u64, u64)>,
}

/// A complete learner checkpoint in memory.
#[derive(Clone, Debug)]
pub struct Checkpoint {
    /// Networks and optimisers.
    pub agent: AgentState,
    /// Counters.
    pub state: LearnerState,
    /// The effective config of the run (TOML).
    pub config_toml: String,
}

/// The folder name of the checkpoint after `updates` updates.
pub fn checkpoint_name(updates: u64) -> String {
    format!("update-{updates:012}")
}

/// Saves `ckpt` under `root` (the `checkpoints/` folder), points `latest` at it and keeps the
/// newest `keep` checkpoints. Returns the folder.
pub fn save(root: &Path, ckpt: &Checkpoint, keep: usize) -> Result<PathBuf, CheckpointError> {
    std::fs::create_dir_all(root).map_err(io(root))?;
    let name = checkpoint_name(ckpt.state.updates);
    let dir = root.join(&name);
    let state = serde_json::to_vec_pretty(&ckpt.state).map_err(|e| CheckpointError::Invalid {
        path: dir.clone(),
        reason: e.to_string(),
    })?;
    write_folder(
        &dir,
        &[
            ("policy.safetensors", &ckpt.agent.policy),
            ("critics.safetensors", &ckpt.agent.critics),
            ("targets.safetensors", &ckpt.agent.targets),
            ("optim.safetensors", &ckpt.agent.optim),
            ("state.json", &state),
            ("config.toml", ckpt.config_toml.as_bytes()),
        ],
    )?;
    buoy_base::durable::write_file(&root.join("latest"), format!("{name}\n").as_bytes())
        .map_err(|e| io(&e.path)(e.source))?;
    prune(root, keep.max(1))?;
    Ok(dir)
}

/// Removes all but the newest `keep` checkpoints, and any half-written `update-*.tmp` a crash
/// or a full disk left (the one being written has been renamed by now).
fn prune(root: &Path, keep: usize) -> Result<(), CheckpointError> {
    let names: Vec<String> = std::fs::read_dir(root)
        .map_err(io(root))?
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().into_string().ok())
        .filter(|n| n.starts_with("update-"))
        .collect();
    let (partial, mut names): (Vec<String>, Vec<String>) =
        names.into_iter().partition(|n| n.ends_with(".tmp"));
    names.sort();
    let drop_n = names.len().saturating_sub(keep);
    for n in names[..drop_n].iter().chain(&partial) {
        let p = root.join(n);
        std::fs::remove_dir_all(&p).map_err(io(&p))?;
    }
    Ok(())
}

/// Loads the checkpoint `path` resolves to (see [`resolve`]).
pub fn load(path: &Path) -> Result<(PathBuf, Checkpoint), CheckpointError> {
    let dir = resolve(path)?;
    let invalid = |reason: String| CheckpointError::Invalid {
        path: dir.clone(),
        reason,
    };
    let state: LearnerState = serde_json::from_slice(&read_checked(&dir, "state.json")?)
        .map_err(|e| invalid(format!("bad state.json: {e}")))?;
    let config_toml = String::from_utf8(read_checked(&dir, "config.toml")?)
        .map_err(|_| invalid("config.toml is not UTF-8".into()))?;
    let agent = AgentState {
        policy: read_checked(&dir, "policy.safetensors")?,
        critics: read_checked(&dir, "critics.safetensors")?,
        targets: read_checked(&dir, "targets.safetensors")?,
        optim: read_checked(&dir, "optim.safetensors")?,
    };
    Ok((
        dir,
        Checkpoint {
            agent,
            state,
            config_toml,
        },
    ))
}

/// A checkpoint to resume from: the newest that loads, and what was passed over.
#[derive(Debug)]
pub struct Resumable {
    /// The folder loaded.
    pub dir: PathBuf,
    /// What it holds.
    pub checkpoint: Checkpoint,
    /// Newer checkpoints that did not load, newest first, each with why.
    pub skipped: Vec<CheckpointError>,
    /// The update count in the name of the newest checkpoint folder, loadable or not: the run
    /// had gone at least this far.
    pub newest_updates: u64,
}

/// Loads the checkpoint to resume `path` from. A checkpoint folder is loaded as it is; a run or
/// `checkpoints/` folder yields the checkpoint `latest` names, or, when that one is missing or
/// does not load (a torn disk, a corrupt file), the newest complete `update-*` folder that
/// does. Fails with the newest checkpoint's error when none loads. Cost: reading each folder
/// tried, newest first.
pub fn load_resumable(path: &Path) -> Result<Resumable, CheckpointError> {
    if path.join("manifest.json").is_file() {
        let (dir, checkpoint) = load(path)?;
        let newest_updates = checkpoint.state.updates;
        return Ok(Resumable {
            dir,
            checkpoint,
            skipped: Vec::new(),
            newest_updates,
        });
    }
    let root = if path.join("checkpoints").is_dir() {
        path.join("checkpoints")
    } else {
        path.to_path_buf()
    };
    let mut names: Vec<String> = std::fs::read_dir(&root)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok())
                .filter_map(|e| e.file_name().into_string().ok())
                .filter(|n| n.starts_with("update-") && !n.ends_with(".tmp"))
                .collect()
        })
        .unwrap_or_default();
    names.sort_unstable_by(|a, b| b.cmp(a));
    let newest_updates = names
        .first()
        .and_then(|n| n.strip_prefix("update-")?.parse().ok())
        .unwrap_or(0);
    // `latest` first (it is the newest unless a crash fell between the rename and its
    // update), then every complete folder, newest first.
    let latest = resolve(path);
    let mut candidates: Vec<PathBuf> = latest.iter().cloned().collect();
    for n in &names {
        let dir = root.join(n);
        if !candidates.contains(&dir) {
            candidates.push(dir);
        }
    }
    let mut skipped: Vec<CheckpointError> = latest.err().into_iter().collect();
    for dir in candidates {
        match load(&dir) {
            Ok((dir, checkpoint)) => {
                let newest_updates = newest_updates.max(checkpoint.state.updates);
                return Ok(Resumable {
                    dir,
                    checkpoint,
                    skipped,
                    newest_updates,
                });
            }
            Err(e) => skipped.push(e),
        }
    }
    // Not empty: either `latest` did not resolve, or it named a candidate that failed.
    Err(skipped.remove(0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("buoy-ckpt-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn sample(updates: u64) -> Checkpoint {
        Checkpoint {
            agent: AgentState {
                policy: vec![1, 2, 3],
                critics: vec![4; 10],
                targets: vec![5; 10],
                optim: vec![6; 7],
            },
            state: LearnerState {
                updates,
                policy_version: updates / 10,
                env_steps: updates * 4,
                episodes: 3,
                wall_s: 1.5,
                best_score: Some(0.04),
                target_reached: None,
            },
            config_toml: "[sac]\n".into(),
        }
    }

    #[test]
    fn saved_checkpoints_load_back_and_old_ones_are_pruned() {
        let root = tmp("roundtrip");
        for u in [100, 200, 300, 400] {
            save(&root, &sample(u), 2).expect("save");
        }
        let (dir, ck) = load(&root).expect("load");
        assert!(dir.ends_with("update-000000000400"), "{dir:?}");
        assert_eq!(ck.state, sample(400).state);
        assert_eq!(ck.agent.critics, vec![4; 10]);
        let kept: Vec<_> = std::fs::read_dir(&root)
            .expect("ls")
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().into_string().expect("utf8"))
            .filter(|n| n.starts_with("update-"))
            .collect();
        assert_eq!(kept.len(), 2, "{kept:?}");
        // A run folder resolves through checkpoints/latest.
        let run = tmp("run");
        save(&run.join("checkpoints"), &sample(7), 3).expect("save");
        assert_eq!(load(&run).expect("load").1.state.updates, 7);
        let _ = std::fs::remove_dir_all(&root);
        let _ = std::fs::remove_dir_all(&run);
    }

    #[test]
    fn a_corrupt_file_is_named_and_nothing_loads() {
        let root = tmp("corrupt");
        let dir = save(&root, &sample(5), 2).expect("save");
        std::fs::write(dir.join("critics.safetensors"), [4u8; 9]).expect("corrupt");
        let err = load(&root).expect_err("refused").to_string();
        assert!(err.contains("critics.safetensors is corrupt"), "{err}");
        std::fs::remove_file(dir.join("manifest.json")).expect("rm");
        let err = load(&dir).expect_err("refused").to_string();
        assert!(err.contains("not a checkpoint"), "{err}");
        let err = load(&root.join("nowhere"))
            .expect_err("refused")
            .to_string();
        assert!(err.contains("not a checkpoint"), "{err}");
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_resume_passes_over_unreadable_newest_checkpoints_to_the_newest_good_one() {
        let root = tmp("resumable");
        for u in [100, 200, 300] {
            save(&root, &sample(u), 3).expect("save");
        }
        std::fs::create_dir_all(root.join("update-000000000250.tmp")).expect("torn write");
        let newest = root.join(checkpoint_name(300));
        std::fs::write(newest.join("policy.safetensors"), b"garbage").expect("corrupt");
        let r = load_resumable(&root).expect("an older one loads");
        assert!(r.dir.ends_with("update-000000000200"), "{:?}", r.dir);
        assert_eq!(r.checkpoint.state, sample(200).state);
        assert_eq!(r.newest_updates, 300);
        assert_eq!(r.skipped.len(), 1);
        let why = r.skipped[0].to_string();
        assert!(
            why.contains("update-000000000300") && why.contains("policy.safetensors is corrupt"),
            "{why}"
        );
        // `latest` naming a folder that is gone: the newest remaining one.
        std::fs::remove_dir_all(&newest).expect("rm");
        let r = load_resumable(&root).expect("loads");
        assert!(r.dir.ends_with("update-000000000200"), "{:?}", r.dir);
        assert!(r.skipped[0].to_string().contains("named by `latest`"));
        // A checkpoint folder named itself is loaded as it is, or refused.
        save(&root, &sample(400), 3).expect("save");
        assert!(
            !root.join("update-000000000250.tmp").exists(),
            "a save sweeps torn writes"
        );
        let dir = root.join(checkpoint_name(400));
        std::fs::write(dir.join("optim.safetensors"), b"x").expect("corrupt");
        let err = load_resumable(&dir).expect_err("no fallback").to_string();
        assert!(err.contains("optim.safetensors is corrupt"), "{err}");
        // None loads: the newest's error.
        for u in [100, 200] {
            let d = root.join(checkpoint_name(u));
            if d.exists() {
                std::fs::write(d.join("state.json"), b"{").expect("corrupt");
            }
        }
        let err = load_resumable(&root)
            .expect_err("nothing loads")
            .to_string();
        assert!(err.contains("update-000000000400"), "{err}");
        let _ = std::fs::remove_dir_all(&root);
    }
}
