//! `buoy-experiment`: the paper's section 5 and the robustness study as resumable pipelines. Every stage is a child
//! `buoy` process (`train`, `collect`, `distill`, `eval`), so the experiment runs exactly what
//! a user runs; a stage that finished is reused on a rerun and an interrupted training run
//! resumes from its checkpoint. Then the analysis reads the runs, drives the policies and the
//! scripted controllers, draws the figures and writes the report with the paper's claims.
//!
//! - [`paper`](mod@paper): `experiment paper`, the paper's section 5 (its plan, pipeline,
//!   analysis, claims and report);
//! - [`robustness`](mod@robustness): `experiment robustness`, the disturbances the paper leaves
//!   out;
//! - [`stages`]: running child processes, several at a time, with progress; both use it.

pub mod paper;
pub mod robustness;
pub mod stages;

use std::path::{Path, PathBuf};

pub use paper::{Budget, PaperOptions, paper};
pub use robustness::robustness;

/// Everything an experiment can fail with.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The output folder holds an experiment with other settings.
    #[error(
        "{} holds an experiment with other settings (budget {budget}, {seeds} seeds, {steps} steps); choose another --out or the same flags",
        out.display()
    )]
    OtherPlan {
        /// The folder.
        out: PathBuf,
        /// Its budget.
        budget: String,
        /// Its seeds.
        seeds: usize,
        /// Its steps per run.
        steps: u64,
    },
    /// SIGINT or SIGTERM stopped the pipeline (running stages checkpointed).
    #[error("interrupted; run the same command again to continue")]
    Interrupted,
    /// A stage's process failed or did not produce its result.
    #[error("{stage} exited with {status} ({last_line}); its log: {}", log.display())]
    StageFailed {
        /// The stage.
        stage: String,
        /// Its exit status.
        status: String,
        /// The last line of its log.
        last_line: String,
        /// The log.
        log: PathBuf,
    },
    /// A file or folder that cannot be read or written, or a process that cannot start.
    #[error("{}", path.display())]
    Io {
        /// The file, folder or program.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A JSON file that does not parse or lacks what the analysis needs.
    #[error("{}: {problem}", path.display())]
    BadFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// An evaluation that failed.
    #[error("evaluating {what}: {problem}")]
    Evaluation {
        /// The controller and the condition.
        what: String,
        /// What went wrong.
        problem: String,
    },
    /// The experiment's config.
    #[error(transparent)]
    Config(#[from] buoy_config::ConfigError),
    /// A policy that cannot be loaded.
    #[error(transparent)]
    Checkpoint(#[from] buoy_learner::checkpoint::CheckpointError),
    /// A run's metrics.csv.
    #[error(transparent)]
    Metrics(#[from] buoy_learner::metrics::MetricsCsvError),
    /// The winch stages' files or figures.
    #[error(transparent)]
    Winch(#[from] buoy_winch::WinchError),
    /// A figure.
    #[error(transparent)]
    Plot(#[from] buoy_plot::PlotError),
    /// The environment.
    #[error(transparent)]
    Sim(#[from] buoy_sim::SimError),
    /// Policy inference.
    #[error(transparent)]
    Model(#[from] buoy_model::ModelError),
    /// Results that do not serialise.
    #[error("results")]
    Json(#[from] serde_json::Error),
}

impl ExperimentError {
    /// Whether the user's input caused it (flags, folders, config), not a runtime failure.
    pub fn is_usage(&self) -> bool {
        matches!(self, Self::OtherPlan { .. } | Self::Config(_))
    }
}

pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ExperimentError + '_ {
    move |source| ExperimentError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes an experiment's `report.md` and `results.json` into `out`, all or nothing each, and
/// says how long the invocation took.
pub(crate) fn write_report(
    out: &Path,
    report: &str,
    results: &impl serde::Serialize,
    started: std::time::Instant,
) -> Result<(), ExperimentError> {
    write(&out.join("report.md"), report.as_bytes())?;
    write(
        &out.join("results.json"),
        &serde_json::to_vec_pretty(results)?,
    )?;
    eprintln!(
        "experiment finished in {}",
        stages::clock(started.elapsed().as_secs_f64())
    );
    Ok(())
}

/// Writes `text` to `path`, all or nothing.
pub(crate) fn write(path: &Path, text: &[u8]) -> Result<(), ExperimentError> {
    buoy_base::durable::write_file(path, text).map_err(|e| ExperimentError::Io {
        path: e.path,
        source: e.source,
    })
}
