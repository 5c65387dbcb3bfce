//! `[actor]`: an actor's settings, what can end it, and what it reports when it stops.

use buoy_base::InvalidSetting;
use std::path::PathBuf;

use buoy_sim::Mode;
use buoy_sim::controllers::ControllerKind;
use serde::{Deserialize, Serialize};

/// `[actor]`: one actor's settings. Every field has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActorConfig {
    /// This actor's id (replay shard choice, seeds, logs).
    pub actor_id: u64,
    /// Environment copies stepped together.
    pub envs: usize,
    /// Threads stepping them (1 = the stepping thread alone).
    pub env_threads: usize,
    /// Training world: `env1`, `env2` or `turns`, or several joined by `+` (the actor's
    /// environments take them in turn).
    pub env: String,
    /// Base seed; environment i of actor k uses `VecEnv::env_seed(seed + k, i)`.
    pub seed: u64,
    /// Replay shards.
    pub replay: Vec<String>,
    /// The learner's policy service.
    pub learner: String,
    /// File holding the shared auth token (first line).
    pub auth_token_file: Option<PathBuf>,
    /// Transitions per inserted batch.
    pub insert_rows: usize,
    /// Inserted batches awaiting acknowledgement at most.
    pub max_in_flight: usize,
    /// Batches buffered between the stepping thread and the network at most.
    pub buffer_batches: usize,
    /// Milliseconds between episode reports to the learner.
    pub report_every_ms: u64,
    /// Greedy actions instead of sampled ones (evaluation mode; still streams transitions).
    pub greedy: bool,
    /// Demonstrations: a scripted controller (a `ControllerKind` name, e.g. `mpc17`) that acts
    /// in this actor's first `teacher_lanes` environments instead of the policy. Its
    /// transitions go to the replay like the others. None: every environment follows the
    /// policy.
    pub teacher: Option<String>,
    /// Environments the teacher acts in (1 ..= `envs`; 1 when unset with a teacher).
    pub teacher_lanes: Option<usize>,
    /// The teacher's planning horizon (none: its default).
    pub teacher_horizon: Option<usize>,
    /// Environment steps of this actor (all copies) after which the teacher's environments
    /// follow the policy too (none: the whole run).
    pub teacher_steps: Option<u64>,
    /// Stop after this many environment steps (all copies together): one process's cap
    /// (`buoy actor --max-env-steps`, `buoy train`'s share per actor), not a key of `[actor]`
    /// — the run's budget is the learner's `[learner] max_env_steps`.
    #[serde(skip)]
    pub max_env_steps: Option<u64>,
    /// The returns the adder writes: n-step, with the learner's discount. Not a key of
    /// `[actor]`: it comes from `[sac]` (`n_step`, `gamma`), so actor and learner agree.
    #[serde(skip)]
    pub returns: crate::adder::Returns,
    /// Lockstep with the learner (`buoy train --deterministic`): after every step the actor
    /// waits until its transitions are acknowledged, reports them, and acts next with the
    /// policy the learner publishes once the updates this schedule makes due are done. Not a
    /// key of `[actor]`: the embedded job sets it.
    #[serde(skip)]
    pub lockstep: Option<buoy_base::schedule::UpdateSchedule>,
}

impl Default for ActorConfig {
    fn default() -> Self {
        Self {
            actor_id: 0,
            envs: 16,
            env_threads: 1,
            env: "env2".into(),
            seed: 1,
            replay: vec!["http://127.0.0.1:50051".into()],
            learner: "http://127.0.0.1:50061".into(),
            auth_token_file: None,
            insert_rows: 64,
            max_in_flight: 2,
            buffer_batches: 2,
            report_every_ms: 1000,
            greedy: false,
            teacher: None,
            teacher_lanes: None,
            teacher_horizon: None,
            teacher_steps: None,
            max_env_steps: None,
            returns: crate::adder::Returns::default(),
            lockstep: None,
        }
    }
}

/// Errors that end an actor.
#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    /// In lockstep, the learner published a policy of other updates than were due.
    #[error("lockstep broken: {due} updates were due, the learner published the policy of {got}")]
    Lockstep {
        /// Updates due.
        due: u64,
        /// Updates of the policy published.
        got: u64,
    },
    /// Bad settings.
    #[error(transparent)]
    InvalidSetting(#[from] InvalidSetting),
    /// Unusable network settings (token, TLS files, URLs).
    #[error(transparent)]
    Net(#[from] buoy_net::NetError),
    /// The replay client could not be set up.
    #[error(transparent)]
    ReplayClient(#[from] buoy_replay_client::ReplayClientError),
    /// The environment refused something.
    #[error("environment")]
    Sim(#[from] buoy_sim::SimError),
    /// The replay refused our data for good.
    #[error("replay: {0}")]
    Replay(String),
    /// Inference failed.
    #[error("policy inference")]
    Inference(#[source] buoy_model::ModelError),
    /// The learner's policy does not fit this environment.
    #[error("the learner's policy takes {policy} inputs, this environment gives {env}")]
    PolicyInput {
        /// The policy's input size.
        policy: usize,
        /// The environment's policy input size.
        env: usize,
    },
    /// The stepping thread panicked or was cancelled.
    #[error("stepping thread")]
    SteppingThread(#[source] tokio::task::JoinError),
}

impl ActorError {
    /// Whether the user's settings caused it.
    pub fn is_usage(&self) -> bool {
        match self {
            Self::InvalidSetting(_) => true,
            Self::Net(n) => n.is_settings(),
            Self::ReplayClient(e) => matches!(
                e,
                buoy_replay_client::ReplayClientError::Settings(_)
                    | buoy_replay_client::ReplayClientError::NoEndpoints
            ),
            _ => false,
        }
    }
}

impl ActorConfig {
    /// The training worlds named by `env`: one name, or several joined by `+` (e.g.
    /// `env2+turns`), environment i stepping world i mod k.
    pub fn worlds(&self) -> Result<Vec<Mode>, InvalidSetting> {
        self.env
            .split('+')
            .map(|name| {
                Mode::TRAINING
                    .into_iter()
                    .find(|m| m.name() == name)
                    .ok_or_else(|| {
                        InvalidSetting::new(
                            "actor.env",
                            format!(
                                "must be env1, env2 or turns, or several joined by '+', got {:?}",
                                self.env
                            ),
                        )
                    })
            })
            .collect()
    }

    /// The teacher, if any: its controller, horizon (none: its default), environments and
    /// steps (see [`ActorConfig::teacher`]).
    pub fn teacher(&self) -> Result<Option<Teacher>, InvalidSetting> {
        let Some(name) = &self.teacher else {
            return Ok(None);
        };
        let kind = name.parse::<ControllerKind>().map_err(|e| {
            InvalidSetting::new("actor.teacher", format!("must be a controller: {e}"))
        })?;
        let lanes = self.teacher_lanes.unwrap_or(1);
        if !(1..=self.envs).contains(&lanes) {
            return InvalidSetting::err(
                "actor.teacher_lanes",
                format!("must be in 1..={} (actor.envs), got {lanes}", self.envs),
            );
        }
        if self.teacher_horizon == Some(0) && kind.plans() {
            return InvalidSetting::err("actor.teacher_horizon", "must be at least 1");
        }
        Ok(Some(Teacher {
            kind,
            horizon: self.teacher_horizon,
            lanes,
            steps: self.teacher_steps,
        }))
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        self.worlds()?;
        self.teacher()?;
        if self.envs == 0 || self.env_threads == 0 {
            return InvalidSetting::err("actor.envs", "and actor.env_threads must be at least 1");
        }
        if self.insert_rows == 0 || self.max_in_flight == 0 || self.buffer_batches == 0 {
            return InvalidSetting::err(
                "actor.insert_rows",
                "max_in_flight and buffer_batches must be at least 1",
            );
        }
        if self.report_every_ms == 0 {
            return InvalidSetting::err("actor.report_every_ms", "must be at least 1");
        }
        if self.replay.is_empty() {
            return InvalidSetting::err("actor.replay", "needs at least one endpoint");
        }
        if !(1..=buoy_proto::MAX_RETURN_STEPS).contains(&self.returns.n) {
            return InvalidSetting::err(
                "sac.n_step",
                format!(
                    "must be in 1..={}, got {}",
                    buoy_proto::MAX_RETURN_STEPS,
                    self.returns.n
                ),
            );
        }
        Ok(())
    }
}

/// A scripted controller acting in some of an actor's environments ([`ActorConfig::teacher`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Teacher {
    /// Which controller.
    pub kind: ControllerKind,
    /// Its horizon (none: its default).
    pub horizon: Option<usize>,
    /// The environments it acts in: the actor's first `lanes`.
    pub lanes: usize,
    /// The actor's environment steps after which it stops (none: never).
    pub steps: Option<u64>,
}

/// What an actor did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActorSummary {
    /// Environment steps taken (all copies).
    pub env_steps: u64,
    /// Transitions acknowledged by the replay.
    pub inserted: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Policy versions adopted.
    pub policy_updates: u64,
    /// Newest policy version used.
    pub policy_version: u64,
    /// Failed RPCs (inserts, policy watches, episode reports), each retried.
    pub rpc_errors: u64,
    /// Why it stopped.
    pub stop_reason: buoy_base::StopReason,
}
