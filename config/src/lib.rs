//! `buoy-config`: the system's one TOML config file, one section per component, every field
//! defaulted ([`Config`]; the presets are [`Preset`]).
//!
//! Layers, later ones winning: the preset (`--preset`), the config file (`--config`, or the
//! `BUOY_CONFIG` environment variable), and flags. The file is merged key by key over the preset, so a
//! file that sets only `[sac] lr` keeps the preset's other choices.

use std::path::{Path, PathBuf};

use buoy_actor::ActorConfig;
use buoy_base::InvalidSetting;
use buoy_learner::{LearnerConfig, SacConfig};
use buoy_replay::ReplayServerConfig;
use buoy_sim::EnvConfig;
use serde::{Deserialize, Serialize};

mod summary;

pub use summary::{ActorLine, PolicyFigures, SummaryError, TrainSummary};

/// A config that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("cannot read config {}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The text is not valid TOML for the config (syntax, unknown keys, wrong types).
    #[error("config {origin}: {message}")]
    Parse {
        /// Where the text came from (a file, a run's `config.toml`).
        origin: String,
        /// The parser's message.
        message: String,
    },
    /// A folder that is not a training run's (no `config.toml` and `checkpoints/`).
    #[error("{}: not a run folder (needs config.toml and checkpoints/)", dir.display())]
    NotARun {
        /// The folder.
        dir: PathBuf,
    },
    /// A run's `summary.json` that cannot be read.
    #[error(transparent)]
    Summary(Box<SummaryError>),
    /// A value out of range.
    #[error("[{section}] {setting}")]
    Invalid {
        /// The section (`env`, `sac`, …).
        section: &'static str,
        /// The setting and what is wrong with it.
        setting: InvalidSetting,
    },
}

/// `[train]`: the embedded `buoy train` job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Actors started inside the process.
    pub actors: usize,
    /// Environment copies per actor.
    pub envs_per_actor: usize,
    /// SAC updates per environment step (sets the replay's samples-per-insert to
    /// `updates_per_step × batch_size`).
    pub updates_per_step: f64,
    /// Random-action transitions collected before learning starts (the replay's `min_size`).
    pub learning_starts: u64,
    /// How far actors may run ahead of the update ratio, in transitions.
    pub ratio_slack: u64,
    /// Lockstep (`buoy train --deterministic`): one actor, each update sampled at the
    /// environment-step count `updates_per_step` makes it due and not by the rate limiter's
    /// timing, every update published and acted on at a fixed step, so that a seed fixes every
    /// figure of the run (wall-clock times aside).
    pub deterministic: bool,
    /// Folder that run folders are created in.
    pub runs_dir: PathBuf,
    /// The run's seed: the actors' environments and exploration, and (`buoy train` sets them
    /// from it) the networks' initial weights and the update's draws (`sac.seed`) and the
    /// replay's sampler (`replay.seed`).
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            actors: 2,
            envs_per_actor: 8,
            updates_per_step: 0.0625,
            learning_starts: 2000,
            ratio_slack: 4096,
            deterministic: false,
            runs_dir: PathBuf::from("runs"),
            seed: 1,
        }
    }
}

impl TrainConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        let bad = |key, problem| Err(InvalidSetting::new(key, problem));
        if self.actors == 0 || self.actors > 64 {
            return bad("train.actors", "must be in 1..=64");
        }
        if self.envs_per_actor == 0 {
            return bad("train.envs_per_actor", "must be at least 1");
        }
        if !(self.updates_per_step > 0.0 && self.updates_per_step.is_finite()) {
            return bad("train.updates_per_step", "must be positive");
        }
        if self.ratio_slack == 0 {
            return bad("train.ratio_slack", "must be at least 1");
        }
        if self.deterministic && self.actors != 1 {
            return bad(
                "train.deterministic",
                "runs one actor: set train.actors = 1",
            );
        }
        Ok(())
    }

    /// When updates fall due (what a deterministic run's actor and learner keep to).
    pub fn schedule(&self) -> buoy_base::schedule::UpdateSchedule {
        buoy_base::schedule::UpdateSchedule {
            learning_starts: self.learning_starts,
            updates_per_step: self.updates_per_step,
        }
    }
}

/// `buoy train`'s budget when neither the config (`[learner] max_env_steps`, the run's one
/// budget key) nor `--steps` sets one: environment steps of all actors together.
pub const TRAIN_BUDGET: u64 = 400_000;

/// The whole config file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// The environment (`docs/environment.md`).
    pub env: EnvConfig,
    /// The replay server.
    pub replay: ReplayServerConfig,
    /// Discrete SAC.
    pub sac: SacConfig,
    /// The learner process.
    pub learner: LearnerConfig,
    /// An actor process.
    pub actor: ActorConfig,
    /// The embedded training job.
    pub train: TrainConfig,
    /// Distilling the winch transformer.
    pub distill: buoy_winch::DistillConfig,
}

/// Named starting points for the config.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// The paper's reward (uncapped streak bonus, μ = 1) and hyperparameters (γ 0.99,
    /// lr 1e-4, batch 64).
    Paper,
    /// Discrete SAC's best (docs/experiments/action-sets/report.md): `fine` with the streak
    /// bonus tapered by distance (`env.bonus_taper = 1`), so that tracking closer than the hit
    /// radius pays; below the five-action MPC on both paths.
    Default,
    /// The paper's five actions with the policy study's configuration
    /// (docs/experiments/policy-study/report.md): lr 1e-3, target entropy 0.2·log 5, the streak
    /// bonus capped at 10, the robot relative to the buoy in the policy input (the default
    /// before the finer sets).
    Five,
    /// `five` with continuous actions (a command on the unit disc) and continuous SAC
    /// (docs/experiments/continuous/report.md).
    Continuous,
    /// `continuous` with the streak bonus tapered by distance (`env.bonus_taper = 1`): the
    /// best learned controller over the disc (docs/experiments/precision/report.md).
    #[serde(rename = "continuous-taper")]
    ContinuousTaper,
    /// `five` over a finer discrete set, stay and eight headings at half and full push
    /// (`discrete17`), with the continuous study's γ 0.95 and Polyak-averaged policy
    /// (docs/experiments/action-sets/report.md).
    Fine,
    /// `default` over thirty-three actions (stay and sixteen headings at half and full push),
    /// its actor also cloned towards the planner over the same actions (`mpc33` at horizon 2,
    /// λ = 10) and its learning rate falling to 1e-4 over the run: the best learned discrete
    /// controller, below the MPC over seventeen actions (docs/experiments/precision/report.md).
    Taught,
}

impl Preset {
    /// The preset's name, as flags and run folders spell it.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::Default => "default",
            Preset::Five => "five",
            Preset::Continuous => "continuous",
            Preset::ContinuousTaper => "continuous-taper",
            Preset::Fine => "fine",
            Preset::Taught => "taught",
        }
    }

    /// The config this preset starts from.
    pub fn config(self) -> Config {
        let mut c = Config::default();
        match self {
            Preset::Paper => {
                c.sac.lr = 1e-4;
                c.sac.batch_size = 64;
                c.sac.gamma = 0.99;
            }
            Preset::Default
            | Preset::Five
            | Preset::Continuous
            | Preset::ContinuousTaper
            | Preset::Fine
            | Preset::Taught => {
                c.sac.lr = 1e-3;
                c.sac.adam_eps = 1e-4;
                c.sac.batch_size = 64;
                // 0.2·log 5 rather than 0.5·log 5: the policy study's one clear win
                // (docs/experiments/policy-study/report.md).
                c.sac.target_entropy_ratio = 0.2;
                // The robot relative to the buoy in the policy input: the same plateau in half
                // the updates to target (docs/experiments/policy-study/report.md).
                c.env.policy_input.relative = true;
                c.env.bonus_cap = Some(10);
                c.learner.eval_every = 500;
                match self {
                    Preset::Continuous => with_continuous_actions(&mut c),
                    Preset::ContinuousTaper => {
                        with_continuous_actions(&mut c);
                        c.env.bonus_taper = 1.0;
                    }
                    Preset::Fine | Preset::Default | Preset::Taught => {
                        c.env.action_space =
                            buoy_sim::ActionSpace::Discrete(&buoy_sim::action::GRID17);
                        c.sac.gamma = 0.95;
                        c.sac.policy_average = Some(0.01);
                        if self != Preset::Fine {
                            // The reward's one change: the bonus pays for closeness below the
                            // hit radius (the metric is the paper's).
                            c.env.bonus_taper = 1.0;
                        }
                        if self == Preset::Taught {
                            c.env.action_space =
                                buoy_sim::ActionSpace::Discrete(&buoy_sim::action::GRID33);
                            c.sac.bc_teacher = Some("mpc33".into());
                            c.sac.bc_weight = 10.0;
                            c.sac.bc_horizon = Some(2);
                            c.sac.lr_end = Some(1e-4);
                        }
                    }
                    _ => {}
                }
            }
        }
        c
    }
}

/// What the `continuous` preset changes over `default`, for any config: continuous actions and
/// the continuous study's picks (docs/experiments/continuous/report.md) — a shorter horizon and
/// the evaluated policy a Polyak average of the trained one, the only changes better on both
/// paths over three seeds.
pub fn with_continuous_actions(c: &mut Config) {
    c.env.action_space = buoy_sim::ActionSpace::Continuous;
    c.sac.gamma = 0.95;
    c.sac.policy_average = Some(0.01);
}

/// Rewrites the keys of older config files (run folders' `config.toml` among them) to today's,
/// and says whether it changed any: `[train] env_steps`, the budget before it became one key,
/// is `[learner] max_env_steps` (and wins over it, as it did). `[actor] max_env_steps` is
/// refused with where the budget is now.
fn upgrade(top: &mut toml::Table) -> Result<bool, String> {
    let actor_cap = top
        .get("actor")
        .and_then(toml::Value::as_table)
        .is_some_and(|a| a.contains_key("max_env_steps"));
    if actor_cap {
        return Err(
            "[actor] max_env_steps is not a key: the run's budget is [learner] \
                    max_env_steps, and `buoy actor --max-env-steps` caps one actor process"
                .into(),
        );
    }
    let Some(steps) = top
        .get_mut("train")
        .and_then(toml::Value::as_table_mut)
        .and_then(|t| t.remove("env_steps"))
    else {
        return Ok(false);
    };
    let learner = top
        .entry("learner")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    match learner.as_table_mut() {
        Some(l) => {
            l.insert("max_env_steps".into(), steps);
            Ok(true)
        }
        None => Err("[learner] must be a table".into()),
    }
}

/// Overlays `top` on `base`, table by table.
fn merge(base: &mut toml::Value, top: toml::Value) {
    match (base, top) {
        (toml::Value::Table(b), toml::Value::Table(t)) => {
            for (k, v) in t {
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

impl Config {
    /// The replay's rate limiter that holds training to `[train] updates_per_step`, derived
    /// from `[train]` and `[sac]` (the one place it is: `buoy train` sets it, and the
    /// deployment's `deploy/config/buoy.toml` writes it out, checked by a test): learning
    /// starts after `max(learning_starts, batch)` transitions; `updates_per_step × batch`
    /// samples per inserted transition; a slack of `ratio_slack` inserted transitions' worth.
    /// In a deterministic run the learner's lockstep holds the ratio and the limiter only keeps
    /// the first batch back.
    pub fn train_rate_limiter(&self) -> buoy_replay::RateLimiterConfig {
        let spi = self.train.updates_per_step * self.sac.batch_size as f64;
        buoy_replay::RateLimiterConfig {
            min_size: self.train.learning_starts.max(self.sac.batch_size as u64),
            samples_per_insert: (!self.train.deterministic).then_some(spi),
            error_buffer: (spi * self.train.ratio_slack as f64).max(spi.max(1.0)),
        }
    }

    /// `[actor]` with the returns its adder writes taken from `[sac]` (`n_step`, `gamma`),
    /// so that every actor writes what the learner bootstraps.
    pub fn actor_settings(&self) -> ActorConfig {
        ActorConfig {
            returns: buoy_actor::Returns {
                n: self.sac.n_step,
                gamma: self.sac.gamma,
            },
            ..self.actor.clone()
        }
    }

    /// `[learner]` with its evaluation scoring the training world's own family: seeded
    /// episodes of the turning world when the actors train in it.
    pub fn learner_settings(&self) -> LearnerConfig {
        let mut l = self.learner.clone();
        let turns = buoy_sim::Mode::Turns.name();
        l.eval.turns |= self.actor.env.split('+').any(|w| w == turns);
        l
    }

    /// Loads `path` merged over `base` and validates the result.
    pub fn load_over(base: Self, path: Option<&Path>) -> Result<Self, ConfigError> {
        let Some(path) = path else {
            base.validate()?;
            return Ok(base);
        };
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let cfg = Self::from_toml_over(base, &text, &path.display().to_string())?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The config the run in `dir` was trained with (its `config.toml`), with the file
    /// `overrides` merged over it key by key when given; not validated (flags may follow).
    pub fn of_run(dir: &Path, overrides: Option<&Path>) -> Result<Self, ConfigError> {
        let file = dir.join("config.toml");
        if !file.is_file() || !dir.join("checkpoints").is_dir() {
            return Err(ConfigError::NotARun {
                dir: dir.to_path_buf(),
            });
        }
        let read = |path: &Path| {
            std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
                path: path.to_path_buf(),
                source,
            })
        };
        let cfg =
            Self::from_toml_over(Self::default(), &read(&file)?, &file.display().to_string())?;
        match overrides {
            Some(p) => Self::from_toml_over(cfg, &read(p)?, &p.display().to_string()),
            None => Ok(cfg),
        }
    }

    /// Parses `text` (from `origin`, for messages) merged over `base`, without validation.
    /// Older files' keys are read as today's ([`upgrade`]).
    pub fn from_toml_over(base: Self, text: &str, origin: &str) -> Result<Self, ConfigError> {
        let parse = |message: String| ConfigError::Parse {
            origin: origin.to_string(),
            message,
        };
        let mut top: toml::Table = toml::from_str(text).map_err(|e| parse(e.to_string()))?;
        let upgraded = upgrade(&mut top).map_err(parse)?;
        // The text alone must already be a config (every field has a default): an unknown key
        // or a wrong type is reported here with toml's line, column and snippet, which the
        // merged value below no longer knows (an upgraded file's, which no longer matches its
        // text, without them).
        if upgraded {
            toml::Value::Table(top.clone())
                .try_into::<Self>()
                .map_err(|e| parse(e.to_string()))?;
        } else {
            toml::from_str::<Self>(text).map_err(|e| parse(e.to_string()))?;
        }
        let mut merged = toml::Value::try_from(&base).map_err(|e| parse(e.to_string()))?;
        merge(&mut merged, toml::Value::Table(top));
        merged
            .try_into()
            .map_err(|e: toml::de::Error| parse(e.to_string()))
    }

    /// `env` with the `[env]` table of `text` (from `origin`) merged over it key by key and
    /// validated: how a saved policy is evaluated under other conditions (a current, noise,
    /// delay). Any other section, or a change to what the policy's inputs are (their past,
    /// the streak, the heading feature), is refused.
    pub fn env_over(env: &EnvConfig, text: &str, origin: &str) -> Result<EnvConfig, ConfigError> {
        let invalid = |setting: InvalidSetting| ConfigError::Invalid {
            section: "env",
            setting,
        };
        let top: toml::Table = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        if let Some(other) = top.keys().find(|k| *k != "env") {
            return Err(ConfigError::Parse {
                origin: origin.to_string(),
                message: format!("[{other}]: only [env] applies when evaluating a saved policy"),
            });
        }
        let base = Config {
            env: env.clone(),
            ..Config::default()
        };
        let merged = Self::from_toml_over(base, text, origin)?.env;
        merged.validate().map_err(invalid)?;
        if !merged.same_policy_input(env) {
            return Err(invalid(InvalidSetting::new(
                "policy_input",
                "obs_include_streak, heading and heading_eps are the policy's own and cannot \
                 change",
            )));
        }
        Ok(merged)
    }

    /// The config as TOML (what a run folder's `config.toml` holds).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// Checks every section.
    pub fn validate(&self) -> Result<(), ConfigError> {
        fn check(section: &'static str, r: Result<(), InvalidSetting>) -> Result<(), ConfigError> {
            r.map_err(|setting| ConfigError::Invalid { section, setting })
        }
        check("env", self.env.validate())?;
        check("replay", self.replay.validate())?;
        check(
            "replay",
            self.replay
                .table_config(
                    self.env.policy_obs_dim(),
                    buoy_proto::ActionSpec::from(self.env.action_space),
                )
                .validate(),
        )?;
        check("sac", self.sac.validate())?;
        check("learner", self.learner.validate())?;
        check("actor", self.actor.validate())?;
        if let Ok(Some(t)) = self.actor.teacher()
            && !t.kind.supports(self.env.action_space)
        {
            return Err(ConfigError::Invalid {
                section: "actor",
                setting: InvalidSetting::new(
                    "actor.teacher",
                    format!(
                        "{} cannot act in env.action_space {}",
                        t.kind,
                        self.env.action_space.name()
                    ),
                ),
            });
        }
        if let Some(name) = &self.sac.bc_teacher
            && let Ok(kind) = name.parse::<buoy_sim::controllers::ControllerKind>()
            && (self.env.action_space == buoy_sim::ActionSpace::Continuous
                || !kind.supports(self.env.action_space))
        {
            return Err(ConfigError::Invalid {
                section: "sac",
                setting: InvalidSetting::new(
                    "sac.bc_teacher",
                    format!(
                        "clones a discrete policy towards a controller over its own actions; {kind} cannot answer in env.action_space {}",
                        self.env.action_space.name()
                    ),
                ),
            });
        }
        check("train", self.train.validate())?;
        if self.train.deterministic && self.learner.max_env_steps.is_none() {
            return Err(ConfigError::Invalid {
                section: "train",
                setting: InvalidSetting::new(
                    "train.deterministic",
                    "needs a budget: set learner.max_env_steps",
                ),
            });
        }
        if self.train.deterministic
            && matches!(
                self.replay.sampler,
                buoy_replay::SamplerConfig::Prioritized { .. }
            )
        {
            return Err(ConfigError::Invalid {
                section: "train",
                setting: InvalidSetting::new(
                    "train.deterministic",
                    "needs the uniform sampler: prioritized replay's priorities arrive when they \
                     arrive",
                ),
            });
        }
        check("distill", self.distill.validate())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_key_or_value_is_reported_with_its_line_column_and_snippet() {
        let text = "[env]\nmu = 5.0\nbonus_capp = 3\n";
        let err = Config::from_toml_over(Config::default(), text, "a.toml")
            .expect_err("unknown key")
            .to_string();
        assert!(err.starts_with("config a.toml: "), "{err}");
        assert!(err.contains("line 3, column 1"), "{err}");
        assert!(err.contains("bonus_capp = 3"), "{err}");
        assert!(err.contains("unknown field `bonus_capp`"), "{err}");
        let err = Config::from_toml_over(Config::default(), "[sac]\nlr = \"x\"\n", "b.toml")
            .expect_err("wrong type")
            .to_string();
        assert!(err.contains("line 2, column 6"), "{err}");
        assert!(err.contains("expected f64"), "{err}");
    }

    #[test]
    fn a_saved_policys_environment_takes_other_conditions_but_keeps_its_inputs() {
        let env = EnvConfig {
            mu: 5.0,
            ..EnvConfig::default()
        };
        let text = "[env.disturbance]\ncurrent_speed = 0.3\n";
        let merged = Config::env_over(&env, text, "d.toml").expect("valid");
        assert_eq!(merged.disturbance.current_speed, 0.3);
        assert_eq!(merged.mu, 5.0, "the policy's own settings stay");
        let err = Config::env_over(&env, "[sac]\nlr = 0.1\n", "s.toml").expect_err("other section");
        assert!(err.to_string().contains("only [env]"), "{err}");
        let err = Config::env_over(&env, "[env]\nobs_include_streak = true\n", "o.toml")
            .expect_err("inputs change");
        assert!(err.to_string().contains("cannot change"), "{err}");
        let err = Config::env_over(&env, "[env.disturbance]\ncurrent_speed = -1.0\n", "n.toml")
            .expect_err("bad value");
        assert!(err.to_string().contains("current_speed"), "{err}");
    }

    #[test]
    fn the_training_worlds_are_named_one_or_several_and_the_learner_validates_on_them() {
        use buoy_sim::Mode;
        let with = |env: &str| {
            Config::from_toml_over(
                Config::default(),
                &format!("[actor]\nenv = \"{env}\"\n"),
                "c.toml",
            )
            .and_then(|c| c.validate().map(|()| c))
        };
        let mixed = with("env2+turns").expect("valid");
        assert_eq!(
            mixed.actor.worlds().expect("valid"),
            [Mode::Env2, Mode::Turns]
        );
        assert!(mixed.learner_settings().eval.turns);
        let plain = with("env2").expect("valid");
        assert!(!plain.learner_settings().eval.turns);
        for bad in ["path1", "env2+", "env3"] {
            let e = with(bad).expect_err(bad).to_string();
            assert!(e.contains("actor.env") && e.contains("turns"), "{bad}: {e}");
        }
    }

    #[test]
    fn continuous_taper_is_continuous_with_the_tapered_bonus_and_nothing_else() {
        let mut want = Preset::Continuous.config();
        assert_eq!(want.env.bonus_taper, 0.0);
        want.env.bonus_taper = 1.0;
        assert_eq!(Preset::ContinuousTaper.config(), want);
        assert_eq!(Preset::ContinuousTaper.name(), "continuous-taper");
    }

    #[test]
    fn taught_is_the_default_over_thirty_three_actions_cloned_towards_their_planner() {
        let mut want = Preset::Default.config();
        want.env.action_space = buoy_sim::ActionSpace::Discrete(&buoy_sim::action::GRID33);
        want.sac.bc_teacher = Some("mpc33".into());
        want.sac.bc_weight = 10.0;
        want.sac.bc_horizon = Some(2);
        want.sac.lr_end = Some(1e-4);
        let taught = Preset::Taught.config();
        assert_eq!(taught, want);
        assert_eq!(taught.env.bonus_taper, 1.0, "the default's tapered bonus");
        taught.validate().expect("a valid config");
        assert_eq!(Preset::Taught.name(), "taught");
    }

    #[test]
    fn a_cloning_teacher_answers_in_the_discrete_set_the_policy_is_trained_over() {
        let with = |preset: Preset, toml: &str| {
            Config::from_toml_over(preset.config(), toml, "c.toml")
                .and_then(|c| c.validate().map(|()| c))
        };
        let ok = with(Preset::Default, "[sac]\nbc_teacher = \"mpc17\"\n").expect("valid");
        assert_eq!(ok.sac.bc_teacher.as_deref(), Some("mpc17"));
        for (preset, toml) in [
            (Preset::Continuous, "[sac]\nbc_teacher = \"mpc17\"\n"),
            (Preset::Five, "[sac]\nbc_teacher = \"mpc17\"\n"),
            (Preset::Default, "[sac]\nbc_teacher = \"oracle\"\n"),
            (
                Preset::Default,
                "[sac]\nbc_teacher = \"mpc17\"\nbc_weight = 0.0\n",
            ),
        ] {
            let e = with(preset, toml).expect_err(toml).to_string();
            assert!(e.contains("sac.bc_"), "{toml}: {e}");
        }
    }

    #[test]
    fn a_teacher_is_a_controller_that_acts_in_the_environments_actions() {
        let with = |toml: &str| {
            Config::from_toml_over(Preset::Default.config(), toml, "c.toml")
                .and_then(|c| c.validate().map(|()| c))
        };
        let c = with("[actor]\nteacher = \"mpc17\"\nteacher_lanes = 2\n").expect("valid");
        let t = c.actor.teacher().expect("valid").expect("a teacher");
        assert_eq!((t.kind.name(), t.lanes, t.horizon), ("mpc17", 2, None));
        for (toml, key) in [
            ("[actor]\nteacher = \"cem\"\n", "actor.teacher"),
            ("[actor]\nteacher = \"oracle\"\n", "actor.teacher"),
            (
                "[actor]\nteacher = \"mpc17\"\nteacher_lanes = 99\n",
                "actor.teacher_lanes",
            ),
        ] {
            let e = with(toml).expect_err(toml).to_string();
            assert!(e.contains(key), "{toml}: {e}");
        }
    }

    #[test]
    fn a_file_merges_key_by_key_over_its_base() {
        let mut base = Config::default();
        base.sac.batch_size = 256;
        let cfg = Config::from_toml_over(base, "[sac]\nlr = 0.002\n", "c.toml").expect("valid");
        assert_eq!(cfg.sac.lr, 0.002);
        assert_eq!(cfg.sac.batch_size, 256, "the base's other keys stay");
    }

    #[test]
    fn an_older_files_train_budget_is_read_as_the_learners() {
        // A run folder's config.toml before the budget was one key held both.
        let old = "[learner]\nmax_env_steps = 9000\n\n[train]\nactors = 1\nenv_steps = 12000\n";
        let cfg = Config::from_toml_over(Config::default(), old, "config.toml").expect("valid");
        assert_eq!(cfg.learner.max_env_steps, Some(12_000));
        assert_eq!(cfg.train.actors, 1);
        let only = Config::from_toml_over(Config::default(), "[train]\nenv_steps = 500\n", "c")
            .expect("valid");
        assert_eq!(only.learner.max_env_steps, Some(500));
        let written: toml::Table = toml::from_str(&only.to_toml()).expect("toml");
        assert_eq!(
            (
                written["learner"].get("max_env_steps"),
                written["train"].get("env_steps")
            ),
            (Some(&toml::Value::Integer(500)), None),
            "written back under its one key"
        );
        // A mistake in an upgraded file is still reported.
        let e = Config::from_toml_over(
            Config::default(),
            "[train]\nenv_steps = 5\nactorz = 1\n",
            "c",
        )
        .expect_err("unknown key");
        assert!(e.to_string().contains("actorz"), "{e}");
    }

    #[test]
    fn an_actor_budget_key_is_refused_with_where_the_budget_is() {
        let e = Config::from_toml_over(Config::default(), "[actor]\nmax_env_steps = 5\n", "c.toml")
            .expect_err("not a key");
        assert!(
            e.to_string().contains("[learner] max_env_steps") && e.to_string().contains("c.toml"),
            "{e}"
        );
    }
}
