//! The SAC agent: networks, optimisers, and one update — discrete SAC over a categorical head
//! ([`discrete`]), or continuous SAC over the disc ([`continuous`]), as the policy's head
//! says, computed by the fused engine ([`fused`]) or candle's autograd.

pub mod continuous;
pub mod discrete;
pub mod fused;
pub mod threads;

use std::collections::HashMap;

use buoy_model::weights::{decode_tensors, encode_tensors, from_safetensors, load_into};
use buoy_model::{
    MlpConfig, PolicyHead, PolicyNet, TwinQ, default_input_scale, is_trainable, set_input_scale,
};
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use serde::{Deserialize, Serialize};

use buoy_base::InvalidSetting;

use crate::adam::{Adam, AdamParams, AdamState};
use crate::losses;

/// Every hyperparameter of the learner, one line each.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// Discount γ (paper: 0.99).
    pub gamma: f64,
    /// Rewards per transition: n-step returns Σ_{j<n} γ^j r_{t+j} bootstrapped with γ^n
    /// (fewer steps where an episode ends first), written by the actors' adders (paper: 1).
    pub n_step: u32,
    /// Adam learning rate of actor, critics and temperature (paper: 1e-4).
    pub lr: f64,
    /// When set, the learning rate falls linearly from `lr` to this over the run's budget
    /// (none: constant, the paper's).
    pub lr_end: Option<f64>,
    /// When set, the policy that is evaluated, kept as the best and exported is an
    /// exponential moving average of the trained policy's weights with this factor per update
    /// (Polyak averaging, as the target critics are); actors still act with the trained
    /// policy. None: the trained policy itself (the paper's).
    pub policy_average: Option<f64>,
    /// Adam ε.
    pub adam_eps: f64,
    /// Transitions per update (paper: 64).
    pub batch_size: usize,
    /// Discrete actions: the target entropy as a fraction of the uniform policy's, log 5.
    pub target_entropy_ratio: f64,
    /// The target entropy H̄ in nats, when set; none: `target_entropy_ratio` × log 5 for
    /// discrete actions, −dim A (−2) for continuous ones.
    pub target_entropy: Option<f64>,
    /// Continuous actions: the weight λ of the temporal smoothness term on the actor,
    /// λ · mean ‖ā(s) − ā(s′)‖² with ā the greedy action (CAPS' temporal term, squared); 0:
    /// off.
    pub smooth_temporal: f64,
    /// Seed of the networks' initial weights and of the update's draws (the continuous
    /// actor's noise): one seed, one run.
    pub seed: u64,
    /// Polyak factor of the target critics per update (1 = hard copy).
    pub tau: f64,
    /// Initial temperature α.
    pub initial_alpha: f64,
    /// Learn α (else it stays at `initial_alpha`).
    pub autotune_alpha: bool,
    /// Hidden widths of the policy and of each critic.
    pub hidden: Vec<usize>,
    /// Clip each network's global gradient norm to this (none: no clipping).
    pub max_grad_norm: Option<f64>,
    /// Scale velocities by 1/v_max at the networks' input (see `buoy_model::default_input_scale`).
    /// Off by default: in Env1 the robot never moves, so the amplified robot-velocity inputs
    /// reach untrained weights on the paths (π₁ reached ≤ 0.05 in 1 of 3 runs with it, 3 of 3
    /// without), and π₂ learns as fast without it.
    pub scale_inputs: bool,
    /// "Revisiting Discrete SAC": the actor maximises the mean of the twin Q instead of the min.
    pub avg_q_actor: bool,
    /// Threads of one update: 1 runs it in sequence; 2 runs its two halves side by side
    /// (the critics' forward pass beside the target's; then the critics' step beside the
    /// actor's and the temperature's), which gives the same result. More are not used.
    pub threads: usize,
    /// How an update is computed: `fused` (the default: [`fused`], forward and
    /// backward passes written out over the parameters, reused buffers, in-place steps) or
    /// `autograd` (candle's tensor ops and autograd; the reference the fused update is
    /// tested against, and the path for devices other than the CPU).
    pub engine: UpdateEngine,
    /// Discrete actions: a scripted controller (a `ControllerKind` name, e.g. `mpc17`) whose
    /// action in every sampled state the actor is also cloned towards: the actor's loss gains
    /// `bc_weight` · mean −log π(a_teacher | s). None: off (SAC alone).
    pub bc_teacher: Option<String>,
    /// The cloning term's weight λ (with `bc_teacher`).
    pub bc_weight: f64,
    /// The teacher's planning horizon (none: its default).
    pub bc_horizon: Option<usize>,
}

/// How an update is computed (see [`SacConfig::engine`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UpdateEngine {
    /// Hand-written passes over the parameters in place.
    #[default]
    Fused,
    /// candle's tensor ops and autograd.
    Autograd,
}

impl SacConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        let bad = |key: &'static str, problem: String| Err(InvalidSetting::new(key, problem));
        if let Some(name) = &self.bc_teacher {
            if name
                .parse::<buoy_sim::controllers::ControllerKind>()
                .is_err()
            {
                return bad(
                    "sac.bc_teacher",
                    format!("must be a controller, got {name:?}"),
                );
            }
            if self.engine != UpdateEngine::Fused {
                return bad("sac.bc_teacher", "needs sac.engine = \"fused\"".into());
            }
            if !(self.bc_weight > 0.0 && self.bc_weight.is_finite()) {
                return bad(
                    "sac.bc_weight",
                    format!("must be positive, got {}", self.bc_weight),
                );
            }
        }
        if !(self.gamma > 0.0 && self.gamma < 1.0) {
            return bad(
                "sac.gamma",
                format!("must be in (0, 1), got {}", self.gamma),
            );
        }
        if !(1..=buoy_proto::MAX_RETURN_STEPS).contains(&self.n_step) {
            return bad(
                "sac.n_step",
                format!(
                    "must be in 1..={}, got {}",
                    buoy_proto::MAX_RETURN_STEPS,
                    self.n_step
                ),
            );
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return bad("sac.lr", format!("must be positive, got {}", self.lr));
        }
        if let Some(end) = self.lr_end
            && !(end > 0.0 && end.is_finite())
        {
            return bad("sac.lr_end", format!("must be positive, got {end}"));
        }
        if let Some(tau) = self.policy_average
            && !(tau > 0.0 && tau <= 1.0)
        {
            return bad(
                "sac.policy_average",
                format!("must be in (0, 1], got {tau}"),
            );
        }
        if !(self.adam_eps > 0.0 && self.adam_eps.is_finite()) {
            return bad(
                "sac.adam_eps",
                format!("must be positive, got {}", self.adam_eps),
            );
        }
        if self.batch_size == 0 {
            return bad("sac.batch_size", "must be at least 1".into());
        }
        if !(self.target_entropy_ratio >= 0.0 && self.target_entropy_ratio <= 1.0) {
            return bad(
                "sac.target_entropy_ratio",
                format!("must be in [0, 1], got {}", self.target_entropy_ratio),
            );
        }
        if let Some(h) = self.target_entropy
            && !h.is_finite()
        {
            return bad("sac.target_entropy", format!("must be finite, got {h}"));
        }
        if !(self.smooth_temporal >= 0.0 && self.smooth_temporal.is_finite()) {
            return bad(
                "sac.smooth_temporal",
                format!("must be finite and >= 0, got {}", self.smooth_temporal),
            );
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad("sac.tau", format!("must be in (0, 1], got {}", self.tau));
        }
        if !(self.initial_alpha > 0.0 && self.initial_alpha.is_finite()) {
            return bad(
                "sac.initial_alpha",
                format!("must be positive, got {}", self.initial_alpha),
            );
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad(
                "sac.hidden",
                format!("widths must be >= 1, got {:?}", self.hidden),
            );
        }
        if let Some(c) = self.max_grad_norm
            && !(c > 0.0 && c.is_finite())
        {
            return bad("sac.max_grad_norm", format!("must be positive, got {c}"));
        }
        if !(1..=2).contains(&self.threads) {
            return bad(
                "sac.threads",
                format!("must be 1 or 2, got {}", self.threads),
            );
        }
        Ok(())
    }
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            gamma: 0.99,
            n_step: 1,
            lr: 1e-4,
            lr_end: None,
            policy_average: None,
            adam_eps: 1e-8,
            batch_size: 64,
            target_entropy_ratio: 0.3,
            target_entropy: None,
            smooth_temporal: 0.0,
            seed: 0,
            tau: 0.005,
            initial_alpha: 0.2,
            autotune_alpha: true,
            hidden: vec![256, 256],
            max_grad_norm: None,
            scale_inputs: false,
            avg_q_actor: false,
            threads: 2,
            engine: UpdateEngine::Fused,
            bc_teacher: None,
            bc_weight: 1.0,
            bc_horizon: None,
        }
    }
}

/// A batch for one update. `obs`/`next_obs`: `[B, obs_dim]` f32; `actions`: `[B]` u32
/// (discrete) or `[B, d]` f32 (continuous); `rewards`, `discount`: `[B]` f32.
#[derive(Clone, Debug)]
pub struct SacBatch {
    /// Observations.
    pub obs: Tensor,
    /// Actions taken.
    pub actions: Tensor,
    /// Rewards.
    pub rewards: Tensor,
    /// Next observations (final observations on truncation; k steps on for a k-step row).
    pub next_obs: Tensor,
    /// The factor on V(s′) in the critic target: γ^k for a k-step row, 0 where the episode
    /// terminated (never for this task; truncation bootstraps).
    pub discount: Tensor,
    /// Prioritized replay's importance weights, `[B]` (none: all 1).
    pub weights: Option<Tensor>,
}

impl SacBatch {
    /// A batch of sampled transitions: each row bootstraps with γ^k, k its step count
    /// ([`losses::bootstrap_discounts`]).
    pub fn from_transitions(
        t: &buoy_proto::Transitions,
        gamma: f64,
        device: &Device,
    ) -> candle_core::Result<Self> {
        let rows = t.rows();
        let discount = losses::bootstrap_discounts(gamma, &t.terminated, &t.steps);
        let actions = match t.action_dim {
            0 => Tensor::from_slice(&t.action, rows, device)?,
            d => Tensor::from_slice(&t.continuous_action, (rows, d), device)?,
        };
        Ok(Self {
            obs: Tensor::from_slice(&t.obs, (rows, t.obs_dim), device)?,
            actions,
            rewards: Tensor::from_slice(&t.reward, rows, device)?,
            next_obs: Tensor::from_slice(&t.next_obs, (rows, t.obs_dim), device)?,
            discount: Tensor::from_vec(discount, rows, device)?,
            weights: None,
        })
    }

    /// The batch with importance weights (one per row) on the critic loss.
    pub fn with_weights(mut self, weights: &[f32]) -> candle_core::Result<Self> {
        self.weights = Some(Tensor::from_slice(
            weights,
            weights.len(),
            self.rewards.device(),
        )?);
        Ok(self)
    }
}

/// What one update measured.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct UpdateStats {
    /// Critic 1 loss.
    pub q1_loss: f32,
    /// Critic 2 loss.
    pub q2_loss: f32,
    /// Actor loss.
    pub policy_loss: f32,
    /// Temperature loss.
    pub alpha_loss: f32,
    /// α after the update.
    pub alpha: f32,
    /// Mean policy entropy on the batch (continuous: −mean log π of the drawn actions).
    pub entropy: f32,
    /// The smoothness term's value (0 when off or discrete).
    #[serde(default)]
    pub smoothness: f32,
}

/// Soft actor-critic: the networks, their optimisers and the update (the learner process
/// trains one; "agent" names only the simulator's acting trait, `buoy_sim::Agent`). One `VarMap`
/// per optimiser group; the target critics have their own.
pub struct Sac {
    cfg: SacConfig,
    head: PolicyHead,
    device: Device,
    actor_vars: VarMap,
    critic_vars: VarMap,
    target_vars: VarMap,
    policy: PolicyNet,
    critics: TwinQ,
    targets: TwinQ,
    log_alpha: Var,
    actor_opt: Adam,
    critic_opt: Adam,
    alpha_opt: Adam,
    target_entropy: f64,
    updates: u64,
    /// The second thread of an update (`threads` 2).
    pool: Option<std::sync::Arc<threads::UpdateThreads>>,
    /// What runs an update: the fused engine for the head, or candle's autograd.
    engine: Engine,
    /// The averaged policy (`policy_average`): its weights, under the policy's names.
    average: Option<(VarMap, PolicyNet)>,
}

impl std::fmt::Debug for Sac {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sac")
            .field("cfg", &self.cfg)
            .field("head", &self.head)
            .field("updates", &self.updates)
            .finish()
    }
}

impl Sac {
    /// A fresh agent for observations of `obs_dim` and a policy with `head` (the paper's five
    /// actions, or a Gaussian over the continuous command), on the CPU; its initial weights are
    /// drawn from `cfg.seed` ([`buoy_model::init`]).
    pub fn new(cfg: SacConfig, obs_dim: usize, head: PolicyHead) -> candle_core::Result<Self> {
        let device = Device::Cpu;
        let Networks {
            actor_vars,
            critic_vars,
            target_vars,
            policy,
            critics,
            targets,
        } = Networks::new(&cfg, obs_dim, head, &device)?;
        let log_alpha = Var::new(cfg.initial_alpha.ln() as f32, &device)?;
        let params = AdamParams {
            lr: cfg.lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: cfg.adam_eps,
            max_grad_norm: cfg.max_grad_norm,
        };
        let actor_opt = Adam::new(trainable(&actor_vars)?, params);
        let critic_opt = Adam::new(trainable(&critic_vars)?, params);
        let alpha_opt = Adam::new(
            vec![("log_alpha".into(), log_alpha.clone())],
            AdamParams {
                max_grad_norm: None,
                ..params
            },
        );
        let target_entropy = cfg.target_entropy.unwrap_or(match head {
            PolicyHead::Categorical(n) => cfg.target_entropy_ratio * (n as f64).ln(),
            PolicyHead::Gaussian(d) => -(d as f64),
        });
        let pool = if cfg.threads >= 2 {
            Some(std::sync::Arc::new(
                threads::UpdateThreads::new("sac-update", buoy_model::flush_denormals_to_zero)
                    .map_err(|e| candle_core::Error::Msg(format!("update threads: {e}")))?,
            ))
        } else {
            None
        };
        let engine = Engine::new(
            &cfg,
            head,
            [&actor_vars, &critic_vars, &target_vars],
            &actor_opt,
            &critic_opt,
        )?;
        let average = match cfg.policy_average {
            Some(_) => {
                let vars = VarMap::new();
                let sizes = MlpConfig {
                    input: obs_dim,
                    hidden: cfg.hidden.clone(),
                    output: head.outputs(),
                };
                let net =
                    PolicyNet::new(&sizes, VarBuilder::from_varmap(&vars, DType::F32, &device))
                        .map_err(m)?;
                polyak(&actor_vars, &vars, 1.0)?;
                Some((vars, net))
            }
            None => None,
        };
        let agent = Self {
            cfg,
            head,
            device,
            actor_vars,
            critic_vars,
            target_vars,
            policy,
            critics,
            targets,
            log_alpha,
            actor_opt,
            critic_opt,
            alpha_opt,
            target_entropy,
            updates: 0,
            pool,
            engine,
            average,
        };
        polyak(&agent.critic_vars, &agent.target_vars, 1.0)?;
        Ok(agent)
    }

    /// What the policy's outputs mean (and so which update runs).
    pub fn head(&self) -> PolicyHead {
        self.head
    }

    /// The device tensors live on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The policy network.
    pub fn policy(&self) -> &PolicyNet {
        &self.policy
    }

    /// The online critics.
    pub fn critics(&self) -> &TwinQ {
        &self.critics
    }

    /// The critics' variables.
    pub fn critic_vars(&self) -> &VarMap {
        &self.critic_vars
    }

    /// The target critics' variables (each a Polyak average of its critic's).
    pub fn target_vars(&self) -> &VarMap {
        &self.target_vars
    }

    /// The policy's variables (what actors receive).
    pub fn actor_vars(&self) -> &VarMap {
        &self.actor_vars
    }

    /// Updates done.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The temperature α.
    pub fn alpha(&self) -> candle_core::Result<f64> {
        Ok(f64::from(
            self.log_alpha.as_tensor().exp()?.to_scalar::<f32>()?,
        ))
    }

    /// The policy that is evaluated, kept as the best and exported: the averaged one with
    /// `policy_average`, else the trained one.
    pub fn evaluation_policy(&self) -> &PolicyNet {
        self.average.as_ref().map_or(&self.policy, |(_, net)| net)
    }

    /// [`Self::evaluation_policy`]'s weights as safetensors bytes tagged with `version`.
    pub fn evaluation_safetensors(&self, version: u64) -> Result<Vec<u8>, buoy_model::ModelError> {
        let vars = self.average.as_ref().map_or(&self.actor_vars, |(v, _)| v);
        buoy_model::weights::policy_safetensors(vars, version, self.head)
    }

    /// Sets the learning rate for how far the run is (`progress` 0 to 1): `lr` falling
    /// linearly to `lr_end` when that is set, else `lr`.
    pub fn schedule(&mut self, progress: f64) {
        let Some(end) = self.cfg.lr_end else { return };
        let lr = self.cfg.lr + (end - self.cfg.lr) * progress.clamp(0.0, 1.0);
        for opt in [
            &mut self.actor_opt,
            &mut self.critic_opt,
            &mut self.alpha_opt,
        ] {
            opt.set_lr(lr);
        }
    }

    /// The averaged policy's step after an update.
    fn average_policy(&self) -> candle_core::Result<()> {
        match (&self.average, self.cfg.policy_average) {
            (Some((vars, _)), Some(tau)) => polyak(&self.actor_vars, vars, tau),
            _ => Ok(()),
        }
    }

    /// One update of critics, actor, temperature and targets.
    pub fn update(&mut self, b: &SacBatch) -> candle_core::Result<UpdateStats> {
        self.update_with_td(b).map(|(stats, _)| stats)
    }

    /// [`update`](Self::update), also returning each row's TD error before the step: the
    /// larger of the two critics' |Q(s, a) − y| (what prioritized replay's priorities are).
    ///
    /// Every engine runs the same phases for its head ([`discrete`], [`continuous`]); the
    /// continuous update's draws are a function of (seed, update number) alone.
    pub fn update_with_td(&mut self, b: &SacBatch) -> candle_core::Result<(UpdateStats, Vec<f32>)> {
        self.update_taught(b, &[])
    }

    /// [`update_with_td`](Self::update_with_td) with a teacher's action for every row of `b`
    /// (`sac.bc_teacher`): the discrete actor is also cloned towards them, with weight
    /// `sac.bc_weight`. Empty: SAC alone. The fused discrete engine only.
    pub fn update_taught(
        &mut self,
        b: &SacBatch,
        teacher: &[u32],
    ) -> candle_core::Result<(UpdateStats, Vec<f32>)> {
        if !teacher.is_empty() && !matches!(self.engine, Engine::Fused(_)) {
            return Err(candle_core::Error::Msg(
                "behaviour cloning (sac.bc_teacher) needs discrete actions and sac.engine = \"fused\""
                    .into(),
            ));
        }
        let alpha = self.alpha()?;
        let noise = match self.head {
            PolicyHead::Gaussian(d) => {
                continuous::update_noise(self.cfg.seed, self.updates, b.rewards.dim(0)?, d)
            }
            PolicyHead::Categorical(_) => Vec::new(),
        };
        let out = match self.engine {
            Engine::Autograd => match self.head {
                PolicyHead::Categorical(_) => self.autograd_discrete(b, alpha)?,
                PolicyHead::Gaussian(d) => self.autograd_continuous(b, d, &noise, alpha)?,
            },
            Engine::Fused(_) | Engine::FusedContinuous(_) => {
                let mut host = fused::HostBatch::of(b)?;
                host.teacher = teacher.to_vec();
                let step = fused::Step {
                    cfg: &self.cfg,
                    critic_opt: &mut self.critic_opt,
                    actor_opt: &mut self.actor_opt,
                    alpha_opt: &mut self.alpha_opt,
                    log_alpha: &self.log_alpha,
                    alpha: alpha as f32,
                    target_entropy: self.target_entropy as f32,
                    pool: self.pool.as_deref(),
                    noise: &noise,
                };
                match &mut self.engine {
                    Engine::Fused(e) => e.run(step, &host)?,
                    Engine::FusedContinuous(e) => e.run(step, &host)?,
                    Engine::Autograd => unreachable!("matched above"),
                }
            }
        };
        self.updates += 1;
        self.average_policy()?;
        Ok(out)
    }
}

/// An agent's networks and the variable maps they live in (one per optimiser group; the
/// target critics have their own).
struct Networks {
    actor_vars: VarMap,
    critic_vars: VarMap,
    target_vars: VarMap,
    policy: PolicyNet,
    critics: TwinQ,
    targets: TwinQ,
}

impl Networks {
    /// The policy (`head.outputs()` wide) and the twin critics and their targets for `head`,
    /// initial weights drawn from `cfg.seed`, input scales set when `cfg.scale_inputs`.
    fn new(
        cfg: &SacConfig,
        obs_dim: usize,
        head: PolicyHead,
        device: &Device,
    ) -> candle_core::Result<Self> {
        let net = MlpConfig {
            input: obs_dim,
            hidden: cfg.hidden.clone(),
            output: head.outputs(),
        };
        let critic_net = MlpConfig {
            input: head.critic_input(obs_dim),
            hidden: cfg.hidden.clone(),
            output: head.critic_output(),
        };
        let to_candle = |e: buoy_model::ModelError| candle_core::Error::Msg(e.to_string());
        let (actor_vars, critic_vars, target_vars) = (VarMap::new(), VarMap::new(), VarMap::new());
        let vb = |vars: &VarMap| VarBuilder::from_varmap(vars, DType::F32, device);
        let policy = PolicyNet::new(&net, vb(&actor_vars)).map_err(to_candle)?;
        let critics = TwinQ::new(&critic_net, vb(&critic_vars)).map_err(to_candle)?;
        let targets = TwinQ::new(&critic_net, vb(&target_vars)).map_err(to_candle)?;
        for vars in [&actor_vars, &critic_vars] {
            buoy_model::init::seed_weights(vars, cfg.seed).map_err(to_candle)?;
        }
        if cfg.scale_inputs {
            let scale = default_input_scale(obs_dim);
            let critic_scale = default_input_scale(head.critic_input(obs_dim));
            set_input_scale(&actor_vars, &scale).map_err(to_candle)?;
            for vars in [&critic_vars, &target_vars] {
                set_input_scale(vars, &critic_scale).map_err(to_candle)?;
            }
        }
        Ok(Self {
            actor_vars,
            critic_vars,
            target_vars,
            policy,
            critics,
            targets,
        })
    }
}

/// What runs an agent's updates: one of the fused engines, which compute the gradients of the
/// loss written out by hand ([`fused`]), or candle's autograd over the networks (the reference
/// the fused engines are tested against, [`discrete`] and [`continuous`]).
enum Engine {
    /// candle's autograd (`engine = "autograd"`).
    Autograd,
    /// The fused discrete update (`engine = "fused"`, a categorical head).
    Fused(Box<fused::FusedUpdate>),
    /// The fused continuous update (`engine = "fused"`, a Gaussian head).
    FusedContinuous(Box<fused::continuous::FusedContinuous>),
}

impl Engine {
    /// The engine `cfg.engine` asks for, for `head`, over the actor, critic and target maps.
    fn new(
        cfg: &SacConfig,
        head: PolicyHead,
        vars: [&VarMap; 3],
        actor_opt: &Adam,
        critic_opt: &Adam,
    ) -> candle_core::Result<Self> {
        if cfg.engine == UpdateEngine::Autograd {
            return Ok(Self::Autograd);
        }
        let nets = fused::Nets::new(vars, actor_opt, critic_opt)?;
        Ok(match head {
            PolicyHead::Categorical(_) => Self::Fused(Box::new(fused::FusedUpdate::new(nets))),
            PolicyHead::Gaussian(d) => {
                Self::FusedContinuous(Box::new(fused::continuous::FusedContinuous::new(d, nets)))
            }
        })
    }
}

/// Everything needed to continue training exactly: the four networks' weights, the three
/// optimisers' moments and steps, log α and the update count, as safetensors bytes.
#[derive(Clone, Debug)]
pub struct AgentState {
    /// Policy weights (`buoy-weights-v1`, carrying the policy version).
    pub policy: Vec<u8>,
    /// Online critics.
    pub critics: Vec<u8>,
    /// Target critics.
    pub targets: Vec<u8>,
    /// Optimiser moments, with steps, log α and the update count in the metadata.
    pub optim: Vec<u8>,
}

const OPT_GROUPS: [&str; 3] = ["actor", "critic", "alpha"];

impl Sac {
    /// The policy's weights as safetensors bytes tagged with `version` and its head (what
    /// actors load).
    pub fn policy_safetensors(&self, version: u64) -> Result<Vec<u8>, buoy_model::ModelError> {
        self.policy_safetensors_as(version, buoy_model::weights::WireDtype::F32)
    }

    /// [`Sac::policy_safetensors`] with the values stored as `dtype` (what is published).
    pub fn policy_safetensors_as(
        &self,
        version: u64,
        dtype: buoy_model::weights::WireDtype,
    ) -> Result<Vec<u8>, buoy_model::ModelError> {
        buoy_model::weights::policy_safetensors_as(&self.actor_vars, version, self.head, dtype)
    }

    /// The state to checkpoint; `version` tags the policy weights.
    pub fn state(&self, version: u64) -> Result<AgentState, buoy_model::ModelError> {
        let mut tensors = Vec::new();
        let mut meta = HashMap::from([
            ("format".to_string(), "buoy-sac-optim-v1".to_string()),
            ("updates".to_string(), self.updates.to_string()),
            ("log_alpha".to_string(), {
                let la: f32 = self.log_alpha.as_tensor().to_scalar()?;
                la.to_bits().to_string()
            }),
        ]);
        for (group, opt) in
            OPT_GROUPS
                .iter()
                .zip([&self.actor_opt, &self.critic_opt, &self.alpha_opt])
        {
            let st = opt.state();
            meta.insert(format!("{group}.step"), st.step.to_string());
            for (name, m, v) in st.moments {
                let n = m.len();
                tensors.push((
                    format!("{group}/m/{name}"),
                    Tensor::from_vec(m, n, &self.device)?,
                ));
                tensors.push((
                    format!("{group}/v/{name}"),
                    Tensor::from_vec(v, n, &self.device)?,
                ));
            }
        }
        if let Some((vars, _)) = &self.average {
            let data = vars
                .data()
                .lock()
                .map_err(|_| buoy_model::ModelError::Weights("poisoned".into()))?;
            for (name, var) in data.iter() {
                tensors.push((format!("average/{name}"), var.as_tensor().clone()));
            }
        }
        Ok(AgentState {
            policy: self.policy_safetensors(version)?,
            critics: buoy_model::weights::to_safetensors(&self.critic_vars, "", version)?,
            targets: buoy_model::weights::to_safetensors(&self.target_vars, "", version)?,
            optim: encode_tensors(&tensors, meta)?,
        })
    }

    /// An agent continuing from `state` (saved with the same `cfg` sizes and head). Any
    /// missing, mis-shaped or non-finite tensor is an error.
    pub fn restore(
        cfg: SacConfig,
        obs_dim: usize,
        head: PolicyHead,
        state: &AgentState,
    ) -> Result<Self, buoy_model::ModelError> {
        let bad = |m: String| buoy_model::ModelError::Weights(m);
        let mut agent = Self::new(cfg, obs_dim, head)?;
        let dev = agent.device.clone();
        load_into(
            &agent.actor_vars,
            "",
            &from_safetensors(&state.policy, &dev)?,
        )?;
        load_into(
            &agent.critic_vars,
            "",
            &from_safetensors(&state.critics, &dev)?,
        )?;
        load_into(
            &agent.target_vars,
            "",
            &from_safetensors(&state.targets, &dev)?,
        )?;
        let (tensors, meta) = decode_tensors(&state.optim, &dev)?;
        if meta.get("format").map(String::as_str) != Some("buoy-sac-optim-v1") {
            return Err(bad("optimiser state: not buoy-sac-optim-v1".into()));
        }
        let num = |k: &str| -> Result<u64, buoy_model::ModelError> {
            meta.get(k)
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| bad(format!("optimiser state: missing {k}")))
        };
        agent.updates = num("updates")?;
        let log_alpha = f32::from_bits(num("log_alpha")? as u32);
        if !log_alpha.is_finite() {
            return Err(bad("optimiser state: non-finite log_alpha".into()));
        }
        agent.log_alpha.set(&Tensor::new(log_alpha, &dev)?)?;
        let vec_of = |k: &str| -> Result<Vec<f32>, buoy_model::ModelError> {
            Ok(tensors
                .get(k)
                .ok_or_else(|| bad(format!("optimiser state: missing {k}")))?
                .flatten_all()?
                .to_vec1::<f32>()?)
        };
        // The averaged policy continues from where it was; a checkpoint without one (saved
        // before `policy_average` was set) starts it at the restored policy.
        if let Some((vars, _)) = &agent.average {
            polyak(&agent.actor_vars, vars, 1.0)?;
            let data = vars.data().lock().map_err(|_| bad("poisoned".into()))?;
            for (name, var) in data.iter() {
                if let Some(t) = tensors.get(&format!("average/{name}")) {
                    if t.shape() != var.shape() {
                        return Err(bad(format!(
                            "optimiser state: average/{name} has the wrong shape"
                        )));
                    }
                    var.set(t)?;
                }
            }
        }
        for (group, opt) in OPT_GROUPS.iter().zip([
            &mut agent.actor_opt,
            &mut agent.critic_opt,
            &mut agent.alpha_opt,
        ]) {
            let names: Vec<String> = opt.state().moments.into_iter().map(|(n, _, _)| n).collect();
            let mut moments = Vec::with_capacity(names.len());
            for name in names {
                let m = vec_of(&format!("{group}/m/{name}"))?;
                let v = vec_of(&format!("{group}/v/{name}"))?;
                moments.push((name, m, v));
            }
            opt.load_state(&AdamState {
                step: num(&format!("{group}.step"))?,
                moments,
            })?;
        }
        Ok(agent)
    }

    /// The config.
    pub fn config(&self) -> &SacConfig {
        &self.cfg
    }
}

/// target ← τ·critic + (1 − τ)·target, variable by variable (same names in both maps), each
/// target rewritten in place.
pub(crate) fn polyak(
    critic_vars: &VarMap,
    target_vars: &VarMap,
    tau: f64,
) -> candle_core::Result<()> {
    let critics = critic_vars
        .data()
        .lock()
        .map_err(|_| candle_core::Error::Msg("poisoned".into()))?;
    let targets = target_vars
        .data()
        .lock()
        .map_err(|_| candle_core::Error::Msg("poisoned".into()))?;
    let tau = tau as f32;
    for (name, target) in targets.iter() {
        let critic = critics
            .get(name)
            .ok_or_else(|| candle_core::Error::Msg(format!("no critic var {name}")))?;
        polyak_var(critic, target, tau)?;
    }
    Ok(())
}

/// One target variable's Polyak step towards its critic's, t ← t + τ (c − t), in place; τ = 1
/// copies the critic's. O(values).
pub(crate) fn polyak_var(critic: &Var, target: &Var, tau: f32) -> candle_core::Result<()> {
    if tau == 1.0 {
        return target.set(critic.as_tensor());
    }
    // The critic's values read where they lie, the target's rewritten where they lie.
    crate::kernels::with_values(critic.as_tensor(), |c| {
        crate::kernels::rewrite(target.as_tensor(), |t| {
            for (t, c) in t.iter_mut().zip(c) {
                *t += tau * (c - *t);
            }
        })
    })?
}

/// The trainable variables of `vars` with their names.
fn trainable(vars: &VarMap) -> candle_core::Result<Vec<(String, Var)>> {
    Ok(vars
        .data()
        .lock()
        .map_err(|_| candle_core::Error::Msg("poisoned".into()))?
        .iter()
        .filter(|(n, _)| is_trainable(n))
        .map(|(n, v)| (n.clone(), v.clone()))
        .collect())
}

fn m(e: buoy_model::ModelError) -> candle_core::Error {
    candle_core::Error::Msg(e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat(t: &Tensor) -> Vec<f32> {
        t.flatten_all()
            .and_then(|t| t.to_vec1::<f32>())
            .expect("values")
    }

    fn batch(rows: usize) -> SacBatch {
        let dev = Device::Cpu;
        let obs: Vec<f32> = (0..rows * 3).map(|i| (i as f32 * 0.41).sin()).collect();
        SacBatch {
            obs: Tensor::from_vec(obs.clone(), (rows, 3), &dev).expect("obs"),
            next_obs: Tensor::from_vec(obs, (rows, 3), &dev).expect("next"),
            actions: Tensor::from_vec((0..rows as u32).map(|i| i % 5).collect(), rows, &dev)
                .expect("actions"),
            rewards: Tensor::from_vec(vec![1.0f32; rows], rows, &dev).expect("rewards"),
            discount: Tensor::from_vec(vec![0.9f32; rows], rows, &dev).expect("discount"),
            weights: None,
        }
    }

    fn values(vars: &VarMap) -> Vec<(String, Vec<f32>)> {
        let mut v: Vec<_> = vars
            .data()
            .lock()
            .expect("lock")
            .iter()
            .map(|(n, var)| (n.clone(), flat(var.as_tensor())))
            .collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }

    #[test]
    fn the_learning_rate_falls_linearly_to_its_end() {
        let cfg = SacConfig {
            lr: 1e-3,
            lr_end: Some(1e-4),
            hidden: vec![8],
            ..SacConfig::default()
        };
        let mut agent = Sac::new(cfg, 3, PolicyHead::Categorical(5)).expect("agent");
        agent.schedule(0.5);
        for opt in [&agent.actor_opt, &agent.critic_opt, &agent.alpha_opt] {
            assert!((opt.lr() - 5.5e-4).abs() < 1e-12, "{}", opt.lr());
        }
        agent.schedule(2.0);
        assert!((agent.actor_opt.lr() - 1e-4).abs() < 1e-12);
        let mut constant = Sac::new(
            SacConfig {
                lr: 1e-3,
                hidden: vec![8],
                ..SacConfig::default()
            },
            3,
            PolicyHead::Categorical(5),
        )
        .expect("agent");
        constant.schedule(0.5);
        assert_eq!(constant.actor_opt.lr(), 1e-3);
    }

    #[test]
    fn the_averaged_policy_follows_the_trained_one_and_survives_a_checkpoint() {
        let cfg = SacConfig {
            hidden: vec![8],
            policy_average: Some(0.25),
            ..SacConfig::default()
        };
        let mut agent = Sac::new(cfg.clone(), 3, PolicyHead::Categorical(5)).expect("agent");
        let avg = |a: &Sac| values(&a.average.as_ref().expect("averaged").0);
        assert_eq!(
            avg(&agent),
            values(&agent.actor_vars),
            "starts as the policy"
        );
        let before = avg(&agent);
        agent.update(&batch(8)).expect("update");
        let after = values(&agent.actor_vars);
        // average ← 0.25·policy + 0.75·average, weight by weight.
        for (((name, a), (_, old)), (_, new)) in avg(&agent).iter().zip(&before).zip(&after) {
            for ((x, o), n) in a.iter().zip(old).zip(new) {
                assert!((x - (o + 0.25 * (n - o))).abs() < 1e-6, "{name}");
            }
        }
        assert_ne!(avg(&agent), after, "the average lags the trained policy");
        let bytes = agent.evaluation_safetensors(3).expect("bytes");
        let w = from_safetensors(&bytes, &Device::Cpu).expect("decode");
        let (_, w0) = &avg(&agent)[0];
        let name = &avg(&agent)[0].0;
        assert_eq!(
            &flat(&w.tensors[name]),
            w0,
            "the averaged weights are exported"
        );
        let state = agent.state(3).expect("state");
        let restored = Sac::restore(cfg, 3, PolicyHead::Categorical(5), &state).expect("restore");
        assert_eq!(avg(&restored), avg(&agent));
    }

    #[test]
    fn targets_start_as_copies_of_the_critics() {
        let cfg = SacConfig {
            hidden: vec![32, 32],
            ..SacConfig::default()
        };
        let agent = Sac::new(cfg, 3, PolicyHead::Categorical(5)).expect("agent");
        let obs = Tensor::from_vec(
            (0..30).map(|i| (i as f32 * 0.37).sin()).collect::<Vec<_>>(),
            (10, 3),
            &Device::Cpu,
        )
        .expect("obs");
        let (q1, q2) = agent.critics().forward(&obs).expect("q");
        let (t1, t2) = agent.targets.forward(&obs).expect("targets");
        assert_eq!(flat(&q1), flat(&t1));
        assert_eq!(flat(&q2), flat(&t2));
    }
}
