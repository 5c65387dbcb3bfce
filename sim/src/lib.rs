//! `buoy-sim`: the buoy–winch environment of `docs/environment.md`.
//!
//! An MPE-style particle world: a winch A fixed on the shore, a buoy B on the surface driven by
//! the agent's actions (the paper's five discrete ones, a finer discrete grid, or a command on the unit disc: [`action`]), an underwater robot C (fixed in Env1, a sticky random walk
//! in Env2, kinematic on the evaluation paths), and three simulated cables between them
//! (zero-rest-length spring chains with implicit drag). Physics is `f64`; what learning sees is
//! converted to `f32` at the edge.
//!
//! - [`Env`] steps one environment; [`VecEnv`] steps many with auto-reset on rayon.
//! - [`runner::EpisodeRunner`] is the one episode loop: an [`runner::Agent`] acts, the runner
//!   steps, observes and totals the episodes (actors, the evaluator, collection, rollouts).
//! - [`controllers`] holds the scripted references (`random`, `greedy`, `mpc`; for continuous
//!   actions also the finer-grid searches and the `cem` sampling MPC).
//! - [`disturbance`] holds the current, depth variation, sensor noise and actuation delay the
//!   paper leaves out (all off by default).
//! - [`reel`] is the winch's reel and the cable it pays out, simulated beside the environment
//!   for the closed-loop winch evaluation.
//! - [`metrics`] computes the tracking, steady, settled and hit-rate figures of section 9.
//!
//! Both `Env` and `VecEnv` run the same code: per-environment scalar state ([`env`]) and a cable
//! kernel generic over the number of environments it advances in lock step ([`cable`]), so a
//! `VecEnv` trajectory is bit-identical to the `Env` with the same seed.

pub mod action;
pub mod bench;
pub mod cable;
pub mod config;
pub mod controllers;
pub mod disturbance;
pub mod env;
mod error;
pub mod metrics;
pub mod particle;
pub mod paths;
pub mod policy_input;
pub mod reel;
pub mod reward;
pub mod rollout;
pub mod runner;
pub mod vec_env;

pub use action::{Action, DiscreteSet};
pub use cable::CableLengths;
pub use config::disturbance::{DisturbanceConfig, RandomizeConfig};
pub use config::policy_input::PolicyInputConfig;
pub use config::reel::ReelConfig;
pub use config::{
    ACTION_DIM, ActionSpace, BaseDistance, BonusCondition, EnvConfig, HeadingFeature,
    IntegrationOrder, OBS_DIM, WINCH_INPUT_DIM,
};
pub use env::{Env, Mode, Observation, Step};
pub use error::SimError;
pub use metrics::{EpisodeMetrics, Smoothness};
pub use policy_input::PolicyInputs;
pub use reel::{Drive, ReelCable, ReelState};
pub use reward::Reward;
pub use runner::{Acting, Agent, Episode, EpisodeRunner, Transition};
pub use vec_env::{VecEnv, VecStep};
