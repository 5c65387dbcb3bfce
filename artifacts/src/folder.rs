//! The folders a run writes whole or not at all (a checkpoint, `checkpoints/best`): every file
//! listed in a `manifest.json` with its size and CRC-32, written into `<name>.tmp`, synced and
//! renamed; read back checked against the manifest, so a truncated or altered file is named in
//! the error. And the one way to find a run's policy in them ([`load_policy`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Errors of reading or writing checkpoints.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// A file could not be read or written.
    #[error("{path}")]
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

/// `CheckpointError::Io` at `path`, for `map_err`.
pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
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
