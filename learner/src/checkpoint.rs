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
//! against the manifest, so a truncated or altered file is named in the error.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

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

/// Errors of reading or writing checkpoints.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The checkpoint is incomplete, corrupt or not a checkpoint.
    #[error("checkpoint {path}: {reason}")]
    Invalid {
        /// The folder.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

#[derive(Serialize, Deserialize)]
struct ManifestEntry {
    bytes: u64,
    crc32: u32,
}

/// Writes `files` into `dir` with a manifest of their sizes and CRCs, all or nothing (see
/// [`buoy_base::durable::write_dir`]: every file and the manifest synced, then one rename).
pub fn write_folder(dir: &Path, files: &[(&str, &[u8])]) -> Result<(), CheckpointError> {
    let manifest: BTreeMap<String, ManifestEntry> = files
        .iter()
        .map(|(name, bytes)| {
            let entry = ManifestEntry {
                bytes: bytes.len() as u64,
                crc32: crc32fast::hash(bytes),
            };
            ((*name).to_string(), entry)
        })
        .collect();
    let text = serde_json::to_vec_pretty(&manifest).map_err(|e| CheckpointError::Invalid {
        path: dir.to_path_buf(),
        reason: e.to_string(),
    })?;
    let mut all = files.to_vec();
    all.push(("manifest.json", &text));
    buoy_base::durable::write_dir(dir, &all).map_err(|e| io(&e.path)(e.source))
}

/// Reads `name` from a checkpoint folder, checked against its manifest.
pub fn read_checked(dir: &Path, name: &str) -> Result<Vec<u8>, CheckpointError> {
    let invalid = |reason: String| CheckpointError::Invalid {
        path: dir.to_path_buf(),
        reason,
    };
    let mp = dir.join("manifest.json");
    let text = std::fs::read(&mp).map_err(io(&mp))?;
    let manifest: BTreeMap<String, ManifestEntry> =
        serde_json::from_slice(&text).map_err(|e| invalid(format!("bad manifest.json: {e}")))?;
    let entry = manifest
        .get(name)
        .ok_or_else(|| invalid(format!("manifest does not list {name}")))?;
    let p = dir.join(name);
    let bytes = std::fs::read(&p).map_err(io(&p))?;
    if bytes.len() as u64 != entry.bytes || crc32fast::hash(&bytes) != entry.crc32 {
        return Err(invalid(format!(
            "{name} is corrupt ({} bytes, manifest says {}; or its CRC differs)",
            bytes.len(),
            entry.bytes
        )));
    }
    Ok(bytes)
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

fn prune(root: &Path, keep: usize) -> Result<(), CheckpointError> {
    let mut names: Vec<String> = std::fs::read_dir(root)
        .map_err(io(root))?
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().into_string().ok())
        .filter(|n| n.starts_with("update-") && !n.ends_with(".tmp"))
        .collect();
    names.sort();
    let drop_n = names.len().saturating_sub(keep);
    for n in &names[..drop_n] {
        let p = root.join(n);
        std::fs::remove_dir_all(&p).map_err(io(&p))?;
    }
    Ok(())
}

/// Finds the checkpoint folder `path` means: a checkpoint folder itself (it has a
/// manifest), a `checkpoints/` folder, or a run folder (holding `checkpoints/`); the latter
/// two resolve through `latest`.
pub fn resolve(path: &Path) -> Result<PathBuf, CheckpointError> {
    if path.join("manifest.json").is_file() {
        return Ok(path.to_path_buf());
    }
    for root in [path.to_path_buf(), path.join("checkpoints")] {
        let latest = root.join("latest");
        if latest.is_file() {
            let name = std::fs::read_to_string(&latest).map_err(io(&latest))?;
            let dir = root.join(name.trim());
            if dir.join("manifest.json").is_file() {
                return Ok(dir);
            }
            return Err(CheckpointError::Invalid {
                path: dir,
                reason: "named by `latest` but missing or incomplete".into(),
            });
        }
    }
    Err(CheckpointError::Invalid {
        path: path.to_path_buf(),
        reason: "no manifest.json here and no checkpoints/latest: not a checkpoint or run folder"
            .into(),
    })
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

/// A policy to evaluate: its weights and the config it was trained with.
#[derive(Clone, Debug)]
pub struct PolicyFiles {
    /// The folder read.
    pub dir: PathBuf,
    /// Policy safetensors.
    pub policy: Vec<u8>,
    /// The run's config (TOML).
    pub config_toml: String,
}

/// Reads the policy and config of a checkpoint, a `best/` folder, or a run folder (its
/// `checkpoints/best` when present, else the latest checkpoint).
pub fn load_policy(path: &Path) -> Result<PolicyFiles, CheckpointError> {
    let dir = if path.join("manifest.json").is_file() {
        path.to_path_buf()
    } else if path.join("checkpoints/best/manifest.json").is_file() {
        path.join("checkpoints/best")
    } else if path.join("best/manifest.json").is_file() {
        path.join("best")
    } else {
        resolve(path)?
    };
    let policy = read_checked(&dir, "policy.safetensors")?;
    let config_toml = String::from_utf8(read_checked(&dir, "config.toml")?).map_err(|_| {
        CheckpointError::Invalid {
            path: dir.clone(),
            reason: "config.toml is not UTF-8".into(),
        }
    })?;
    Ok(PolicyFiles {
        dir,
        policy,
        config_toml,
    })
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
}
