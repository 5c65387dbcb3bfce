//! Checkpoint files of a replay table: written atomically, verified whole before loading.
//!
//! Layout (little-endian):
//!
//! | bytes | field |
//! | --- | --- |
//! | 8 | magic `BUOYRPL\0` |
//! | 4 | format version (2; version 1, without the next field, is read as discrete) |
//! | 4 | obs_dim |
//! | 4 | action_dim (0: discrete actions) |
//! | 8 × 7 | capacity, size, next_key, inserted, sampled, removed, rejected |
//! | 8 | largest priority seen (f64) |
//! | 1 | 1 when per-item priorities follow |
//! | per item, oldest first | obs, next_obs (f32 × obs_dim each), action (u32, or f32 × action_dim), reward f32, flags u8 (terminated, truncated, n-step count − 1), policy version u64, [sum-tree leaf f64] |
//! | 4 | CRC-32 of everything above |
//!
//! Writing goes to `<file>.tmp`, is synced, then renamed over the target, so a crash leaves
//! either the old checkpoint or the new one. Loading checks the length, the checksum, the magic,
//! the version, the obs_dim and the action_dim before it builds anything: a corrupt or mismatched file is
//! refused with the reason and never half-loaded.

use std::path::Path;

use crate::table::ReplayTable;
use crate::{RateLimiter, ReplayError, TableConfig};

const MAGIC: &[u8; 8] = b"BUOYRPL\0";
const VERSION: u32 = 2;
/// Header bytes of a version-2 file (a version-1 file's are 4 fewer: no action_dim).
const HEADER: usize = 8 + 4 + 4 + 4 + 8 * 7 + 8 + 1;

/// Bytes one item takes in the file.
fn item_bytes(obs_dim: usize, action_dim: usize, with_priorities: bool) -> usize {
    8 * obs_dim + 4 * action_dim.max(1) + 4 + 1 + 8 + if with_priorities { 8 } else { 0 }
}

/// What a checkpoint wrote.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CheckpointStats {
    /// Items written.
    pub items: u64,
    /// File size in bytes.
    pub bytes: u64,
}

fn io(path: &Path, e: std::io::Error) -> ReplayError {
    ReplayError::Io {
        path: path.display().to_string(),
        source: std::sync::Arc::new(e),
    }
}

fn refuse(path: &Path, reason: impl Into<String>) -> ReplayError {
    ReplayError::Checkpoint {
        path: path.display().to_string(),
        reason: reason.into(),
    }
}

/// A cursor over a verified byte buffer.
struct Reader<'a> {
    buf: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        let b = self.buf.get(self.at..self.at + N)?;
        self.at += N;
        b.try_into().ok()
    }
    fn u8(&mut self) -> Option<u8> {
        self.take::<1>().map(|b| b[0])
    }
    fn u32(&mut self) -> Option<u32> {
        self.take().map(u32::from_le_bytes)
    }
    fn u64(&mut self) -> Option<u64> {
        self.take().map(u64::from_le_bytes)
    }
    fn f32(&mut self) -> Option<f32> {
        self.take().map(f32::from_le_bytes)
    }
    fn f64(&mut self) -> Option<f64> {
        self.take().map(f64::from_le_bytes)
    }
}

impl ReplayTable {
    /// Writes every live item and the counters to `path` atomically. O(size · obs_dim).
    pub fn write_checkpoint(&self, path: &Path) -> Result<CheckpointStats, ReplayError> {
        write_atomically(path, &self.encode_checkpoint())
    }

    /// The checkpoint file's bytes (see the module docs), in memory only, so a server can
    /// encode under its lock and write after releasing it. O(size · obs_dim).
    pub fn encode_checkpoint(&self) -> CheckpointImage {
        let d = self.cfg.obs_dim;
        let ad = self.cfg.action_dim;
        let with_priorities = self.priorities.is_some();
        let per_item = item_bytes(d, ad, with_priorities);
        let mut buf = Vec::with_capacity(HEADER + self.size as usize * per_item + 4);
        buf.extend_from_slice(MAGIC);
        buf.extend_from_slice(&VERSION.to_le_bytes());
        buf.extend_from_slice(&(d as u32).to_le_bytes());
        buf.extend_from_slice(&(ad as u32).to_le_bytes());
        let (inserted, sampled) = self.limiter.counts();
        for v in [
            self.cfg.capacity as u64,
            self.size,
            self.next_key,
            inserted,
            sampled,
            self.removed_total,
            self.rejected_batches,
        ] {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        buf.extend_from_slice(&self.max_priority.to_le_bytes());
        buf.push(u8::from(with_priorities));
        for key in self.next_key - self.size..self.next_key {
            let s = self.slot(key);
            for v in &self.obs[s * d..(s + 1) * d] {
                buf.extend_from_slice(&v.to_le_bytes());
            }
            for v in &self.next_obs[s * d..(s + 1) * d] {
                buf.extend_from_slice(&v.to_le_bytes());
            }
            if ad == 0 {
                buf.extend_from_slice(&self.action[s].to_le_bytes());
            } else {
                for v in &self.continuous_action[s * ad..(s + 1) * ad] {
                    buf.extend_from_slice(&v.to_le_bytes());
                }
            }
            buf.extend_from_slice(&self.reward[s].to_le_bytes());
            buf.push(self.flags[s]);
            buf.extend_from_slice(&self.policy_version[s].to_le_bytes());
            if let Some(tree) = &self.priorities {
                buf.extend_from_slice(&tree.get(s).to_le_bytes());
            }
        }
        let crc = crc32fast::hash(&buf);
        buf.extend_from_slice(&crc.to_le_bytes());
        CheckpointImage {
            bytes: buf,
            items: self.size,
        }
    }

    /// Reads item `key` (values, flags, version and, when stored, its priority) into its slot.
    fn read_item(
        &mut self,
        r: &mut Reader<'_>,
        key: u64,
        with_priorities: bool,
        max_priority: f64,
        path: &Path,
    ) -> Result<(), ReplayError> {
        let d = self.cfg.obs_dim;
        let bad = || refuse(path, "item data ends early");
        let s = self.slot(key);
        for i in 0..d {
            self.obs[s * d + i] = r.f32().ok_or_else(bad)?;
        }
        for i in 0..d {
            self.next_obs[s * d + i] = r.f32().ok_or_else(bad)?;
        }
        let ad = self.cfg.action_dim;
        if ad == 0 {
            self.action[s] = r.u32().ok_or_else(bad)?;
        } else {
            for i in 0..ad {
                self.continuous_action[s * ad + i] = r.f32().ok_or_else(bad)?;
            }
        }
        self.reward[s] = r.f32().ok_or_else(bad)?;
        self.flags[s] = r.u8().ok_or_else(bad)?;
        self.policy_version[s] = r.u64().ok_or_else(bad)?;
        let leaf = if with_priorities {
            Some(r.f64().ok_or_else(bad)?)
        } else {
            None
        };
        if let Some(tree) = self.priorities.as_mut() {
            let value = match leaf {
                Some(v) if v.is_finite() && v >= 0.0 => v,
                Some(_) => {
                    return Err(refuse(path, format!("item {key} has an invalid priority")));
                }
                None => self.cfg.sampler_leaf(max_priority.max(1.0)),
            };
            tree.set(s, value);
        }
        Ok(())
    }

    /// Builds a table with `cfg` from the checkpoint at `path`. The file must hold items of
    /// `cfg.obs_dim` and no more than `cfg.capacity` of them; priorities are kept when both the
    /// file and `cfg` use the prioritized sampler. O(size · obs_dim).
    pub fn restore(cfg: TableConfig, path: &Path) -> Result<Self, ReplayError> {
        let buf = std::fs::read(path).map_err(|e| io(path, e))?;
        let body = checked_body(path, &buf)?;
        let mut r = Reader {
            buf: body,
            at: MAGIC.len(),
        };
        let short = || refuse(path, "truncated inside the header");
        let version = r.u32().ok_or_else(short)?;
        if !(1..=VERSION).contains(&version) {
            return Err(refuse(
                path,
                format!("format version {version}, this build reads 1..={VERSION}"),
            ));
        }
        let d = r.u32().ok_or_else(short)? as usize;
        if d != cfg.obs_dim {
            return Err(refuse(
                path,
                format!(
                    "items have obs_dim {d}, the table is configured for {}",
                    cfg.obs_dim
                ),
            ));
        }
        let (ad, header) = match version {
            1 => (0, HEADER - 4),
            _ => (r.u32().ok_or_else(short)? as usize, HEADER),
        };
        if ad != cfg.action_dim {
            let kind = |ad: usize| match ad {
                0 => "discrete actions".to_string(),
                d => format!("continuous actions of {d} values"),
            };
            return Err(refuse(
                path,
                format!(
                    "items have {}, the table is configured for {}",
                    kind(ad),
                    kind(cfg.action_dim)
                ),
            ));
        }
        let mut h = [0u64; 7];
        for v in h.iter_mut() {
            *v = r.u64().ok_or_else(short)?;
        }
        let [
            _capacity,
            size,
            next_key,
            inserted,
            sampled,
            removed,
            rejected,
        ] = h;
        let max_priority = r.f64().ok_or_else(short)?;
        let with_priorities = r.u8().ok_or_else(short)? == 1;
        if size > cfg.capacity as u64 {
            return Err(refuse(
                path,
                format!(
                    "{size} items do not fit the configured capacity {}",
                    cfg.capacity
                ),
            ));
        }
        if size > next_key {
            return Err(refuse(
                path,
                format!("size {size} exceeds next key {next_key}"),
            ));
        }
        let per_item = item_bytes(d, ad, with_priorities);
        if body.len() != header + size as usize * per_item {
            return Err(refuse(
                path,
                format!(
                    "{} bytes of items, {size} items need {}",
                    body.len() - header,
                    size as usize * per_item
                ),
            ));
        }
        let mut t = ReplayTable::new(cfg)?;
        for key in next_key - size..next_key {
            t.read_item(&mut r, key, with_priorities, max_priority, path)?;
        }
        t.size = size;
        t.next_key = next_key;
        t.removed_total = removed;
        t.rejected_batches = rejected;
        t.max_priority = if max_priority.is_finite() && max_priority > 0.0 {
            max_priority
        } else {
            1.0
        };
        t.limiter = RateLimiter::with_counts(cfg.rate_limiter, inserted, sampled);
        Ok(t)
    }
}

/// The file's body, once its size, magic and CRC are right.
fn checked_body<'a>(path: &Path, buf: &'a [u8]) -> Result<&'a [u8], ReplayError> {
    // The shorter, version-1 header; the version's own length is checked after the CRC.
    if buf.len() < HEADER {
        return Err(refuse(
            path,
            format!(
                "truncated: {} bytes, the header alone is {}",
                buf.len(),
                HEADER
            ),
        ));
    }
    let (body, tail) = buf.split_at(buf.len() - 4);
    let stored = u32::from_le_bytes([tail[0], tail[1], tail[2], tail[3]]);
    if !body.starts_with(MAGIC) {
        return Err(refuse(path, "not a replay checkpoint (bad magic)"));
    }
    if crc32fast::hash(body) != stored {
        return Err(refuse(
            path,
            "checksum mismatch: the file is corrupt or truncated",
        ));
    }
    Ok(body)
}

/// An encoded checkpoint, ready to be written.
#[derive(Clone, Debug)]
pub struct CheckpointImage {
    bytes: Vec<u8>,
    items: u64,
}

/// Writes `image` to `<path>.tmp`, syncs it and renames it over `path`, so a crash leaves either
/// the old file or the new one.
pub fn write_atomically(
    path: &Path,
    image: &CheckpointImage,
) -> Result<CheckpointStats, ReplayError> {
    buoy_base::durable::write_file(path, &image.bytes).map_err(|e| io(&e.path, e.source))?;
    Ok(CheckpointStats {
        items: image.items,
        bytes: image.bytes.len() as u64,
    })
}
