//! The one error type of the simulator crate.

/// Everything the simulator can refuse.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum SimError {
    /// A config field holds a value the physics cannot run with.
    #[error(transparent)]
    InvalidSetting(#[from] buoy_base::InvalidSetting),
    /// The config text is not valid TOML for `EnvConfig`, or could not be read.
    #[error("cannot read config: {0}")]
    ConfigParse(String),
    /// An index outside the discrete set.
    #[error("action must be in 0..{num_actions}, got {action}")]
    InvalidAction {
        /// The rejected action.
        action: u32,
        /// The set's size.
        num_actions: u32,
    },
    /// A continuous action with a NaN or infinite value.
    #[error("a continuous action must be finite, got {command:?}")]
    NonFiniteAction {
        /// The rejected command.
        command: [f64; 2],
    },
    /// An action of the other action space.
    #[error("the environment takes {expected} actions, got a {got} one")]
    WrongActionSpace {
        /// The environment's action space (`discrete` or `continuous`).
        expected: &'static str,
        /// The action's.
        got: &'static str,
    },
    /// A scripted controller that cannot act in the environment's action space.
    #[error("controller `{controller}` cannot act in the config's action space, {space}")]
    ControllerSpace {
        /// The controller.
        controller: &'static str,
        /// The environment's action space.
        space: &'static str,
    },
    /// `step` after the episode was truncated, without a `reset` in between.
    #[error("episode is over after {horizon} steps; call reset()")]
    EpisodeOver {
        /// The configured horizon.
        horizon: u32,
    },
    /// A batch of actions whose length is not the number of environments.
    #[error("expected {expected} actions (one per environment), got {got}")]
    WrongBatch {
        /// Number of environments.
        expected: usize,
        /// Number of actions given.
        got: usize,
    },
    /// An unknown environment mode name.
    #[error("unknown environment `{0}` (expected env1, env2, path1 or path2)")]
    UnknownMode(String),
    /// A thread pool could not be built.
    #[error("cannot build a thread pool: {0}")]
    ThreadPool(String),
}
