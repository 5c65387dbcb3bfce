//! The stepping thread: the actor's [`Agent`] on the simulator's [`EpisodeRunner`]. It acts
//! at random until the learner has made an update, then samples from the newest policy (or
//! picks its most likely action in evaluation mode); every transition goes to the adder's
//! batch, every finished episode becomes statistics for the learner, and between steps the
//! follower swaps in new weights.

use std::sync::Arc;
use std::sync::atomic::Ordering;

use buoy_base::StopReason;
use buoy_model::PolicyHead;
use buoy_model::runner::sample_categorical;
use buoy_proto::{ActionSpec, Transitions, wire};
use buoy_sim::controllers::Controller;
use buoy_sim::{
    Acting, Action, ActionSpace, Agent, EnvConfig, Episode, EpisodeRunner, Mode, Transition, VecEnv,
};
use rand_core::SeedableRng;
use tokio::sync::{mpsc, watch};

use crate::adder::{NStepAdder, hand_over};
use crate::follower::Follower;
use crate::{ActorConfig, ActorError, MAX_UNREPORTED_EPISODES, Shared};

/// The actor as an agent: policy, exploration and adder.
struct ActorAgent {
    follower: Follower,
    greedy: bool,
    rng: rand_pcg::Pcg64,
    adder: NStepAdder,
    batch: Transitions,
    /// The policy version the current step acts with (recorded in the episode statistics).
    version: u64,
    env_cfg: Arc<EnvConfig>,
    shared: Arc<Shared>,
    /// The scripted controllers acting in the first environments (demonstrations), one per
    /// environment, until the actor has taken this many steps (none: always).
    teacher: Vec<Box<dyn Controller>>,
    teach_until: Option<u64>,
}

impl Agent for ActorAgent {
    type Error = ActorError;

    fn act(&mut self, acting: &Acting<'_>, actions: &mut Vec<Action>) -> Result<(), ActorError> {
        self.act_with_policy(acting, actions)?;
        let steps = self.shared.env_steps.load(Ordering::Relaxed);
        if self.teach_until.is_none_or(|until| steps < until) {
            for ((c, (obs, _)), a) in self.teacher.iter_mut().zip(acting.raw).zip(actions) {
                *a = c.act(obs);
            }
        }
        Ok(())
    }

    fn observe(&mut self, env: usize, t: &Transition<'_>) -> Result<(), ActorError> {
        self.adder.add(
            env,
            t.obs,
            t.action,
            t.step.reward.total,
            t.next_obs,
            t.step.terminated,
            t.step.truncated,
            &mut self.batch,
        );
        Ok(())
    }

    fn episode_end(&mut self, _env: usize, ep: &Episode) -> Result<(), ActorError> {
        self.report_episode(ep);
        Ok(())
    }
}

impl ActorAgent {
    /// Every environment's action from the policy (sampled, or greedy in evaluation mode), or
    /// at random before the learner has made an update.
    fn act_with_policy(
        &mut self,
        acting: &Acting<'_>,
        actions: &mut Vec<Action>,
    ) -> Result<(), ActorError> {
        let n = acting.envs();
        match (&self.follower.policy, self.follower.learning) {
            (Some(p), true) => {
                let out = p.outputs(acting.obs, n).map_err(ActorError::Inference)?;
                let head = p.head();
                if self.greedy {
                    actions.extend(head.greedy(&out));
                    return Ok(());
                }
                match head {
                    PolicyHead::Categorical(k) => {
                        for row in out.chunks_exact(k) {
                            let u = buoy_base::draw::uniform(&mut self.rng);
                            actions.push(Action::Discrete(sample_categorical(row, u)));
                        }
                    }
                    PolicyHead::Gaussian(d) => {
                        for row in out.chunks_exact(2 * d) {
                            let eps: Vec<f64> = (0..d)
                                .map(|_| buoy_base::draw::normal(&mut self.rng))
                                .collect();
                            let draw = buoy_model::gaussian::draw(row, &eps);
                            actions.push(buoy_model::continuous_action(&draw.a));
                        }
                    }
                }
            }
            _ => actions
                .extend((0..n).map(|_| random_action(&mut self.rng, self.env_cfg.action_space))),
        }
        Ok(())
    }

    /// The finished episode's statistics, queued for the next report.
    fn report_episode(&mut self, ep: &Episode) {
        let m = ep.metrics(&self.env_cfg);
        let finite_or_zero = |x: f64| if x.is_finite() { x } else { 0.0 };
        let stats = wire::EpisodeStats {
            policy_version: self.version,
            episode_return: ep.ret,
            return_base: ep.parts[0],
            return_bonus: ep.parts[1],
            return_rope: ep.parts[2],
            tracking_error: m.tracking_error,
            settled_error: finite_or_zero(m.settled_error),
            hit_rate: finite_or_zero(m.hit_rate),
            steps: ep.errors.len() as u32,
        };
        if let Ok(mut f) = self.shared.finished.lock()
            && f.len() < MAX_UNREPORTED_EPISODES
        {
            f.push(stats);
        }
        self.shared.episodes.fetch_add(1, Ordering::Relaxed);
    }
}

/// A uniformly random action of `space` (before learning starts): an index, or a point of the
/// disc rounded to f32 as the wire carries it.
fn random_action(rng: &mut rand_pcg::Pcg64, space: ActionSpace) -> Action {
    match space {
        ActionSpace::Discrete(_) => space.uniform(buoy_base::draw::uniform(rng), 0.0),
        ActionSpace::Continuous => {
            let p = buoy_sim::controllers::uniform_on_disc(rng);
            buoy_model::continuous_action(&p)
        }
    }
}

/// What lockstep with the learner needs (`ActorConfig::lockstep`).
pub(crate) struct Lockstep {
    /// When updates fall due.
    pub(crate) schedule: buoy_base::schedule::UpdateSchedule,
    /// The learner, for the reports the stepping thread sends itself.
    pub(crate) client: crate::follower::PolicyGrpc,
    /// The runtime those calls run on.
    pub(crate) runtime: tokio::runtime::Handle,
}

impl Lockstep {
    /// Waits until every row handed to the insert task (`handed` in all) is acknowledged,
    /// then reports it to the learner, retrying until the learner takes it. False on a stop.
    fn settle(&mut self, handed: u64, id: u64, shared: &Shared) -> bool {
        while shared.inserted.load(Ordering::Relaxed) < handed {
            if shared.stop.is_triggered() {
                return false;
            }
            std::thread::sleep(std::time::Duration::from_micros(100));
        }
        while !self
            .runtime
            .block_on(crate::reporter::report_once(&mut self.client, id, shared))
        {
            if shared.stop.is_triggered() {
                return false;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        true
    }

    /// Waits for the policy of exactly the updates due after `steps` steps and adopts it.
    /// Ok(false) on a stop.
    fn adopt_due(
        &self,
        steps: u64,
        weights: &mut watch::Receiver<Option<Arc<wire::PolicyWeights>>>,
        agent: &mut ActorAgent,
        (dim, id): (usize, u64),
        shared: &Shared,
    ) -> Result<bool, ActorError> {
        let due = self.schedule.updates_due(steps);
        if due == 0 {
            agent.follower.adopt(weights, dim, id, shared)?;
            return Ok(true);
        }
        loop {
            let w = self.runtime.block_on(async {
                tokio::time::timeout(
                    std::time::Duration::from_millis(100),
                    weights.wait_for(|w| w.as_ref().is_some_and(|w| w.updates >= due)),
                )
                .await
                .ok()
                .and_then(Result::ok)
                .and_then(|w| w.clone())
            });
            match w {
                Some(w) if w.updates == due => {
                    agent.follower.load(&w, dim, id, shared)?;
                    return Ok(true);
                }
                Some(w) => {
                    return Err(ActorError::Lockstep {
                        due,
                        got: w.updates,
                    });
                }
                None if shared.stop.is_triggered() => return Ok(false),
                None => {}
            }
        }
    }
}

/// The stepping loop (runs on its own thread) until a stop, the step budget, or the insert
/// task ending; returns why it stopped. With `lockstep`, every step waits for the learner as
/// [`Lockstep`] says.
pub(crate) fn step_loop(
    cfg: ActorConfig,
    env_cfg: Arc<EnvConfig>,
    mut weights: watch::Receiver<Option<Arc<wire::PolicyWeights>>>,
    out: mpsc::Sender<Transitions>,
    shared: Arc<Shared>,
    mut lockstep: Option<Lockstep>,
) -> Result<StopReason, ActorError> {
    buoy_model::flush_denormals_to_zero();
    let worlds = cfg.worlds()?;
    let seed = cfg.seed.wrapping_add(cfg.actor_id);
    let specs: Vec<(Mode, u64)> = (0..cfg.envs)
        .map(|i| (worlds[i % worlds.len()], VecEnv::env_seed(seed, i)))
        .collect();
    let envs = VecEnv::with_seeds(env_cfg.clone(), &specs, cfg.env_threads)?;
    let n = envs.len() as u64;
    let dim = env_cfg.policy_obs_dim();
    let mut runner = EpisodeRunner::new(envs);
    let spec = ActionSpec::from(env_cfg.action_space);
    let new_batch = || {
        let mut b = Transitions::new(dim, spec);
        b.actor_id = cfg.actor_id;
        b
    };
    let teacher = match cfg.teacher()? {
        Some(t) => (0..t.lanes)
            .map(|lane| {
                t.kind
                    .build(&env_cfg, VecEnv::env_seed(seed ^ 0x7EAC, lane), t.horizon)
            })
            .collect::<Result<Vec<_>, _>>()?,
        None => Vec::new(),
    };
    let teach_until = cfg.teacher()?.and_then(|t| t.steps);
    let mut agent = ActorAgent {
        teacher,
        teach_until,
        follower: Follower::default(),
        greedy: cfg.greedy,
        rng: rand_pcg::Pcg64::seed_from_u64(
            cfg.seed ^ cfg.actor_id.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xAC70,
        ),
        adder: NStepAdder::new(cfg.returns, cfg.envs),
        batch: new_batch(),
        version: 0,
        env_cfg: env_cfg.clone(),
        shared: shared.clone(),
    };
    let budget_spent = || {
        cfg.max_env_steps
            .is_some_and(|m| shared.env_steps.load(Ordering::Relaxed) >= m)
    };
    let mut handed = 0u64;
    while !shared.stop.is_triggered() {
        if budget_spent() {
            shared.stop.trigger();
            break;
        }
        match &lockstep {
            Some(l) => {
                let steps = shared.env_steps.load(Ordering::Relaxed);
                if !l.adopt_due(
                    steps,
                    &mut weights,
                    &mut agent,
                    (dim, cfg.actor_id),
                    &shared,
                )? {
                    break;
                }
            }
            None => agent
                .follower
                .adopt(&mut weights, dim, cfg.actor_id, &shared)?,
        }
        agent.version = shared.policy_version.load(Ordering::Relaxed);
        runner.step(&mut agent)?;
        shared.env_steps.fetch_add(n, Ordering::Relaxed);
        shared.unreported_steps.fetch_add(n, Ordering::Relaxed);
        if lockstep.is_some() || agent.batch.rows() >= cfg.insert_rows {
            let mut full = std::mem::replace(&mut agent.batch, new_batch());
            full.policy_version = agent.version;
            handed += full.rows() as u64;
            if full.rows() > 0 && !hand_over(&out, full, &shared) {
                return Ok(StopReason::InsertStreamEnded);
            }
        }
        if let Some(l) = lockstep.as_mut()
            && !l.settle(handed, cfg.actor_id, &shared)
        {
            break;
        }
    }
    if agent.batch.rows() > 0 {
        agent.batch.policy_version = shared.policy_version.load(Ordering::Relaxed);
        let _ = out.try_send(agent.batch);
    }
    Ok(if shared.learner_done.load(Ordering::Relaxed) {
        StopReason::LearnerFinished
    } else if let Some(limit) = cfg.max_env_steps.filter(|_| budget_spent()) {
        StopReason::MaxEnvSteps { limit }
    } else {
        StopReason::Shutdown
    })
}
