//! The accepted-items mark, `<checkpoint>.accepted`: the next key after the newest item the
//! server has accepted (and is about to acknowledge), rewritten in place after every insert
//! (one 8-byte `pwrite` into the page cache, no sync: it outlives the process, not the
//! machine). A server killed and restored from its checkpoint compares the mark with the
//! checkpoint's next key: the difference is what it had accepted since that checkpoint and
//! lost with the process ([`lost_since`]), reported in `Info` and in the restore's log line.
//! Cost: O(1) per insert, under the table's lock (so the marks are written in key order).

use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

/// Where the mark of the checkpoint at `checkpoint` lives.
pub fn mark_path(checkpoint: &Path) -> PathBuf {
    let mut name = checkpoint.as_os_str().to_owned();
    name.push(".accepted");
    PathBuf::from(name)
}

/// The open mark of a running server.
#[derive(Debug)]
pub struct AcceptedMark {
    file: File,
}

impl AcceptedMark {
    /// Opens (or creates) the mark beside `checkpoint` and writes `next_key` into it: the
    /// restored table's, so that a kill before any insert loses nothing.
    pub fn open(checkpoint: &Path, next_key: u64) -> std::io::Result<Self> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(mark_path(checkpoint))?;
        let mark = Self { file };
        mark.record(next_key)?;
        Ok(mark)
    }

    /// Records that every key below `next_key` has been accepted. O(1).
    pub fn record(&self, next_key: u64) -> std::io::Result<()> {
        self.file.write_all_at(&next_key.to_le_bytes(), 0)
    }
}

/// Items the previous server of `checkpoint` had accepted past `restored_next_key` (the next
/// key of the checkpoint it was restored from; 0 without one): lost with that process. None
/// when there is no readable mark (a first start, or a server that never ran with one).
pub fn lost_since(checkpoint: &Path, restored_next_key: u64) -> Option<u64> {
    let bytes = std::fs::read(mark_path(checkpoint)).ok()?;
    let mark = u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?);
    Some(mark.saturating_sub(restored_next_key))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mark_counts_what_was_accepted_after_the_checkpoint() {
        let dir = std::env::temp_dir().join(format!("buoy-accepted-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("dir");
        let ckpt = dir.join("replay.ckpt");
        assert_eq!(lost_since(&ckpt, 0), None, "no mark yet");
        let mark = AcceptedMark::open(&ckpt, 100).expect("open");
        assert_eq!(lost_since(&ckpt, 100), Some(0));
        mark.record(164).expect("record");
        mark.record(228).expect("record");
        drop(mark);
        // Restored from a checkpoint at key 164: the last batch of 64 was lost.
        assert_eq!(lost_since(&ckpt, 164), Some(64));
        // Reopened by the restored server: nothing lost yet.
        let _again = AcceptedMark::open(&ckpt, 164).expect("reopen");
        assert_eq!(lost_since(&ckpt, 164), Some(0));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
