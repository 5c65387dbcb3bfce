//! The command line: subcommands and their flags (clap derive).

use std::net::SocketAddr;
use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

/// Trains and evaluates the buoy–winch collaborative control system.
#[derive(Debug, Parser)]
#[command(name = "buoy", version, about, propagate_version = true)]
pub struct Cli {
    /// What to run.
    #[command(subcommand)]
    pub command: Command,
}

/// `--preset`: the config a command starts from (see [`buoy_config::Preset`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PresetArg {
    /// The paper's reward (uncapped streak bonus, μ = 1) and hyperparameters.
    Paper,
    /// Discrete SAC's best: `fine` with the streak bonus tapered by distance, below the
    /// five-action MPC on both paths (docs/experiments/action-sets).
    Default,
    /// The paper's five actions with the policy study's configuration (the earlier default).
    Five,
    /// `five` with continuous actions: a 2-D acceleration command on the unit disc, trained
    /// by continuous SAC.
    Continuous,
    /// `continuous` with the streak bonus tapered by distance: the best learned controller
    /// over the disc (docs/experiments/precision).
    ContinuousTaper,
    /// `five` over seventeen actions (stay and eight headings at half and full push), γ 0.95
    /// and the policy averaged.
    Fine,
    /// `default` over thirty-three actions, its actor also cloned towards the MPC over them
    /// (`mpc33`, horizon 2) and its learning rate decayed: the best learned discrete
    /// controller (docs/experiments/precision)
    Taught,
}

impl PresetArg {
    /// The preset named.
    pub fn preset(self) -> buoy_config::Preset {
        match self {
            Self::Paper => buoy_config::Preset::Paper,
            Self::Default => buoy_config::Preset::Default,
            Self::Five => buoy_config::Preset::Five,
            Self::Continuous => buoy_config::Preset::Continuous,
            Self::ContinuousTaper => buoy_config::Preset::ContinuousTaper,
            Self::Fine => buoy_config::Preset::Fine,
            Self::Taught => buoy_config::Preset::Taught,
        }
    }

    /// The config it starts from.
    pub fn config(self) -> buoy_config::Config {
        self.preset().config()
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        self.preset().name()
    }
}

/// Top-level subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Train the buoy controller: replay server, learner and actors in one process, over
    /// loopback gRPC (the main job).
    Train(Box<TrainArgs>),
    /// Run a learner process (discrete SAC, policy service, evaluation, checkpoints).
    Learner(Box<LearnerArgs>),
    /// Run an actor process (environment copies, policy inference, transition stream).
    Actor(Box<ActorArgs>),
    /// Evaluate a saved policy on path1, path2 and seeded Env1/Env2 episodes.
    Eval(EvalArgs),
    /// Record a trained policy's greedy rollouts as the winch model's dataset.
    Collect(CollectArgs),
    /// Train the winch transformer on a collected dataset.
    Distill(DistillArgs),
    /// Run the simulator on its own.
    Sim {
        /// Simulator subcommand.
        #[command(subcommand)]
        command: SimCommand,
    },
    /// Run a replay-buffer server.
    Replay(Box<ReplayArgs>),
    /// Run the distributed topology as separate processes.
    Cluster {
        /// Where to run it.
        #[command(subcommand)]
        command: ClusterCommand,
    },
    /// Ask a server's gRPC health service whether it is serving (exit 0) or not (exit 1).
    Health(HealthArgs),
    /// Print a running learner's `Status` or a replay shard's `Info` as one JSON line.
    Status(StatusArgs),
    /// Run the local multi-process topology under full load and measure it.
    Loadtest(LoadtestArgs),
    /// Run the local multi-process topology under a seeded fault injector and check that
    /// nothing is lost that is not accounted for (report in `<dir>/soak/`).
    Soak(SoakArgs),
    /// Reproduce a set of experiments with figures and a report.
    Experiment {
        /// Which experiments.
        #[command(subcommand)]
        command: ExperimentCommand,
    },
    /// Measure speed (prints numbers, never pass/fail).
    Bench {
        /// What to measure.
        #[command(subcommand)]
        command: BenchCommand,
    },
}

/// `buoy cluster …`
#[derive(Debug, Subcommand)]
pub enum ClusterCommand {
    /// Replay shard(s), a learner and N actors as OS processes on loopback, logs in the run
    /// folder; SIGINT/SIGTERM stop them in order (the learner and replay checkpoint).
    Local(ClusterLocalArgs),
}

/// Flags of `buoy cluster local`.
#[derive(Debug, Args)]
pub struct ClusterLocalArgs {
    /// Actor processes.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u16).range(1..=256))]
    pub actors: u16,
    /// Replay servers (actors are split across them; the learner samples from all).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=64))]
    pub replay_shards: u16,
    /// Config file for every process (e.g. deploy/config/buoy.toml).
    #[arg(long, value_name = "FILE", env = "BUOY_CONFIG")]
    pub config: Option<PathBuf>,
    /// Run folder (default: runs/cluster-<unix time>).
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,
    /// Environment steps the learner trains for.
    #[arg(long)]
    pub max_env_steps: Option<u64>,
    /// Resume the learner from this run folder or checkpoint.
    #[arg(long, value_name = "DIR")]
    pub resume: Option<PathBuf>,
}

/// `buoy experiment …`
#[derive(Debug, Subcommand)]
pub enum ExperimentCommand {
    /// The paper's section 5: the bonus sweep (μ ∈ {1, 2, 3, 5} × Env1/Env2), reward
    /// components, path tracking of π₁ and π₂, and the winch (dataset, distillation,
    /// collaborative run); writes report.md, figures/ and data/ (rerun to continue).
    Paper(ExperimentArgs),
    /// Beyond the paper: π₂ trained in still water and with domain randomisation, evaluated
    /// beside MPC and greedy under currents, depth variation, sensor noise and actuation
    /// delay; the switching-cost trade-off; writes report.md, figures/ and data/.
    Robustness(ExperimentArgs),
}

/// How much compute an experiment spends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BudgetArg {
    /// Seconds: checks the pipeline end to end; its numbers mean nothing.
    Smoke,
    /// Under 30 minutes on a 2-core machine: 150k steps per run, 3 seeds, the paper's 160k-transition
    /// dataset, 12 short distillation epochs.
    Quick,
    /// Paper scale: 1M steps per run, 5 seeds, 800 + 800 episodes, 20 distillation epochs.
    Full,
}

/// Flags of `buoy experiment paper`.
#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// Compute budget.
    #[arg(long, value_enum, default_value = "quick")]
    pub budget: BudgetArg,
    /// Training seeds per setting (overrides the budget's).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=64))]
    pub seeds: Option<u16>,
    /// Environment steps per training run (overrides the budget's).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub steps: Option<u64>,
    /// Training runs at a time, each a `buoy train` process using about 1.2 cores (default:
    /// the number of cores; on 2 cores, 2 at a time finish the quick budget 1.4× sooner than 1).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=256))]
    pub jobs: Option<u16>,
    /// Output folder (default: runs/experiment-paper-<budget>); an interrupted experiment
    /// continues where it stopped when run again with the same flags.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// TOML config merged over the preset for every training run.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Starting configuration of every training run: `five` (the paper's five actions, the
    /// bonus capped at 10 steps, lr 1e-3: the experiments' reports), `paper` (the paper's
    /// uncapped streak bonus, lr 1e-4), or any other preset.
    #[arg(long, value_enum, default_value = "five")]
    pub preset: PresetArg,
    /// Print the results (tables and claims) as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Flags of `buoy health`.
#[derive(Debug, Args)]
pub struct HealthArgs {
    /// Server URL, e.g. http://127.0.0.1:50051.
    #[arg(long, value_name = "URL")]
    pub target: String,
    /// Service to ask about ("" = the server as a whole).
    #[arg(long, default_value = "")]
    pub service: String,
    /// Seconds to wait for an answer.
    #[arg(long, default_value_t = 5)]
    pub timeout_s: u64,
}

/// Flags of `buoy status`.
#[derive(Debug, Args)]
pub struct StatusArgs {
    /// A learner's URL: print its `Status` (updates, policy version, each actor's view).
    #[arg(
        long,
        value_name = "URL",
        conflicts_with = "replay",
        required_unless_present = "replay"
    )]
    pub learner: Option<String>,
    /// A replay shard's URL: print its `Info` (size, totals, rate-limiter state).
    #[arg(long, value_name = "URL")]
    pub replay: Option<String>,
    /// File holding the bearer token the server requires.
    #[arg(long, value_name = "FILE")]
    pub auth_token_file: Option<PathBuf>,
    /// Seconds to wait for an answer.
    #[arg(long, default_value_t = 5)]
    pub timeout_s: u64,
}

/// Flags of `buoy loadtest`.
#[derive(Debug, Args)]
pub struct LoadtestArgs {
    /// Actor processes.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u16).range(1..=256))]
    pub actors: u16,
    /// Replay servers (actors split across them, the learner samples from all).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=64))]
    pub replay_shards: u16,
    /// Seconds measured (after learning starts).
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
    /// Replay capacity per shard (small enough to fill, so memory is seen to level off).
    #[arg(long, default_value_t = 200_000, value_parser = clap::value_parser!(u64).range(1000..))]
    pub capacity: u64,
    /// Environments per actor.
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u64).range(1..=4096))]
    pub envs_per_actor: u64,
    /// Lightweight actors to attach beside the real ones, in this process: each with its own
    /// connections, policy watch, episode reports every 2 s under its own id, and inserts.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=100_000))]
    pub swarm: u32,
    /// Rows each swarm actor inserts per second (a real actor's 16 environments step ≈ 1–2k/s
    /// under full load; an actor sharing a machine with hundreds steps far fewer).
    #[arg(long, default_value_t = 64.0)]
    pub swarm_rows_per_s: f64,
    /// How the learner stores the weights it publishes (`learner.publish_dtype`): `f32`, or
    /// `f16`, half the bytes to every watcher.
    #[arg(long, default_value = "f32", value_parser = ["f32", "f16"])]
    pub publish_dtype: String,
    /// Folder for the processes' logs (default: a temporary folder).
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Flags of `buoy soak`.
#[derive(Debug, Args)]
pub struct SoakArgs {
    /// Seconds of faults (then `--settle-s` without).
    #[arg(long, default_value_t = 1800, value_parser = clap::value_parser!(u64).range(5..=86_400))]
    pub seconds: u64,
    /// The nemesis's seed: the same seed draws the same faults at the same offsets.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Mean seconds between two faults' starts (they overlap when one outlasts it).
    #[arg(long, default_value_t = 4.0)]
    pub mean_gap_s: f64,
    /// Seconds the run trains on without faults at the end, before the last checks.
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u64).range(1..=3600))]
    pub settle_s: u64,
    /// Actor processes.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u16).range(1..=64))]
    pub actors: u16,
    /// Replay shards.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u16).range(1..=16))]
    pub replay_shards: u16,
    /// Settings for every process (merged over the default preset).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Run folder (processes' logs, checkpoints, `soak/report.md`).
    #[arg(long, value_name = "DIR", default_value = "runs/soak")]
    pub run_dir: PathBuf,
    /// MiB of the learner's checkpoint disk, a tmpfs in a mount namespace that the nemesis
    /// fills (`fill` faults; needs root). 0: the checkpoints stay on the run folder's disk.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(0..=4096))]
    pub disk_mib: u64,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// `buoy sim …`
#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// Run one episode with a scripted controller or a replayed action sequence.
    Rollout(RolloutArgs),
}

/// `buoy bench …`
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Environment steps per second: one environment, and a VecEnv.
    Sim(BenchSimArgs),
    /// Replay server insert/sample throughput, latency and memory per item.
    Replay(BenchReplayArgs),
    /// Discrete-SAC updates per second and policy inference latency.
    Learner(BenchLearnerArgs),
    /// Winch-transformer training throughput and single-decision latency.
    Transformer(BenchTransformerArgs),
}

/// Environment mode on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ModeArg {
    /// Stationary robot (training environment 1).
    Env1,
    /// Random-walking robot (training environment 2).
    Env2,
    /// The turning training world (random polylines).
    Turns,
    /// Evaluation path 1 (waypoints).
    Path1,
    /// Evaluation path 2 (circle).
    Path2,
}

impl From<ModeArg> for buoy_sim::Mode {
    fn from(m: ModeArg) -> Self {
        match m {
            ModeArg::Env1 => Self::Env1,
            ModeArg::Env2 => Self::Env2,
            ModeArg::Turns => Self::Turns,
            ModeArg::Path1 => Self::Path1,
            ModeArg::Path2 => Self::Path2,
        }
    }
}

/// `--action-space`: the names of [`buoy_sim::ActionSpace::all`], listed in `--help`.
fn action_space_parser() -> impl clap::builder::TypedValueParser<Value = buoy_sim::ActionSpace> {
    use clap::builder::TypedValueParser;
    let names: Vec<&'static str> = buoy_sim::ActionSpace::all().map(|s| s.name()).collect();
    clap::builder::PossibleValuesParser::new(names).try_map(|s| s.parse::<buoy_sim::ActionSpace>())
}

/// `--controller`: the names of [`buoy_sim::controllers::ControllerKind::all`].
fn controller_parser()
-> impl clap::builder::TypedValueParser<Value = buoy_sim::controllers::ControllerKind> {
    use buoy_sim::controllers::ControllerKind;
    use clap::builder::TypedValueParser;
    let names: Vec<&'static str> = ControllerKind::all().iter().map(|k| k.name()).collect();
    clap::builder::PossibleValuesParser::new(names).try_map(|s| s.parse::<ControllerKind>())
}

/// Flags of `buoy sim rollout`.
#[derive(Debug, Args)]
pub struct RolloutArgs {
    /// Environment to run.
    #[arg(long, value_enum, default_value = "path1")]
    pub env: ModeArg,
    /// Scripted controller (ignored with --actions): `mpc` searches the environment's own
    /// discrete set (the five as points of the disc when continuous), `mpc9`/`mpc17`/`mpc33`
    /// a finer set's points, `cem` samples the disc (`docs/environment.md` section 9).
    #[arg(long, default_value = "mpc", value_parser = controller_parser())]
    pub controller: buoy_sim::controllers::ControllerKind,
    /// Replay this action sequence instead of a controller: one index of the action set per
    /// line, or with continuous actions a pair `x y` per line; `#` starts a comment.
    #[arg(long, value_name = "FILE")]
    pub actions: Option<PathBuf>,
    /// The action space (overrides the config's `env.action_space`).
    #[arg(long, value_parser = action_space_parser())]
    pub action_space: Option<buoy_sim::ActionSpace>,
    /// Seed of the environment (start positions, Env2's walk) and of the random controller.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Bonus weight μ (overrides the config).
    #[arg(long, allow_negative_numbers = true)]
    pub mu: Option<f64>,
    /// Planning horizon of the MPC controllers in steps (default: 8 for `mpc`, 3 for the grids,
    /// 2 for `cem`; at most 12, 20 for `cem`).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=20))]
    pub mpc_horizon: Option<u16>,
    /// Starting configuration, as `buoy train`'s: its `[env]` is the environment (`five`, the
    /// yardstick: the paper's five actions; `paper`: the specification's, `docs/environment.md`;
    /// `default`: seventeen actions; `continuous`: continuous actions).
    #[arg(long, value_enum, default_value = "five")]
    pub preset: PresetArg,
    /// TOML config file merged over the preset; its `[env]` section sets the environment.
    #[arg(long, value_name = "FILE", env = "BUOY_CONFIG")]
    pub config: Option<PathBuf>,
    /// Print one JSON object instead of a summary.
    #[arg(long)]
    pub json: bool,
    /// Write the per-step trajectory as CSV.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
}

/// Flags of `buoy bench sim`.
#[derive(Debug, Args)]
pub struct BenchSimArgs {
    /// Environments in the VecEnv.
    #[arg(long, default_value_t = 1024, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    pub envs: u32,
    /// Threads stepping the VecEnv.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=256))]
    pub threads: u16,
    /// Environment mode to step.
    #[arg(long, value_enum, default_value = "env2")]
    pub env: ModeArg,
    /// Seconds per timed repetition.
    #[arg(long, default_value_t = 1.0)]
    pub seconds: f64,
    /// Timed repetitions per figure (the median is reported).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u16).range(1..=100))]
    pub reps: u16,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Sampler on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SamplerArg {
    /// Every item equally likely.
    Uniform,
    /// Proportional to priority^alpha (see --alpha, --beta).
    Prioritized,
}

impl SamplerArg {
    /// The sampler it names, with the default exponents (α 0.6, β 0.4).
    pub fn config(self) -> buoy_replay::SamplerConfig {
        match self {
            Self::Uniform => buoy_replay::SamplerConfig::Uniform,
            Self::Prioritized => buoy_replay::SamplerConfig::prioritized(0.6, 0.4),
        }
    }
}

/// Flags of `buoy replay` (each overrides the config's `[replay]` section).
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// gRPC listen address.
    #[arg(long)]
    pub listen: Option<SocketAddr>,
    /// Items held at most; the oldest are removed first.
    #[arg(long)]
    pub capacity: Option<usize>,
    /// How items are drawn.
    #[arg(long, value_enum)]
    pub sampler: Option<SamplerArg>,
    /// Priority exponent of the prioritized sampler.
    #[arg(long, default_value_t = 0.6)]
    pub alpha: f64,
    /// Importance-weight exponent of the prioritized sampler.
    #[arg(long, default_value_t = 0.4)]
    pub beta: f64,
    /// Enforce this many sampled items per inserted item (with --min-size and the buffer).
    #[arg(long)]
    pub samples_per_insert: Option<f64>,
    /// Slack of the samples-per-insert ratio, in items.
    #[arg(long)]
    pub error_buffer: Option<f64>,
    /// Items needed before sampling starts.
    #[arg(long)]
    pub min_size: Option<u64>,
    /// Directory of the checkpoint file (replay.ckpt).
    #[arg(long, value_name = "DIR")]
    pub checkpoint_dir: Option<PathBuf>,
    /// Seconds between periodic checkpoints (0: only on request and at shutdown).
    #[arg(long)]
    pub checkpoint_every_s: Option<u64>,
    /// Load the checkpoint in --checkpoint-dir at start (refused if missing or corrupt).
    #[arg(long)]
    pub restore: bool,
    /// Like --restore when --checkpoint-dir holds a checkpoint, else start empty (for
    /// supervisors that restart the server; a corrupt checkpoint is still refused).
    #[arg(long, conflicts_with = "restore")]
    pub restore_if_present: bool,
    /// File whose first line is the shared auth token.
    #[arg(long, value_name = "FILE")]
    pub auth_token_file: Option<PathBuf>,
    /// Server certificate chain (PEM).
    #[arg(long, value_name = "FILE", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// Server private key (PEM).
    #[arg(long, value_name = "FILE", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Require client certificates signed by this CA (PEM).
    #[arg(long, value_name = "FILE", requires = "tls_cert")]
    pub tls_client_ca: Option<PathBuf>,
    /// Prometheus metrics listen address (GET /metrics).
    #[arg(long)]
    pub metrics_listen: Option<SocketAddr>,
    /// Starting configuration, as the learner's and actors' `--preset`: its `[env]` sets the
    /// observation size the table stores (the `default` preset's policy input has 15 values).
    #[arg(long, value_enum, default_value = "default")]
    pub preset: PresetArg,
    /// TOML config file merged over the preset (`[env]` sets the observation size, `[replay]`
    /// the server).
    #[arg(long, value_name = "FILE", env = "BUOY_CONFIG")]
    pub config: Option<PathBuf>,
}

/// Flags of `buoy bench replay`.
#[derive(Debug, Args)]
pub struct BenchReplayArgs {
    /// Concurrent writer clients, and as many sampler clients.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=64))]
    pub clients: u16,
    /// Rows per inserted and per sampled batch.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u32).range(1..=65536))]
    pub batch: u32,
    /// Seconds of the insert phase, and of the sample phase.
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
    /// Observation length (16 matches the Reverb baseline's 137-byte transition).
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub obs_dim: u32,
    /// Capacity of the server started for the bench.
    #[arg(long, default_value_t = 1_000_000)]
    pub capacity: usize,
    /// Drive this running server instead of starting one (its memory is then not measured).
    #[arg(long, value_name = "URL", conflicts_with = "checkpoint")]
    pub target: Option<String>,
    /// Measure a checkpoint instead: fill a started server to --capacity, checkpoint it while
    /// one-row inserts and samples go on, restore it in a second server.
    #[arg(long)]
    pub checkpoint: bool,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Flags of `buoy bench learner`.
#[derive(Debug, Args)]
pub struct BenchLearnerArgs {
    /// Transitions per update.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u32).range(1..=65536))]
    pub batch: u32,
    /// Observation length (16 matches the PyTorch reference).
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub obs_dim: u32,
    /// Threads of one update (`sac.threads`): 1 runs it in sequence, 2 runs its halves side by
    /// side. candle's matrix products stay on one thread unless RAYON_NUM_THREADS says more.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=2))]
    pub threads: u16,
    /// Measure one update thread against two instead, in turns of 50 ms in one process, and
    /// report each repetition's ratio (the machine's drift falls on both alike).
    #[arg(long, conflicts_with = "threads")]
    pub compare_threads: bool,
    /// The update's engine (`sac.engine`): `fused` (written-out passes, in place) or
    /// `autograd` (candle's tensor ops and autograd).
    #[arg(long, default_value = "fused", value_parser = ["fused", "autograd"])]
    pub engine: String,
    /// The action space: discrete SAC over a set's logits, or continuous SAC over the 2-D
    /// command.
    #[arg(long, default_value = "discrete", value_parser = action_space_parser())]
    pub action_space: buoy_sim::ActionSpace,
    /// Seconds per timed repetition.
    #[arg(long, default_value_t = 2.0)]
    pub seconds: f64,
    /// Timed repetitions (the median is reported).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u16).range(1..=100))]
    pub reps: u16,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// `buoy bench transformer`
#[derive(Debug, Args)]
pub struct BenchTransformerArgs {
    /// Windows per training step (the reference uses 50).
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub batch: u32,
    /// Size of rayon's global pool (candle's CPU kernels run on it).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=256))]
    pub threads: u16,
    /// Seconds per timed repetition.
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f64,
    /// Timed repetitions (the median is reported).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u16).range(1..=100))]
    pub reps: u16,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Training environment on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum TrainEnvArg {
    /// Stationary robot.
    Env1,
    /// Random-walking robot.
    Env2,
    /// A robot following random polylines that turn as sharply as path1's.
    Turns,
    /// Half the environments random-walk (env2), half turn (turns).
    #[value(name = "env2+turns")]
    Env2Turns,
}

impl TrainEnvArg {
    /// The config's name for it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Env1 => "env1",
            Self::Env2 => "env2",
            Self::Turns => "turns",
            Self::Env2Turns => "env2+turns",
        }
    }
}

/// Flags of `buoy train` (each overrides the config).
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Training environment.
    #[arg(long, value_enum)]
    pub env: Option<TrainEnvArg>,
    /// Bonus weight μ.
    #[arg(long, allow_negative_numbers = true)]
    pub mu: Option<f64>,
    /// The action set (overrides `env.action_space`): the paper's five (`discrete`), a finer
    /// discrete set of the disc trained by discrete SAC (`discrete9`: stay and 8 headings;
    /// `discrete17`, `discrete33`: stay and 8 or 16 headings at half and full push), or the disc
    /// itself (`continuous`,
    /// continuous SAC; `--preset continuous` adds that study's hyperparameters).
    #[arg(long, value_parser = action_space_parser())]
    pub action_space: Option<buoy_sim::ActionSpace>,
    /// Starting configuration: `paper` (the paper's reward and hyperparameters) or `default`
    /// (the fastest configuration found that meets the targets).
    #[arg(long, value_enum, default_value = "default")]
    pub preset: PresetArg,
    /// Actors started.
    #[arg(long)]
    pub actors: Option<usize>,
    /// Training budget in environment steps.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Stop early once both path errors are at or below this.
    #[arg(long)]
    pub stop_error: Option<f64>,
    /// Run folder (default: runs/<date>-<time>-<env>-<preset>).
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,
    /// Continue the run whose folder (or checkpoint) this is.
    #[arg(long, value_name = "DIR")]
    pub resume: Option<PathBuf>,
    /// Base seed of the actors' environments.
    #[arg(long)]
    pub seed: Option<u64>,
    /// How the replay draws batches (overrides `[replay] sampler`): `prioritized` draws by
    /// TD error (α 0.6; importance weights with β from `learner.priority_beta` to 1).
    #[arg(long, value_enum)]
    pub sampler: Option<SamplerArg>,
    /// Domain randomisation: every training episode draws its current, depth variation, sensor
    /// noise and actuation delay from `[env.randomize]`'s ranges (documented defaults:
    /// currents to 0.3 from any heading, depth ±0.1 and ±20 %, noise to 0.03, delay 0–2).
    /// Evaluations stay in the config's own water.
    #[arg(long)]
    pub randomize: bool,
    /// One actor in lockstep with the learner: every update at the environment-step count the
    /// update rate makes it due, so two runs of a seed give the same figures (slower: the actor
    /// waits for every update).
    #[arg(long)]
    pub deterministic: bool,
    /// TOML config file merged over the preset.
    #[arg(long, value_name = "FILE", env = "BUOY_CONFIG")]
    pub config: Option<PathBuf>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Flags of `buoy learner` (each overrides the config's `[learner]` section).
#[derive(Debug, Args)]
pub struct LearnerArgs {
    /// Policy service listen address.
    #[arg(long)]
    pub listen: Option<SocketAddr>,
    /// Replay shard to sample from (repeat for several).
    #[arg(long = "replay", value_name = "URL")]
    pub replay: Vec<String>,
    /// Run folder for metrics, evaluations and checkpoints.
    #[arg(long, value_name = "DIR", default_value = "runs/learner")]
    pub run_dir: PathBuf,
    /// Continue from this checkpoint or run folder.
    #[arg(long, value_name = "DIR")]
    pub resume: Option<PathBuf>,
    /// Continue from --run-dir when it holds a checkpoint, else start fresh (for supervisors
    /// that restart the learner).
    #[arg(long, conflicts_with = "resume")]
    pub auto_resume: bool,
    /// Serve the policy service over TLS with this certificate (PEM; needs --tls-key).
    #[arg(long, value_name = "FILE", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// The certificate's private key (PEM).
    #[arg(long, value_name = "FILE", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// CA certificate (PEM) that signed the replay servers' certificates: connect to them
    /// over TLS (use https:// URLs).
    #[arg(long, value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,
    /// Stop after this many updates.
    #[arg(long)]
    pub max_updates: Option<u64>,
    /// Stop after actors report this many environment steps.
    #[arg(long)]
    pub max_env_steps: Option<u64>,
    /// Prometheus metrics listen address (GET /metrics).
    #[arg(long)]
    pub metrics_listen: Option<SocketAddr>,
    /// File whose first line is the shared auth token.
    #[arg(long, value_name = "FILE")]
    pub auth_token_file: Option<PathBuf>,
    /// Starting configuration.
    #[arg(long, value_enum, default_value = "default")]
    pub preset: PresetArg,
    /// TOML config file merged over the preset.
    #[arg(long, value_name = "FILE", env = "BUOY_CONFIG")]
    pub config: Option<PathBuf>,
}

/// Flags of `buoy actor` (each overrides the config's `[actor]` section).
#[derive(Debug, Args)]
pub struct ActorArgs {
    /// Replay shard (repeat for several; the actor writes to one chosen by its id).
    #[arg(long = "replay", value_name = "URL")]
    pub replay: Vec<String>,
    /// The learner's policy service.
    #[arg(long, value_name = "URL")]
    pub learner: Option<String>,
    /// This actor's id.
    #[arg(long)]
    pub actor_id: Option<u64>,
    /// Environment copies.
    #[arg(long)]
    pub envs: Option<usize>,
    /// Training environment.
    #[arg(long, value_enum)]
    pub env: Option<TrainEnvArg>,
    /// Base seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Greedy actions (evaluation mode).
    #[arg(long)]
    pub greedy: bool,
    /// Stop after this many environment steps.
    #[arg(long)]
    pub max_env_steps: Option<u64>,
    /// File whose first line is the shared auth token.
    #[arg(long, value_name = "FILE")]
    pub auth_token_file: Option<PathBuf>,
    /// CA certificate (PEM) that signed the replay servers' and the learner's certificates:
    /// connect to both over TLS (use https:// URLs).
    #[arg(long, value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,
    /// Starting configuration.
    #[arg(long, value_enum, default_value = "default")]
    pub preset: PresetArg,
    /// TOML config file merged over the preset.
    #[arg(long, value_name = "FILE", env = "BUOY_CONFIG")]
    pub config: Option<PathBuf>,
}

/// Flags of `buoy eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// A run folder (its best policy), a checkpoint folder, or a `best/` folder.
    #[arg(long, value_name = "DIR")]
    pub checkpoint: PathBuf,
    /// Seeded Env1 and Env2 episodes each.
    #[arg(long)]
    pub episodes: Option<usize>,
    /// A winch model folder (`buoy distill`'s output): also drive path1 and path2 with the
    /// collaborative system and report the winch's cable-length errors.
    #[arg(long, value_name = "DIR")]
    pub winch: Option<PathBuf>,
    /// Draw the policy's figures into this folder (what `buoy train` writes to
    /// `runs/<id>/plots/`: both paths beside the strongest scripted controller, the learning
    /// curve when the run's `metrics.csv` is found, the pushes and the buoy's speed); with
    /// `--winch` the collaborative run's figures too (default for those: `plots/` in the
    /// winch folder).
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// A TOML file whose `[env]` table is merged over the policy's own environment (e.g. an
    /// `[env.disturbance]` current, noise or delay); the policy's inputs cannot change.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Where the error is: split both paths' per-step errors into the approach, the robot's
    /// turns and the steady tracking, for the policy and beside it each controller named here
    /// (repeatable; `cem`, `mpc17`, … at their best horizons).
    #[arg(long, value_name = "CONTROLLER", value_parser = controller_parser())]
    pub beside: Vec<buoy_sim::controllers::ControllerKind>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Flags of `buoy collect`.
#[derive(Debug, Args)]
pub struct CollectArgs {
    /// A run folder (its best policy), a checkpoint folder, or a `best/` folder.
    #[arg(long, value_name = "DIR")]
    pub checkpoint: PathBuf,
    /// Episodes of Env1 and of Env2 each (100 steps each; the paper: 800 + 800).
    #[arg(long, default_value_t = 800)]
    pub episodes: usize,
    /// Seed of the first episode (episode k uses seed + k).
    #[arg(long, default_value_t = 2_000_000)]
    pub seed: u64,
    /// Output folder (default: the run folder's dataset/, else ./dataset).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Flags of `buoy distill`.
#[derive(Debug, Args)]
pub struct DistillArgs {
    /// The folder `buoy collect` wrote.
    #[arg(long, value_name = "DIR")]
    pub dataset: PathBuf,
    /// Output folder (default: `winch/` beside the dataset folder).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Epochs at most (overrides `distill.max_epochs`).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Training windows per epoch at most (a seeded sample).
    #[arg(long)]
    pub windows_per_epoch: Option<usize>,
    /// TOML file whose `[distill]` section sets the training.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
}
