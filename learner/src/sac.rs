//! The discrete-SAC agent: networks, optimisers, and one update that reads top to bottom.

use buoy_model::{MlpConfig, PolicyNet, TwinQ};
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use serde::{Deserialize, Serialize};

use crate::losses;

/// Every hyperparameter of the learner, one line each.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// Discount γ (paper: 0.99).
    pub gamma: f64,
    /// Adam learning rate of actor, critics and temperature (paper: 1e-4).
    pub lr: f64,
    /// Adam ε.
    pub adam_eps: f64,
    /// Transitions per update (paper: 64).
    pub batch_size: usize,
    /// Target entropy as a fraction of the uniform policy's, log 5.
    pub target_entropy_ratio: f64,
    /// Polyak factor of the target critics per update (1 = hard copy).
    pub tau: f64,
    /// Initial temperature α.
    pub initial_alpha: f64,
    /// Learn α (else it stays at `initial_alpha`).
    pub autotune_alpha: bool,
    /// Hidden widths of the policy and of each critic.
    pub hidden: Vec<usize>,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            gamma: 0.99,
            lr: 1e-4,
            adam_eps: 1e-8,
            batch_size: 64,
            target_entropy_ratio: 0.3,
            tau: 0.005,
            initial_alpha: 0.2,
            autotune_alpha: true,
            hidden: vec![256, 256],
        }
    }
}

/// A batch for one update. `obs`/`next_obs`: `[B, obs_dim]` f32; `actions`: `[B]` u32;
/// `rewards`, `terminated` (0/1): `[B]` f32.
#[derive(Clone, Debug)]
pub struct SacBatch {
    /// Observations.
    pub obs: Tensor,
    /// Actions taken.
    pub actions: Tensor,
    /// Rewards.
    pub rewards: Tensor,
    /// Next observations (final observations on truncation).
    pub next_obs: Tensor,
    /// 1 where the episode terminated (never for this task; truncation bootstraps).
    pub terminated: Tensor,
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
    /// Mean policy entropy on the batch.
    pub entropy: f32,
}

/// The agent. One `VarMap` per optimiser group; the target critics have their own.
pub struct SacAgent {
    cfg: SacConfig,
    device: Device,
    actor_vars: VarMap,
    critic_vars: VarMap,
    target_vars: VarMap,
    policy: PolicyNet,
    critics: TwinQ,
    targets: TwinQ,
    log_alpha: Var,
    actor_opt: AdamW,
    critic_opt: AdamW,
    alpha_opt: AdamW,
    target_entropy: f64,
    updates: u64,
}

impl SacAgent {
    /// A fresh agent for observations of `obs_dim` and `actions` actions, on the CPU.
    pub fn new(cfg: SacConfig, obs_dim: usize, actions: usize) -> candle_core::Result<Self> {
        // candle's CPU device cannot be seeded: initial weights differ from run to run.
        let device = Device::Cpu;
        let net = MlpConfig {
            input: obs_dim,
            hidden: cfg.hidden.clone(),
            output: actions,
        };
        let to_candle = |e: buoy_model::ModelError| candle_core::Error::Msg(e.to_string());
        let actor_vars = VarMap::new();
        let critic_vars = VarMap::new();
        let target_vars = VarMap::new();
        let policy = PolicyNet::new(
            &net,
            VarBuilder::from_varmap(&actor_vars, DType::F32, &device),
        )
        .map_err(to_candle)?;
        let critics = TwinQ::new(
            &net,
            VarBuilder::from_varmap(&critic_vars, DType::F32, &device),
        )
        .map_err(to_candle)?;
        let targets = TwinQ::new(
            &net,
            VarBuilder::from_varmap(&target_vars, DType::F32, &device),
        )
        .map_err(to_candle)?;
        let log_alpha = Var::new(cfg.initial_alpha.ln() as f32, &device)?;
        let params = ParamsAdamW {
            lr: cfg.lr,
            eps: cfg.adam_eps,
            weight_decay: 0.0,
            ..ParamsAdamW::default()
        };
        let actor_opt = AdamW::new(actor_vars.all_vars(), params.clone())?;
        let critic_opt = AdamW::new(critic_vars.all_vars(), params.clone())?;
        let alpha_opt = AdamW::new(vec![log_alpha.clone()], params)?;
        let target_entropy = cfg.target_entropy_ratio * (actions as f64).ln();
        let agent = Self {
            cfg,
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
        };
        agent.polyak(1.0)?;
        Ok(agent)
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

    /// The target critics.
    pub fn targets(&self) -> &TwinQ {
        &self.targets
    }

    /// The critics' variables.
    pub fn critic_vars(&self) -> &VarMap {
        &self.critic_vars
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

    /// target ← τ·critic + (1 − τ)·target, variable by variable (same names in both maps).
    fn polyak(&self, tau: f64) -> candle_core::Result<()> {
        let critics = self
            .critic_vars
            .data()
            .lock()
            .map_err(|_| candle_core::Error::Msg("poisoned".into()))?;
        let targets = self
            .target_vars
            .data()
            .lock()
            .map_err(|_| candle_core::Error::Msg("poisoned".into()))?;
        for (name, target) in targets.iter() {
            let critic = critics
                .get(name)
                .ok_or_else(|| candle_core::Error::Msg(format!("no critic var {name}")))?;
            let mixed = ((critic.as_tensor() * tau)? + (target.as_tensor() * (1.0 - tau))?)?;
            target.set(&mixed)?;
        }
        Ok(())
    }

    /// One update of critics, actor, temperature and targets.
    pub fn update(&mut self, b: &SacBatch) -> candle_core::Result<UpdateStats> {
        let alpha = self.alpha()?;

        // Critic target from the target critics and the current policy, held constant.
        let (next_p, next_lp) =
            losses::policy_distribution(&self.policy.logits(&b.next_obs).map_err(m)?)?;
        let (tq1, tq2) = self.targets.forward(&b.next_obs).map_err(m)?;
        let next_v = losses::soft_value(&next_p, &next_lp, &tq1, &tq2, alpha)?;
        let y = losses::critic_target(&b.rewards, &b.terminated, &next_v, self.cfg.gamma)?.detach();

        // Critics.
        let (q1, q2) = self.critics.forward(&b.obs).map_err(m)?;
        let q1_loss = losses::critic_loss(&q1, &b.actions, &y)?;
        let q2_loss = losses::critic_loss(&q2, &b.actions, &y)?;
        self.critic_opt.backward_step(&(&q1_loss + &q2_loss)?)?;

        // Actor, against the critics as they are now, held constant.
        let (p, lp) = losses::policy_distribution(&self.policy.logits(&b.obs).map_err(m)?)?;
        let (q1, q2) = self.critics.forward(&b.obs).map_err(m)?;
        let q_min = q1.minimum(&q2)?.detach();
        let policy_loss = losses::actor_loss(&p, &lp, &q_min, alpha)?;
        self.actor_opt.backward_step(&policy_loss)?;

        // Temperature.
        let (p, lp) = (p.detach(), lp.detach());
        let alpha_loss =
            losses::alpha_loss(self.log_alpha.as_tensor(), &p, &lp, self.target_entropy)?;
        if self.cfg.autotune_alpha {
            self.alpha_opt.backward_step(&alpha_loss)?;
        }

        self.polyak(self.cfg.tau)?;
        self.updates += 1;
        Ok(UpdateStats {
            q1_loss: q1_loss.to_scalar()?,
            q2_loss: q2_loss.to_scalar()?,
            policy_loss: policy_loss.to_scalar()?,
            alpha_loss: alpha_loss.to_scalar()?,
            alpha: self.alpha()? as f32,
            entropy: losses::entropy(&p, &lp)?.mean_all()?.to_scalar()?,
        })
    }
}

fn m(e: buoy_model::ModelError) -> candle_core::Error {
    candle_core::Error::Msg(e.to_string())
}
