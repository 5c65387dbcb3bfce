//! Writes that a crash cannot leave half done: a file (or a folder of files) is written under
//! a temporary name, synced, renamed over the target, and the parent folder is synced so the
//! rename itself survives a power cut. Readers see the old content or the new, never a mix.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A failed durable write: what was being written and why it failed.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {}", path.display())]
pub struct WriteError {
    /// The file or folder.
    pub path: PathBuf,
    /// The I/O error.
    #[source]
    pub source: std::io::Error,
}

fn at(path: &Path) -> impl FnOnce(std::io::Error) -> WriteError + '_ {
    move |source| WriteError {
        path: path.to_path_buf(),
        source,
    }
}

/// `path` with `suffix` appended to its file name (`a/b.ckpt` → `a/b.ckpt.tmp`).
fn with_suffix(path: &Path, suffix: &str) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(suffix);
    PathBuf::from(name)
}

/// Syncs a folder, so the renames and creations inside it are on disk. Cost: one fsync.
pub fn sync_dir(dir: &Path) -> Result<(), WriteError> {
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    File::open(dir).and_then(|d| d.sync_all()).map_err(at(dir))
}

fn write_synced(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    let mut f = File::create(path).map_err(at(path))?;
    f.write_all(bytes).map_err(at(path))?;
    f.sync_all().map_err(at(path))
}

/// Replaces `path` with `bytes`: written to `<path>.tmp`, synced, renamed over `path`, parent
/// synced. Cost: the write plus two fsyncs.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    let tmp = with_suffix(path, ".tmp");
    write_synced(&tmp, bytes)?;
    std::fs::rename(&tmp, path).map_err(at(path))?;
    sync_dir(path.parent().unwrap_or(Path::new(".")))
}

/// Replaces `path` with what `write` writes into the open file (a stream too large to hold in
/// memory): written to `<path>.tmp`, synced, renamed over `path`, parent synced. When `write`
/// fails the temporary file is removed and `path` is untouched. Cost: the write plus two fsyncs.
pub fn write_file_with(
    path: &Path,
    write: impl FnOnce(&mut File) -> std::io::Result<()>,
) -> Result<(), WriteError> {
    let tmp = with_suffix(path, ".tmp");
    let result = File::create(&tmp)
        .and_then(|mut f| write(&mut f).and_then(|()| f.sync_all()))
        .map_err(at(&tmp));
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(at(path))?;
    sync_dir(path.parent().unwrap_or(Path::new(".")))
}

/// Replaces the folder `dir` with one holding `files` (name, bytes): written into `<dir>.tmp`,
/// every file synced, the folder synced, then renamed into place and the parent synced. An
/// existing `dir` is moved aside first and removed only after the new one is in place, so a
/// crash leaves the old folder, the new one, or the old one under `<dir>.old`; a failed write
/// removes its `<dir>.tmp`. Cost: the writes plus one fsync per file and three for folders.
pub fn write_dir(dir: &Path, files: &[(&str, &[u8])]) -> Result<(), WriteError> {
    let tmp = with_suffix(dir, ".tmp");
    let old = with_suffix(dir, ".old");
    for stale in [&tmp, &old] {
        if stale.exists() {
            std::fs::remove_dir_all(stale).map_err(at(stale))?;
        }
    }
    let written = std::fs::create_dir_all(&tmp)
        .map_err(at(&tmp))
        .and_then(|()| {
            for (name, bytes) in files {
                write_synced(&tmp.join(name), bytes)?;
            }
            sync_dir(&tmp)
        });
    if let Err(e) = written {
        // A full disk or a failing device: what was written goes, so the space is free again.
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    let replacing = dir.exists();
    if replacing {
        std::fs::rename(dir, &old).map_err(at(dir))?;
    }
    std::fs::rename(&tmp, dir).map_err(at(dir))?;
    sync_dir(dir.parent().unwrap_or(Path::new(".")))?;
    if replacing {
        std::fs::remove_dir_all(&old).map_err(at(&old))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("buoy-durable-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("scratch");
        d
    }

    #[test]
    fn a_file_is_replaced_whole_and_no_temporary_is_left() {
        let d = scratch("file");
        let p = d.join("a.bin");
        write_file(&p, b"first").expect("write");
        write_file(&p, b"second").expect("rewrite");
        assert_eq!(std::fs::read(&p).expect("read"), b"second");
        let names: Vec<_> = std::fs::read_dir(&d).expect("ls").flatten().collect();
        assert_eq!(names.len(), 1);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_streamed_write_that_fails_leaves_the_old_file_and_no_temporary() {
        let d = scratch("stream");
        let p = d.join("a.bin");
        write_file_with(&p, |f| f.write_all(b"first")).expect("write");
        let e = write_file_with(&p, |f| {
            f.write_all(b"half")?;
            Err(std::io::Error::other("the writer gave up"))
        })
        .expect_err("refused");
        assert!(e.path.ends_with("a.bin.tmp"), "{}", e.path.display());
        assert_eq!(std::fs::read(&p).expect("read"), b"first");
        assert_eq!(std::fs::read_dir(&d).expect("ls").count(), 1);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_folder_is_replaced_whole() {
        let d = scratch("dir");
        let ck = d.join("update-1");
        write_dir(&ck, &[("a", b"1"), ("b", b"2")]).expect("write");
        write_dir(&ck, &[("a", b"3")]).expect("rewrite");
        assert_eq!(std::fs::read(ck.join("a")).expect("a"), b"3");
        assert!(!ck.join("b").exists(), "nothing of the old folder stays");
        assert!(!d.join("update-1.tmp").exists() && !d.join("update-1.old").exists());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_failed_write_names_its_path() {
        let e = write_file(Path::new("/nonexistent-dir/x"), b"x").expect_err("no folder");
        assert!(e.to_string().contains("/nonexistent-dir/x"), "{e}");
    }
}
