//! The training thread: batches in, SAC updates, publication, logs, evaluations and
//! checkpoints, until a stop, a budget or the stop error; then the final evaluation and
//! checkpoint and the run's summary.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use buoy_base::StopReason;
use buoy_net::stop::Stop;
use buoy_replay_client::SampledBatch;
use buoy_sim::controllers::{Controller, ControllerKind};
use buoy_sim::{Action, EnvConfig, Observation};
use candle_core::Tensor;
use tokio::sync::mpsc;

use super::best::{BestPolicy, EvalRecord};
use super::prefetch::Fetched;
use super::{LearnerConfig, LearnerError, LearnerRun, LearnerSummary, TargetReached, io};
use crate::checkpoint::{self, Checkpoint, CheckpointError, LearnerState};
use crate::eval::{EvalReport, evaluate};
use crate::metrics::ScalarLog;
use crate::policy_service::{PolicyHub, Published, StatusView};
use crate::priorities::{Priorities, PriorityUpdate, beta_at, importance_weights};
use crate::sac::{Sac, SacBatch, UpdateStats};

/// The training thread's state: the agent, its counters and everything it writes.
pub(crate) struct Trainer {
    agent: Sac,
    state: LearnerState,
    hub: Arc<PolicyHub>,
    log: ScalarLog,
    env: Arc<EnvConfig>,
    cfg: LearnerConfig,
    run_dir: PathBuf,
    config_toml: String,
    stop: Stop,
    obs_dim: usize,
    /// The policy kept as `checkpoints/best`.
    best: BestPolicy,
    final_eval: Option<EvalReport>,
    /// Update count of the last evaluation.
    evaluated_at: Option<u64>,
    last_checkpoint: Option<PathBuf>,
    /// Periodic checkpoints and best policies that could not be written (this process).
    write_failures: u64,
    /// Updates at the last publication.
    published_at: Option<u64>,
    /// Where new priorities go.
    priorities: Priorities,
    /// Whether any batch came from a prioritized shard.
    prioritized: bool,
    /// Lockstep with one actor: publish after every update.
    lockstep: bool,
    /// The scripted controller whose actions the actor is cloned towards (`sac.bc_teacher`).
    teacher: Option<Box<dyn Controller>>,
    /// The versions this learner may publish ([`super::lease`]).
    lease: super::lease::VersionLease,
    /// The updates mark ([`super::mark`]).
    mark: super::mark::UpdatesMark,
    /// Whether the mark's last write failed (warned once per run of failures).
    mark_failing: bool,
}

impl Trainer {
    /// A trainer for `run` from `agent` at `state`, publishing through `hub`, logging to `log`,
    /// sending new priorities to `priorities`, stopping on `stop`.
    pub(crate) fn new(
        run: &LearnerRun,
        (agent, state): (Sac, LearnerState),
        hub: Arc<PolicyHub>,
        log: ScalarLog,
        priorities: Priorities,
        stop: Stop,
        (lease, mark): (super::lease::VersionLease, super::mark::UpdatesMark),
    ) -> Self {
        Self {
            best: BestPolicy::resumed(state.best_score),
            agent,
            state,
            hub,
            log,
            env: run.env.clone(),
            cfg: run.learner.clone(),
            run_dir: run.run_dir.clone(),
            config_toml: run.config_toml.clone(),
            stop,
            obs_dim: run.env.policy_obs_dim(),
            final_eval: None,
            evaluated_at: None,
            last_checkpoint: None,
            write_failures: 0,
            published_at: None,
            priorities,
            prioritized: false,
            lockstep: run.lockstep.is_some(),
            teacher: None,
            lease,
            mark,
            mark_failing: false,
        }
    }

    /// Builds `sac.bc_teacher` for the environment's actions, when set.
    fn build_teacher(&mut self) -> Result<(), LearnerError> {
        let sac = self.agent.config();
        let Some(name) = sac.bc_teacher.clone() else {
            return Ok(());
        };
        let invalid = |problem: String| {
            LearnerError::Config(buoy_base::InvalidSetting::new("sac.bc_teacher", problem))
        };
        let kind: ControllerKind = name.parse().map_err(invalid)?;
        let teacher = kind
            .build(&self.env, sac.seed, sac.bc_horizon)
            .map_err(|e| invalid(buoy_base::Chain(&e).to_string()))?;
        self.teacher = Some(teacher);
        Ok(())
    }

    /// The teacher's action in each row's state (its observation, the policy input's first
    /// values); empty without a teacher.
    fn teacher_labels(&mut self, b: &buoy_proto::Transitions) -> Vec<u32> {
        let Some(teacher) = self.teacher.as_mut() else {
            return Vec::new();
        };
        b.obs
            .chunks_exact(b.obs_dim.max(1))
            .map(|row| {
                let mut obs: Observation = [0.0; buoy_sim::OBS_DIM];
                for (o, &v) in obs.iter_mut().zip(row) {
                    *o = f64::from(v);
                }
                match teacher.act(&obs) {
                    Action::Discrete(i) => i,
                    Action::Continuous(_) => 0,
                }
            })
            .collect()
    }

    fn wall_s(&self, start: Instant, base: f64) -> f64 {
        base + start.elapsed().as_secs_f64()
    }

    fn publish(&mut self) -> Result<(), LearnerError> {
        if self.published_at == Some(self.state.updates) {
            return Ok(());
        }
        let version = self.state.policy_version + 1;
        if let Err(e) = self.lease.cover(version) {
            // Publishing goes on; only a restart before the next lease write could reuse a
            // version, and the checkpoint's version gap still guards that.
            self.write_failures += 1;
            tracing::warn!(
                "version lease not written: {}; publishing goes on ({} writes failed so far)",
                buoy_base::Chain(&e),
                self.write_failures
            );
        }
        let bytes = self
            .agent
            .policy_safetensors_as(version, self.cfg.publish_dtype)?;
        self.hub.publish(Published {
            version,
            updates: self.state.updates,
            weights: bytes.into(),
            published_unix_us: 0,
        })?;
        self.state.policy_version = version;
        self.published_at = Some(self.state.updates);
        Ok(())
    }

    /// Publishes, then writes a checkpoint; the write's error, if any, is the inner result.
    fn checkpoint(&mut self) -> Result<Result<(), CheckpointError>, LearnerError> {
        self.publish()?;
        let agent = self.agent.state(self.state.policy_version)?;
        let saved = checkpoint::save(
            &self.run_dir.join("checkpoints"),
            &Checkpoint {
                agent,
                state: self.state.clone(),
                config_toml: self.config_toml.clone(),
            },
            self.cfg.keep_checkpoints,
        );
        Ok(saved.map(|dir| {
            tracing::info!(checkpoint = %dir.display(), updates = self.state.updates, "checkpoint written");
            self.last_checkpoint = Some(dir);
        }))
    }

    /// Says in one line that `what` could not be written and why; the run goes on (a full
    /// disk, an unwritable folder: the next periodic write tries again).
    fn write_failed(&mut self, what: &str, e: &CheckpointError) {
        self.write_failures += 1;
        let kept = self
            .last_checkpoint
            .as_deref()
            .map_or_else(|| "none yet".to_string(), |p| p.display().to_string());
        tracing::warn!(
            "{what} not written: {}; training goes on (last good checkpoint: {kept}; {} failed so far)",
            buoy_base::Chain(e),
            self.write_failures
        );
    }

    /// Evaluates the evaluation policy: logs and records the result, notes when the target is
    /// first reached, keeps the policy when it is the best so far, refreshes the status.
    fn evaluate(&mut self, wall_s: f64) -> Result<EvalReport, LearnerError> {
        let dev = self.agent.device().clone();
        let dim = self.obs_dim;
        let policy = self.agent.evaluation_policy().clone();
        let head = self.agent.head();
        let report = evaluate(&self.env, &self.cfg.eval, |obs, rows| {
            let x = Tensor::from_slice(obs, (rows, dim), &dev)?;
            let out = policy.logits(&x)?.flatten_all()?.to_vec1::<f32>()?;
            Ok::<_, buoy_model::ModelError>(head.greedy(&out))
        })?;
        let u = self.state.updates;
        let record = EvalRecord {
            updates: u,
            env_steps: self.hub.env_steps(),
            wall_s,
            policy_version: self.state.policy_version,
            report,
        };
        self.log
            .write(u, wall_s, &record.scalars())
            .map_err(io(&self.run_dir))?;
        record.write(&self.run_dir).map_err(|e| LearnerError::Io {
            path: e.path,
            source: e.source,
        })?;
        let report = &record.report;
        if self.state.target_reached.is_none() && report.worst_path_error() <= self.cfg.target_error
        {
            self.state.target_reached = Some((wall_s, record.env_steps, u));
            tracing::info!(
                wall_s,
                env_steps = record.env_steps,
                updates = u,
                path1 = report.path1_error,
                path2 = report.path2_error,
                "target reached"
            );
        }
        if self.best.offer(&record) {
            self.state.best_score = self.best.score();
            self.save_best(&record)?;
        }
        self.hub.set_status(StatusView {
            updates: u,
            alpha: self.agent.alpha().unwrap_or(f64::NAN),
            last_path_errors: Some((report.path1_error, report.path2_error)),
        });
        self.final_eval = Some(record.report.clone());
        self.evaluated_at = Some(u);
        Ok(record.report)
    }

    /// Writes the evaluation policy as `checkpoints/best` with its record and config.
    fn save_best(&mut self, record: &EvalRecord) -> Result<(), LearnerError> {
        self.publish()?;
        let bytes = self
            .agent
            .evaluation_safetensors(self.state.policy_version)?;
        if let Err(e) = checkpoint::write_folder(
            &self.run_dir.join("checkpoints").join("best"),
            &[
                ("policy.safetensors", &bytes),
                ("eval.json", &record.to_json()),
                ("config.toml", self.config_toml.as_bytes()),
            ],
        ) {
            self.write_failed("best policy", &e);
        }
        Ok(())
    }

    /// Why the run should stop now (a stop request or a spent budget), if it should.
    fn stop_now(&self) -> Option<StopReason> {
        if self.stop.is_triggered() {
            return Some(StopReason::Shutdown);
        }
        let updates_spent = self.cfg.max_updates.filter(|&m| self.state.updates >= m);
        let steps_spent = self
            .cfg
            .max_env_steps
            .filter(|&m| self.hub.env_steps() >= m);
        if self.lockstep {
            // Lockstep ends when both are spent: the updates due, and the actor's last report
            // (which a last step that made no update due may deliver after the last update).
            return match (updates_spent, steps_spent, self.cfg.max_env_steps) {
                (Some(m), Some(_), _) | (Some(m), None, None) => {
                    Some(StopReason::MaxUpdates { limit: m })
                }
                _ => None,
            };
        }
        if let Some(m) = updates_spent {
            return Some(StopReason::MaxUpdates { limit: m });
        }
        steps_spent.map(|m| StopReason::MaxEnvSteps { limit: m })
    }

    /// Logs the update's statistics, the rates since the last log and the actors' finished
    /// episodes; refreshes the status the service reports.
    fn log_scalars(
        &mut self,
        stats: &UpdateStats,
        last_log: &mut (Instant, u64, u64),
        waited: &mut Duration,
        wall: f64,
    ) -> Result<(), LearnerError> {
        let u = self.state.updates;
        let dt = last_log.0.elapsed().as_secs_f64().max(1e-9);
        let env_steps = self.hub.env_steps();
        let episodes = self.hub.take_episodes();
        let mut values = vec![
            ("loss/q1", f64::from(stats.q1_loss)),
            ("loss/q2", f64::from(stats.q2_loss)),
            ("loss/policy", f64::from(stats.policy_loss)),
            ("loss/alpha", f64::from(stats.alpha_loss)),
            ("alpha", f64::from(stats.alpha)),
            ("entropy", f64::from(stats.entropy)),
            ("loss/smoothness", f64::from(stats.smoothness)),
            ("perf/updates_per_s", (u - last_log.1) as f64 / dt),
            (
                "perf/env_steps_per_s",
                env_steps.saturating_sub(last_log.2) as f64 / dt,
            ),
            ("perf/batch_wait_fraction", waited.as_secs_f64() / dt),
            ("progress/env_steps", env_steps as f64),
            ("progress/policy_version", self.state.policy_version as f64),
            ("progress/episodes", self.hub.episodes() as f64),
        ];
        if self.prioritized {
            let (updated, missing, dropped) = self.priorities.counters().get();
            values.push(("replay/priority_updates", updated as f64));
            values.push(("replay/priority_missing", missing as f64));
            values.push(("replay/priority_dropped", dropped as f64));
            values.push((
                "replay/beta",
                beta_at(self.cfg.priority_beta, self.progress()),
            ));
        }
        if !episodes.is_empty() {
            let n = episodes.len() as f64;
            let mean = |f: fn(&crate::policy_service::ReportedEpisode) -> f64| {
                episodes.iter().map(f).sum::<f64>() / n
            };
            values.push(("train/episode_return", mean(|e| e.stats.episode_return)));
            values.push(("train/return_base", mean(|e| e.stats.return_base)));
            values.push(("train/return_bonus", mean(|e| e.stats.return_bonus)));
            values.push(("train/return_rope", mean(|e| e.stats.return_rope)));
            values.push(("train/tracking_error", mean(|e| e.stats.tracking_error)));
            values.push(("train/settled_error", mean(|e| e.stats.settled_error)));
        }
        self.log
            .write(u, wall, &values)
            .map_err(io(&self.run_dir))?;
        let _ = self.log.flush();
        let last_eval = self
            .final_eval
            .as_ref()
            .map(|r| (r.path1_error, r.path2_error));
        self.hub.set_status(StatusView {
            updates: u,
            alpha: f64::from(stats.alpha),
            last_path_errors: last_eval,
        });
        *last_log = (Instant::now(), u, env_steps);
        *waited = Duration::ZERO;
        Ok(())
    }

    /// How far the run is, 0 to 1: the larger of its update and environment-step budgets'
    /// spent fractions (0 without a budget).
    fn progress(&self) -> f64 {
        let frac =
            |done: u64, budget: Option<u64>| budget.map_or(0.0, |m| done as f64 / m.max(1) as f64);
        frac(self.state.updates, self.cfg.max_updates)
            .max(frac(self.hub.env_steps(), self.cfg.max_env_steps))
    }

    /// One update on a fetched batch; from a prioritized shard, importance-weighted, and its
    /// rows' TD errors sent back as their new priorities.
    fn update(
        &mut self,
        sampled: SampledBatch,
        dev: &candle_core::Device,
    ) -> Result<UpdateStats, LearnerError> {
        let b = &sampled.transitions;
        if b.obs_dim != self.obs_dim {
            return Err(LearnerError::ObsDim {
                replay: b.obs_dim,
                learner: self.obs_dim,
            });
        }
        let batch = SacBatch::from_transitions(b, self.agent.config().gamma, dev)?;
        let labels = self.teacher_labels(b);
        self.agent.schedule(self.progress());
        let stats = if sampled.prioritized {
            self.prioritized = true;
            let beta = beta_at(self.cfg.priority_beta, self.progress());
            let w = importance_weights(&sampled.probability, sampled.table_size, beta);
            let (stats, td) = self
                .agent
                .update_taught(&batch.with_weights(&w)?, &labels)?;
            self.priorities.submit(PriorityUpdate {
                shard: sampled.shard,
                table_epoch: sampled.table_epoch,
                keys: sampled.keys,
                priorities: td.into_iter().map(f64::from).collect(),
            });
            stats
        } else {
            self.agent.update_taught(&batch, &labels)?.0
        };
        if !(stats.q1_loss.is_finite() && stats.policy_loss.is_finite()) {
            return Err(LearnerError::Diverged {
                update: self.state.updates + 1,
                stats: format!("{stats:?}"),
            });
        }
        self.state.updates += 1;
        self.record_mark();
        Ok(stats)
    }

    /// Writes the update count into the updates mark. A failed write is one warning, then
    /// silence until a write succeeds again; training goes on (only a restart's count of
    /// updates redone is then short).
    fn record_mark(&mut self) {
        match self.mark.record(self.state.updates) {
            Ok(()) if self.mark_failing => {
                self.mark_failing = false;
                tracing::info!(updates = self.state.updates, "updates mark written again");
            }
            Ok(()) => {}
            Err(e) if !self.mark_failing => {
                self.mark_failing = true;
                tracing::warn!(
                    "updates mark not written: {e}; training goes on (a restart would count \
                     fewer updates redone)"
                );
            }
            Err(_) => {}
        }
    }

    /// Evaluates; the reason to stop when both path errors reached the stop error.
    fn evaluate_and_check(
        &mut self,
        wall: f64,
        alpha: f32,
    ) -> Result<Option<StopReason>, LearnerError> {
        let r = self.evaluate(wall)?;
        tracing::info!(
            updates = self.state.updates,
            env_steps = self.hub.env_steps(),
            path1 = r.path1_error,
            path2 = r.path2_error,
            env2_settled = r.env2_settled_error,
            alpha,
            "evaluated"
        );
        Ok(self
            .cfg
            .stop_error
            .filter(|&e| r.worst_path_error() <= e)
            .map(|error| StopReason::StopError { error }))
    }

    /// The training loop: batches in, updates, publication, logs, evaluations, checkpoints,
    /// until a stop, a budget or the stop error; then the final evaluation and checkpoint. With
    /// two update threads this thread is the first of them.
    pub(crate) fn train(
        mut self,
        mut rx: mpsc::Receiver<Fetched>,
    ) -> Result<LearnerSummary, LearnerError> {
        buoy_model::flush_denormals_to_zero();
        self.build_teacher()?;
        let start = Instant::now();
        let base_wall = self.state.wall_s;
        let dev = self.agent.device().clone();
        self.publish()?;
        let mut last_log = (Instant::now(), self.state.updates, self.hub.env_steps());
        let mut waited = Duration::ZERO;
        let stop_reason = loop {
            if let Some(why) = self.stop_now() {
                break why;
            }
            let t_wait = Instant::now();
            let Some(batch) = rx.blocking_recv() else {
                break StopReason::Shutdown;
            };
            waited += t_wait.elapsed();
            let b = match batch {
                Fetched::Batch(b) => b,
                Fetched::Idle => continue,
                Fetched::Failed(e) => return Err(LearnerError::Replay(e)),
            };
            let stats = self.update(*b, &dev)?;
            let u = self.state.updates;
            // In lockstep the actor waits for the policy of every update that falls due, and
            // steps on as soon as it has it: published last, once this update's logs,
            // evaluation and checkpoint have read the counters it leaves alone until then.
            // With many watchers the fan-out budget spaces the publishes out (checkpoints
            // and evaluations still publish what they save).
            if !self.lockstep && u.is_multiple_of(self.cfg.publish_every) && self.hub.fanout_due() {
                self.publish()?;
            }
            if u.is_multiple_of(self.cfg.log_every) {
                let wall = self.wall_s(start, base_wall);
                self.log_scalars(&stats, &mut last_log, &mut waited, wall)?;
            }
            if u.is_multiple_of(self.cfg.eval_every) {
                let wall = self.wall_s(start, base_wall);
                if let Some(why) = self.evaluate_and_check(wall, stats.alpha)? {
                    break why;
                }
            }
            if u.is_multiple_of(self.cfg.checkpoint_every) {
                self.state.env_steps = self.hub.env_steps();
                self.state.episodes = self.hub.episodes();
                self.state.wall_s = self.wall_s(start, base_wall);
                if let Err(e) = self.checkpoint()? {
                    self.write_failed("checkpoint", &e);
                }
            }
            if self.lockstep {
                self.publish()?;
            }
        };
        self.finish(stop_reason, start, base_wall)
    }

    /// The end of a run: the final weights evaluated (unless that just happened) and
    /// checkpointed; the summary.
    fn finish(
        mut self,
        stop_reason: StopReason,
        start: Instant,
        base_wall: f64,
    ) -> Result<LearnerSummary, LearnerError> {
        let wall = self.wall_s(start, base_wall);
        if self.state.updates > 0 && self.evaluated_at != Some(self.state.updates) {
            self.evaluate(wall)?;
        }
        self.state.env_steps = self.hub.env_steps();
        self.state.episodes = self.hub.episodes();
        self.state.wall_s = self.wall_s(start, base_wall);
        // The last checkpoint is the run's result: failing to write it fails the run.
        self.checkpoint()??;
        let _ = self.log.flush();
        tracing::info!(reason = %stop_reason, updates = self.state.updates, "learner finished");
        let (priority_updates, priority_missing, priority_dropped) =
            self.priorities.counters().get();
        Ok(LearnerSummary {
            sampler: if self.prioritized {
                "prioritized"
            } else {
                "uniform"
            },
            priority_updates,
            priority_missing,
            priority_dropped,
            write_failures: self.write_failures,
            updates_redone: self.mark.redone(),
            replay_losses: Vec::new(),
            stop_reason,
            updates: self.state.updates,
            policy_version: self.state.policy_version,
            env_steps: self.state.env_steps,
            episodes: self.state.episodes,
            wall_s: self.state.wall_s,
            target_reached: self
                .state
                .target_reached
                .map(|(wall_s, env_steps, updates)| TargetReached {
                    wall_s,
                    env_steps,
                    updates,
                }),
            final_eval: self.final_eval,
            best_eval: self.best.eval,
            best_updates: self.best.updates,
            checkpoint: self.last_checkpoint,
        })
    }
}
