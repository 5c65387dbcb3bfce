//! The updates mark, `<run>/updates-mark`: the update count this learner has reached, and the
//! updates redone in this run folder so far, rewritten in place after every update (one
//! 16-byte `pwrite` into the page cache, no sync: it outlives the process, not the machine).
//! A learner that starts again, from a checkpoint or from nothing, reads the mark: what the
//! learner before it had reached beyond its own start is work it does again
//! ([`UpdatesMark::start`]), reported in `Status`, the metrics, the summary and a log line.
//! Cost: O(1) per update.

use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::Path;

/// The file's name in the run folder.
pub const FILE: &str = "updates-mark";

/// The open mark of a running learner.
#[derive(Debug)]
pub(crate) struct UpdatesMark {
    file: File,
    /// Updates redone in this run folder, this learner's start included.
    redone: u64,
}

impl UpdatesMark {
    /// The mark of `run_dir` for a learner starting at `updates`: the learner before it reached
    /// the mark's count, so this one redoes what lies between (0 when it starts at or past it,
    /// or on a first start), added to the redone total the mark carries. An unreadable mark
    /// counts as none.
    pub(crate) fn start(run_dir: &Path, updates: u64) -> std::io::Result<Self> {
        let path = run_dir.join(FILE);
        let (reached, redone) = read(&path).unwrap_or((0, 0));
        let now = reached.saturating_sub(updates);
        if now > 0 {
            tracing::warn!(
                updates,
                reached,
                redone = now,
                "the learner before this one had reached update {reached}; {now} updates are \
                 done again ({} in this run so far)",
                redone + now
            );
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)?;
        let mark = Self {
            file,
            redone: redone + now,
        };
        mark.record(updates)?;
        Ok(mark)
    }

    /// Records that `updates` updates are done. O(1).
    pub(crate) fn record(&self, updates: u64) -> std::io::Result<()> {
        let mut bytes = [0u8; 16];
        bytes[..8].copy_from_slice(&updates.to_le_bytes());
        bytes[8..].copy_from_slice(&self.redone.to_le_bytes());
        self.file.write_all_at(&bytes, 0)
    }

    /// Updates redone in this run folder so far.
    pub(crate) fn redone(&self) -> u64 {
        self.redone
    }
}

/// The mark's (updates reached, updates redone), when it is readable.
fn read(path: &Path) -> Option<(u64, u64)> {
    let bytes = std::fs::read(path).ok()?;
    let word = |i: usize| Some(u64::from_le_bytes(bytes.get(i..i + 8)?.try_into().ok()?));
    Some((word(0)?, word(8)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_restart_redoes_what_the_learner_before_it_reached_past_its_start() {
        let dir = std::env::temp_dir().join(format!("buoy-updates-mark-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("dir");
        let first = UpdatesMark::start(&dir, 0).expect("first start");
        assert_eq!(first.redone(), 0, "a first start redoes nothing");
        first.record(1_250).expect("record");
        drop(first);
        // Resumed from the checkpoint at update 1,000: 250 done again.
        let second = UpdatesMark::start(&dir, 1_000).expect("resume");
        assert_eq!(second.redone(), 250);
        second.record(1_100).expect("record");
        drop(second);
        // Killed before its first checkpoint, started from nothing: 1,100 more.
        let third = UpdatesMark::start(&dir, 0).expect("fresh");
        assert_eq!(third.redone(), 1_350);
        drop(third);
        // Resumed past the mark (a checkpoint written elsewhere): nothing redone, total kept.
        assert_eq!(
            UpdatesMark::start(&dir, 5_000).expect("ahead").redone(),
            1_350
        );
        std::fs::write(dir.join(FILE), b"short").expect("corrupt");
        assert_eq!(UpdatesMark::start(&dir, 0).expect("corrupt").redone(), 0);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
