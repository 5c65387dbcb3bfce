//! Where log lines go: stderr at the job's level (`RUST_LOG` overrides it), and, once a job
//! names its run folder, every info line there too (`buoy train`'s `train.log`), so a run keeps
//! its whole log whatever the terminal showed.

use std::fs::File;
use std::io::Write;
use std::path::Path;
use std::sync::Mutex;

use tracing_subscriber::EnvFilter;
use tracing_subscriber::filter::LevelFilter;
use tracing_subscriber::fmt::MakeWriter;
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{Layer, fmt};

/// The run folder's log file, once a job has opened it; lines before that are not kept.
static RUN_LOG: Mutex<Option<File>> = Mutex::new(None);

/// Writes into [`RUN_LOG`] when it is open, else nowhere.
struct RunLog;

impl Write for RunLog {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match RUN_LOG.lock() {
            Ok(mut f) => match f.as_mut() {
                Some(f) => f.write(buf),
                None => Ok(buf.len()),
            },
            Err(_) => Ok(buf.len()),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match RUN_LOG.lock() {
            Ok(mut f) => f.as_mut().map_or(Ok(()), File::flush),
            Err(_) => Ok(()),
        }
    }
}

impl<'a> MakeWriter<'a> for RunLog {
    type Writer = RunLog;
    fn make_writer(&'a self) -> Self::Writer {
        RunLog
    }
}

/// Starts logging: stderr at `RUST_LOG`, else `default`; the run log at info (or `RUST_LOG`'s
/// level where that asks for more).
pub fn init(default: &str) {
    let stderr_filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default));
    let file_filter = EnvFilter::try_from_default_env()
        .ok()
        .filter(|f| f.max_level_hint().is_some_and(|l| l > LevelFilter::INFO))
        .unwrap_or_else(|| EnvFilter::new("info"));
    // Colour only on a terminal: logs redirected to files (the experiment's and the local
    // cluster's per-process logs, CI) stay plain text.
    let stderr = fmt::layer()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_filter(stderr_filter);
    let file = fmt::layer()
        .with_writer(RunLog)
        .with_ansi(false)
        .with_filter(file_filter);
    let _ = tracing_subscriber::registry()
        .with(stderr)
        .with(file)
        .try_init();
}

/// Sends the log to `path` from now on (appending: a resumed run adds to its log).
pub fn to_file(path: &Path) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)?;
    if let Ok(mut slot) = RUN_LOG.lock() {
        *slot = Some(f);
    }
    Ok(())
}
