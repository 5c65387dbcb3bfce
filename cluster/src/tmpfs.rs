//! A small disk that can be filled: a tmpfs in a private mount namespace held by one `sleep`
//! process (`unshare --mount`). The soak's learner runs inside that namespace (`nsenter`), so
//! its checkpoints land on the tmpfs, and the nemesis fills it with a ballast file to make the
//! disk full. The soak reads and writes it from outside through `/proc/<holder>/root`. The
//! mount lives only as long as its holder: killing the holder leaves nothing on the host, and
//! the holder ends by itself once the process that mounted it is gone (even killed with
//! SIGKILL), or after its bound.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// The ballast's name inside the mount.
const BALLAST: &str = ".buoy-soak-ballast";

/// A mounted tmpfs and the process that holds its namespace.
#[derive(Debug)]
pub struct Tmpfs {
    holder: Child,
    at: PathBuf,
    size_mib: u64,
}

impl Tmpfs {
    /// Mounts `size_mib` MiB of tmpfs at `at` (created if missing) in a new mount namespace,
    /// held at most `hold_for`. Errors say why this machine cannot (not root, no `unshare`).
    /// Cost: one process and the memory the tmpfs holds.
    pub fn mount(at: &Path, size_mib: u64, hold_for: Duration) -> Result<Self, String> {
        std::fs::create_dir_all(at).map_err(|e| format!("{}: {e}", at.display()))?;
        let at = at
            .canonicalize()
            .map_err(|e| format!("{}: {e}", at.display()))?;
        let script = holder_script(&at, size_mib, hold_for);
        let mut holder = Command::new("unshare")
            .args(["--mount", "--propagation", "private", "sh", "-c", &script])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("unshare (util-linux): {e}"))?;
        let mut line = String::new();
        if let Some(out) = holder.stdout.take() {
            let _ = BufReader::new(out).read_line(&mut line);
        }
        if line.trim() != "mounted" {
            let _ = holder.kill();
            let out = holder.wait_with_output().ok();
            let why = out
                .map(|o| String::from_utf8_lossy(&o.stderr).trim().to_string())
                .unwrap_or_default();
            return Err(format!(
                "a tmpfs in a mount namespace needs root (CAP_SYS_ADMIN): {why}"
            ));
        }
        Ok(Self {
            holder,
            at,
            size_mib,
        })
    }

    /// Where it is mounted, as the processes inside see it.
    pub fn at(&self) -> &Path {
        &self.at
    }

    /// Its size in MiB.
    pub fn size_mib(&self) -> u64 {
        self.size_mib
    }

    /// What runs a program inside the namespace: `nsenter --target <holder> --mount --`.
    /// `nsenter` executes the program in its own place (no fork), so its pid is the program's.
    pub fn prefix(&self) -> Vec<String> {
        [
            "nsenter",
            "--target",
            &self.holder.id().to_string(),
            "--mount",
            "--",
        ]
        .map(String::from)
        .to_vec()
    }

    /// The mount's contents as seen from outside the namespace.
    pub fn view(&self) -> PathBuf {
        let rel = self.at.strip_prefix("/").unwrap_or(&self.at);
        Path::new("/proc")
            .join(self.holder.id().to_string())
            .join("root")
            .join(rel)
    }

    /// Fills the disk with a ballast file until no space is left; the bytes it wrote. Cost:
    /// writes what is free, in 1 MiB chunks.
    pub fn fill(&self) -> std::io::Result<u64> {
        let mut f = std::fs::File::create(self.view().join(BALLAST))?;
        let chunk = vec![0u8; 1 << 20];
        let mut written = 0u64;
        // At most the disk's size, and a little more for what is freed meanwhile.
        for _ in 0..self.size_mib * 2 + 4 {
            match f.write(&chunk) {
                Ok(0) => break,
                Ok(n) => written += n as u64,
                Err(e) if e.raw_os_error() == Some(28) => break, // ENOSPC: full
                Err(e) => return Err(e),
            }
        }
        Ok(written)
    }

    /// Removes the ballast: the space is free again.
    pub fn heal(&self) -> std::io::Result<()> {
        match std::fs::remove_file(self.view().join(BALLAST)) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            r => r,
        }
    }
}

/// The holder's shell: mount, say `mounted`, then wait (a second at a time) while its parent
/// is the process that started it and the bound `hold_for` has not passed. A parent that dies
/// leaves the shell to init, so its parent pid (`/proc/$$/stat`'s fourth field) changes.
fn holder_script(at: &Path, size_mib: u64, hold_for: Duration) -> String {
    format!(
        "owner=$PPID; mount -t tmpfs -o size={size_mib}m buoy-soak '{}' && echo mounted && {{ \
         end=$(( $(date +%s) + {} )); \
         while [ \"$(cut -d' ' -f4 /proc/$$/stat)\" = \"$owner\" ] && [ \"$(date +%s)\" -lt \"$end\" ]; \
         do sleep 1; done; }}",
        at.display(),
        hold_for.as_secs().max(1)
    )
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = self.holder.kill();
        let _ = self.holder.wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_filled_tmpfs_refuses_writes_inside_its_namespace_and_takes_them_again_once_healed() {
        let dir = std::env::temp_dir().join(format!("buoy-tmpfs-{}", std::process::id()));
        let disk = match Tmpfs::mount(&dir.join("disk"), 2, Duration::from_secs(60)) {
            Ok(d) => d,
            Err(why) => {
                eprintln!("skipped: {why}");
                return;
            }
        };
        // Outside the namespace the folder stays empty; inside, the file is on the tmpfs.
        std::fs::write(disk.view().join("a"), b"x").expect("write through the view");
        assert!(!dir.join("disk").join("a").exists(), "the mount leaked out");
        let inside = |script: &str| {
            let p = disk.prefix();
            Command::new(&p[0])
                .args(&p[1..])
                .args(["sh", "-c", script])
                .output()
                .expect("nsenter")
        };
        let at = disk.at().display().to_string();
        assert!(inside(&format!("test -f '{at}/a'")).status.success());

        let wrote = disk.fill().expect("fill");
        assert!(wrote >= 1 << 20, "{wrote}");
        let full = inside(&format!("dd if=/dev/zero of='{at}/b' bs=4k count=4"));
        assert!(!full.status.success(), "a full disk took a write");
        assert!(
            String::from_utf8_lossy(&full.stderr).contains("No space left"),
            "{}",
            String::from_utf8_lossy(&full.stderr)
        );
        disk.heal().expect("heal");
        assert!(inside(&format!("echo more > '{at}/b'")).status.success());
        drop(disk);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_holder_ends_by_itself_once_the_process_that_mounted_it_is_gone() {
        let dir = std::env::temp_dir().join(format!("buoy-tmpfs-owner-{}", std::process::id()));
        let at = dir.join("disk");
        std::fs::create_dir_all(&at).expect("dir");
        let fifo = dir.join("mounted");
        // A launcher that mounts through the holder's own script, reads its `mounted` and
        // exits at once, as a soak killed with SIGKILL would.
        let launcher = "mkfifo \"$FIFO\" && { unshare --mount --propagation private sh -c \"$HOLDER\" > \"$FIFO\" 2>/dev/null & pid=$!; read line < \"$FIFO\"; echo \"$line $pid\"; }";
        let out = Command::new("sh")
            .args(["-c", launcher])
            .env("FIFO", &fifo)
            .env("HOLDER", holder_script(&at, 1, Duration::from_secs(120)))
            .output()
            .expect("sh");
        let said = String::from_utf8_lossy(&out.stdout).trim().to_string();
        let Some(pid) = said.strip_prefix("mounted ") else {
            eprintln!("skipped: this machine cannot mount a tmpfs in a namespace ({said:?})");
            let _ = std::fs::remove_dir_all(&dir);
            return;
        };
        let proc_dir = Path::new("/proc").join(pid);
        let start = std::time::Instant::now();
        while proc_dir.exists() && start.elapsed() < Duration::from_secs(30) {
            std::thread::sleep(Duration::from_millis(100));
        }
        assert!(
            !proc_dir.exists(),
            "the holder {pid} outlived its launcher by {:?}",
            start.elapsed()
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
