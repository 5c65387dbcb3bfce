//! Why a role stopped, as it is written into a summary and read back: whether a run spent its
//! budget or was interrupted (and can resume) is this enum's variant, never a sentence
//! compared as text.

use serde::{Deserialize, Serialize};

/// Why a learner or an actor stopped.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StopReason {
    /// A signal or the job asked it to stop before its budget was spent (it checkpointed and
    /// can resume).
    Shutdown,
    /// The update budget was spent.
    MaxUpdates {
        /// The budget.
        limit: u64,
    },
    /// The environment-step budget was spent.
    MaxEnvSteps {
        /// The budget.
        limit: u64,
    },
    /// Both path errors reached the stop error (`learner.stop_error`).
    StopError {
        /// The stop error.
        error: f64,
    },
    /// The learner said training is over (an actor's reason).
    LearnerFinished,
    /// The actor's insert stream to the replay ended (an actor's reason).
    InsertStreamEnded,
}

impl StopReason {
    /// Whether the role stopped before its work was done (a run to resume).
    pub fn interrupted(&self) -> bool {
        matches!(self, Self::Shutdown | Self::InsertStreamEnded)
    }
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Shutdown => f.write_str("shutdown requested"),
            Self::MaxUpdates { limit } => write!(f, "max_updates {limit} reached"),
            Self::MaxEnvSteps { limit } => write!(f, "max_env_steps {limit} reached"),
            Self::StopError { error } => write!(f, "both path errors <= stop_error {error}"),
            Self::LearnerFinished => f.write_str("the learner finished"),
            Self::InsertStreamEnded => f.write_str("the insert stream ended"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reasons_round_trip_through_json_and_say_whether_the_work_was_done() {
        for r in [
            StopReason::Shutdown,
            StopReason::MaxUpdates { limit: 7 },
            StopReason::MaxEnvSteps { limit: 400_000 },
            StopReason::StopError { error: 0.05 },
            StopReason::LearnerFinished,
            StopReason::InsertStreamEnded,
        ] {
            let text = serde_json::to_string(&r).expect("json");
            assert_eq!(serde_json::from_str::<StopReason>(&text).expect("back"), r);
        }
        assert_eq!(
            serde_json::to_string(&StopReason::MaxEnvSteps { limit: 5 }).expect("json"),
            r#"{"kind":"max_env_steps","limit":5}"#
        );
        assert!(StopReason::Shutdown.interrupted());
        assert!(!StopReason::MaxEnvSteps { limit: 1 }.interrupted());
        assert_eq!(
            StopReason::MaxUpdates { limit: 3 }.to_string(),
            "max_updates 3 reached"
        );
    }
}
