//! `buoy-winch`: the winch half of the collaborative control system. A trained buoy policy's
//! greedy rollouts are recorded ([`collect`]), distilled into the lightweight winch
//! transformer that predicts the next cable lengths ([`distill`], with the model in
//! [`model`] and its training step and scores in [`train`]), and the two run together on
//! the test paths ([`collab`]), where the winch controllers of [`closed_loop`] pay out the
//! surface cable.
//!
//! Entry points: [`collect::collect`], [`distill::distill`], [`collab::run`].

pub mod bench;
pub mod closed_loop;
pub mod collab;
pub mod collect;
pub mod config;
pub mod distill;
pub mod model;
pub mod train;

use std::path::{Path, PathBuf};

pub use config::DistillConfig;
pub use distill::{DistillReport, Progress, distill};
pub use model::WinchModel;
pub use train::{Batch, Scores, WinchTrainer, score};

/// What is wrong with a winch weights file.
#[derive(Debug, thiserror::Error)]
pub enum BadWeights {
    /// The file is not `buoy-winch-v1` weights.
    #[error("not buoy-winch-v1 weights")]
    NotWinchWeights,
    /// A tensor or metadata entry is missing.
    #[error("{0} is missing")]
    Missing(String),
    /// The window length does not fit the network.
    #[error("tau {tau} outside 1..={max}")]
    Tau {
        /// Stored τ.
        tau: usize,
        /// The network's longest context.
        max: usize,
    },
    /// Standardisation statistics of the wrong size.
    #[error("statistics of the wrong size")]
    StatisticsSize,
    /// A tensor with NaN or infinite values.
    #[error("{0} holds non-finite values")]
    NonFinite(String),
}

/// Everything the winch crate can fail with.
#[derive(Debug, thiserror::Error)]
pub enum WinchError {
    /// A setting out of range.
    #[error(transparent)]
    InvalidSetting(#[from] buoy_base::InvalidSetting),
    /// A weights file that cannot be used.
    #[error("winch weights: {0}")]
    BadWeights(BadWeights),
    /// The network refused its input or settings.
    #[error(transparent)]
    Model(#[from] buoy_model::ModelError),
    /// A tensor operation failed.
    #[error("tensor operation")]
    Tensor(#[from] candle_core::Error),
    /// Metadata that does not (de)serialise.
    #[error("metadata")]
    Json(#[from] serde_json::Error),
    /// A dataset that cannot be read, written or used.
    #[error(transparent)]
    Dataset(#[from] buoy_dataset::DatasetError),
    /// Rollouts that contradict themselves.
    #[error(transparent)]
    Inconsistent(#[from] buoy_dataset::Inconsistent),
    /// The environment refused a step.
    #[error(transparent)]
    Sim(#[from] buoy_sim::SimError),
    /// A figure could not be drawn.
    #[error(transparent)]
    Plot(#[from] buoy_plot::PlotError),
    /// Targets and predictions of different sizes.
    #[error("{targets} targets for {predictions} predictions")]
    Shape {
        /// Target values.
        targets: usize,
        /// Predicted values.
        predictions: usize,
    },
    /// The training loss stopped being finite.
    #[error("training loss became {loss} at step {step}")]
    Diverged {
        /// Optimiser step.
        step: u64,
        /// The loss.
        loss: f64,
    },
    /// A dataset folder with no training files.
    #[error("{}: no env1.safetensors or env2.safetensors (run `buoy collect` first)", dir.display())]
    NoTrainingFiles {
        /// The folder.
        dir: PathBuf,
    },
    /// No training transitions in the dataset.
    #[error("the dataset has no training transitions")]
    NoTrainingData,
    /// A prediction asked for with no history.
    #[error("empty history")]
    EmptyHistory,
    /// A winch model file that cannot be read or used.
    #[error("winch model {}", path.display())]
    ModelFile {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: Box<WinchError>,
    },
    /// A file or folder that cannot be read or written.
    #[error("{}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}

impl From<buoy_base::durable::WriteError> for WinchError {
    fn from(e: buoy_base::durable::WriteError) -> Self {
        Self::Io {
            path: e.path,
            source: e.source,
        }
    }
}

impl WinchError {
    /// Whether the user's input caused it (settings, files), not a runtime failure.
    pub fn is_usage(&self) -> bool {
        matches!(
            self,
            Self::InvalidSetting(_)
                | Self::BadWeights(_)
                | Self::Dataset(_)
                | Self::Inconsistent(_)
                | Self::NoTrainingData
                | Self::NoTrainingFiles { .. }
                | Self::ModelFile { .. }
        )
    }
}

pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> WinchError + '_ {
    move |source| WinchError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Loads the winch model in `dir` (a `buoy distill` folder) or the file `dir` names; returns
/// it with the file it came from.
pub fn load_model(dir: &Path) -> Result<(WinchModel, PathBuf), WinchError> {
    let file = if dir.is_dir() {
        dir.join("model.safetensors")
    } else {
        dir.to_path_buf()
    };
    let model = std::fs::read(&file)
        .map_err(io(&file))
        .and_then(|bytes| WinchModel::from_bytes(&bytes))
        .map_err(|e| WinchError::ModelFile {
            path: file.clone(),
            source: Box::new(e),
        })?;
    Ok((model, file))
}
