//! The policy-version lease, `<run>/version-lease`: the learner publishes no version above the
//! number written there, and writes a number further ahead (one durable write, [`SPAN`]
//! versions at a time) before it would. A learner that starts again, from a checkpoint or from
//! nothing, starts above the lease, so a version number never names two policies however many
//! times it is killed between two checkpoints (the checkpoint alone cannot tell: the
//! incarnations after it published versions it never saw).

use std::path::{Path, PathBuf};

/// Versions one lease write covers. Cost: one small durable write per `SPAN` publications.
pub const SPAN: u64 = 1000;

/// The lease of one run folder.
#[derive(Debug)]
pub(crate) struct VersionLease {
    path: PathBuf,
    until: u64,
}

impl VersionLease {
    /// The lease in `run_dir` (0 when there is none yet). An unreadable one is a warning and
    /// counts as none: a resume then relies on the checkpoint's version gap alone.
    pub(crate) fn open(run_dir: &Path) -> Self {
        let path = run_dir.join("version-lease");
        let until = match std::fs::read_to_string(&path) {
            Ok(text) => text.trim().parse().unwrap_or_else(|_| {
                tracing::warn!(path = %path.display(), "version lease unreadable; ignored");
                0
            }),
            Err(_) => 0,
        };
        Self { path, until }
    }

    /// The lease of `run_dir`, with `version` (where this learner starts) raised above every
    /// version an earlier learner of that folder could have published, even one started again
    /// before it checkpointed.
    pub(crate) fn start_above(run_dir: &Path, version: &mut u64) -> Self {
        let lease = Self::open(run_dir);
        if lease.floor() > *version {
            tracing::info!(
                from = *version,
                to = lease.floor(),
                "policy versions start above the lease"
            );
            *version = lease.floor();
        }
        lease
    }

    /// The highest version an earlier learner of this run folder could have published.
    pub(crate) fn floor(&self) -> u64 {
        self.until
    }

    /// Makes `version` publishable: when it is past the lease, writes one `SPAN` further ahead
    /// first. A write that fails (a full disk) is returned and tried again `SPAN` versions
    /// later, not at every publication. Cost: nothing, or one durable write.
    pub(crate) fn cover(&mut self, version: u64) -> Result<(), buoy_base::durable::WriteError> {
        if version <= self.until {
            return Ok(());
        }
        let until = version.saturating_add(SPAN);
        let written = buoy_base::durable::write_file(&self.path, format!("{until}\n").as_bytes());
        self.until = until;
        written
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lease_is_written_ahead_of_every_version_and_read_back_as_the_next_starts_floor() {
        let dir = std::env::temp_dir().join(format!("buoy-lease-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("dir");
        let mut lease = VersionLease::open(&dir);
        assert_eq!(lease.floor(), 0);
        lease.cover(1).expect("write");
        assert_eq!(lease.floor(), 1 + SPAN);
        // Versions inside the lease write nothing.
        std::fs::remove_file(dir.join("version-lease")).expect("rm");
        lease.cover(SPAN).expect("inside");
        assert!(!dir.join("version-lease").exists());
        lease.cover(SPAN + 2).expect("write");
        assert_eq!(VersionLease::open(&dir).floor(), 2 * SPAN + 2);
        std::fs::write(dir.join("version-lease"), "garbage").expect("corrupt");
        assert_eq!(VersionLease::open(&dir).floor(), 0);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
