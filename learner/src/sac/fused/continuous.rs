//! The fused continuous-SAC update: the same update as the candle-autograd one in
//! [`crate::sac::continuous`] (same draws, same losses, same order, same optimisers), with the
//! networks' passes written out over the parameters ([`super::Net`]) and the squashed
//! Gaussian's gradients written out per row ([`crate::losses::continuous`]).
//!
//! Five phases, each of two halves side by side on the update's pool (one after the other
//! without it, the same sums):
//! 1. the online critics at (s, a) and ã drawn from the policy at s | the target y from the
//!    policy and the target critics at (s′, a′), a′ drawn;
//! 2. each critic at (s, ã), one per thread;
//! 3. each critic's gradient in ã (an input gradient, no weight gradient), one per thread; the
//!    losses and the policy heads' gradient then follow row by row;
//! 4. every backward pass (both critics, the policy), the batch's rows in two halves;
//! 5. the halves' gradients added, the critics' step and the targets' Polyak step | the
//!    actor's step and the temperature's. The critics are only read before this phase.

use candle_core::Result;

use super::{
    Acts, Backwards, Grads, HalfGrads, HostBatch, Net, Nets, Step, backward_and_step, join,
};
use crate::losses::continuous::{RowDraw, actor_row_gradient, row_draw, smoothness_row_gradient};

/// The target side of phase 1.
#[derive(Default)]
struct TargetSide {
    policy: Acts,
    targets: [Acts; 2],
    input: Vec<f32>,
    y: Vec<f32>,
}

/// The critics' side: their activations at (s, a), gradients and output gradients.
#[derive(Default)]
struct CriticSide {
    input: Vec<f32>,
    acts: [Acts; 2],
    grads: [HalfGrads; 2],
    d_out: [Vec<f32>; 2],
}

/// The actor's side: the policy at s (and s′ with smoothing), the critics at (s, ã), the
/// gradients.
#[derive(Default)]
struct ActorSide {
    stacked: Vec<f32>,
    policy: Acts,
    grads: HalfGrads,
    draws: Vec<RowDraw>,
    input: Vec<f32>,
    critics: [Acts; 2],
    critic_scratch: [Grads; 2],
    dq: [Vec<f32>; 2],
    dx: [Vec<f32>; 2],
    d_head: Vec<f32>,
}

/// The fused continuous update's networks and reused buffers.
pub(crate) struct FusedContinuous {
    d: usize,
    nets: Nets,
    target_side: TargetSide,
    critic_side: CriticSide,
    actor_side: ActorSide,
}

/// `[x_r, a_r]` rows: observations `[rows, obs_dim]` then actions `[rows, d]`.
fn concat_rows(obs: &[f32], obs_dim: usize, actions: &[f32], d: usize, out: &mut Vec<f32>) {
    out.clear();
    for (o, a) in obs.chunks_exact(obs_dim).zip(actions.chunks_exact(d)) {
        out.extend_from_slice(o);
        out.extend_from_slice(a);
    }
}

impl FusedContinuous {
    /// The engine over the networks `nets`, for actions of `d` values.
    pub(crate) fn new(d: usize, nets: Nets) -> Self {
        Self {
            d,
            nets,
            target_side: TargetSide::default(),
            critic_side: CriticSide::default(),
            actor_side: ActorSide::default(),
        }
    }

    /// One update; returns its statistics and each row's TD error.
    pub(crate) fn run(
        &mut self,
        mut s: Step<'_>,
        b: &HostBatch,
    ) -> Result<(crate::UpdateStats, Vec<f32>)> {
        let Self {
            d,
            nets,
            target_side,
            critic_side,
            actor_side,
        } = self;
        let Nets {
            policy,
            critics,
            targets,
            ..
        } = &*nets;
        let rows = b.rows;
        let x = Batch {
            b,
            d: *d,
            rows,
            obs_dim: b.obs.len() / rows.max(1),
            alpha: s.alpha,
            cfg: s.cfg,
        };
        if s.noise.len() != 2 * rows * x.d || b.continuous.len() != rows * x.d {
            return Err(candle_core::Error::Msg(format!(
                "fused continuous update: {} draws and {} action values for {rows} rows of {}",
                s.noise.len(),
                b.continuous.len(),
                x.d
            )));
        }
        let (eps_next, eps_now) = s.noise.split_at(rows * x.d);

        // Phase 1: the critics at (s, a) and ã drawn from the policy at s | y from a′ ~ π(s′)
        // and the target critics.
        let (now, y) = join(
            s.pool,
            || -> Result<()> {
                let c = &mut *critic_side;
                concat_rows(&b.obs, x.obs_dim, &b.continuous, x.d, &mut c.input);
                for (net, acts) in critics.iter().zip(c.acts.iter_mut()) {
                    net.forward(&c.input, rows, acts)?;
                }
                x.actor_draws(policy, actor_side, eps_now)
            },
            || x.target_values(policy, targets, target_side, eps_next),
        );
        now?;
        y?;

        // Phase 2: each critic at (s, ã), one per thread, the critics before their step.
        let a = &mut *actor_side;
        let [c1, c2] = &mut a.critics;
        let (q1, q2) = join(
            s.pool,
            || critics[0].forward(&a.input, rows, c1),
            || critics[1].forward(&a.input, rows, c2),
        );
        q1?;
        q2?;
        let q_used = x.maximised_values(&a.critics, &mut a.dq);
        // Phase 3: each critic's gradient in ã, one per thread (no weight gradients).
        let ([s1, s2], [dx1, dx2]) = (&mut a.critic_scratch, &mut a.dx);
        let (g1, g2) = join(
            s.pool,
            || critics[0].input_gradient(&a.critics[0], &a.dq[0], s1, dx1),
            || critics[1].input_gradient(&a.critics[1], &a.dq[1], s2, dx2),
        );
        g1?;
        g2?;
        let (policy_loss, entropy, smoothness) = x.actor_head_gradient(a, &q_used);
        let (q1_loss, q2_loss, td) = x.critic_losses(critic_side, &target_side.y);

        // Phases 4 and 5: every backward pass in halves, then the steps. The temperature's
        // loss −α (H̄ − H) is its own gradient in log α.
        let alpha_loss = -x.alpha * (s.target_entropy - entropy);
        let c = &mut *critic_side;
        let backwards = Backwards {
            critic_acts: &c.acts,
            critic_d_out: &c.d_out,
            critic_grads: &mut c.grads,
            policy_acts: &a.policy,
            policy_d_out: &a.d_head,
            policy_grads: &mut a.grads,
        };
        backward_and_step(&mut s, nets, backwards, alpha_loss)?;
        let alpha_now = s.log_alpha.as_tensor().exp()?.to_scalar::<f32>()?;
        Ok((
            crate::UpdateStats {
                q1_loss,
                q2_loss,
                policy_loss,
                alpha_loss,
                alpha: alpha_now,
                entropy,
                smoothness,
            },
            td,
        ))
    }
}

/// One update's batch and the settings its halves share.
struct Batch<'a> {
    b: &'a HostBatch,
    d: usize,
    rows: usize,
    obs_dim: usize,
    alpha: f32,
    cfg: &'a crate::SacConfig,
}

impl Batch<'_> {
    /// Row `r`'s noise of `eps` (`[rows, d]`) in f64.
    fn eps(&self, eps: &[f32], r: usize) -> Vec<f64> {
        eps[r * self.d..(r + 1) * self.d]
            .iter()
            .map(|&v| f64::from(v))
            .collect()
    }

    /// Head row `r` of a policy's outputs.
    fn head<'h>(&self, heads: &'h [f32], r: usize) -> &'h [f32] {
        &heads[r * 2 * self.d..(r + 1) * 2 * self.d]
    }

    /// y = r + γᵏ (min Q̄(s′, a′) − α log π(a′|s′)), a′ drawn with `eps`, into `t.y`.
    fn target_values(
        &self,
        policy: &Net,
        targets: &[Net; 2],
        t: &mut TargetSide,
        eps: &[f32],
    ) -> Result<()> {
        let (b, rows, d) = (self.b, self.rows, self.d);
        policy.forward(&b.next_obs, rows, &mut t.policy)?;
        let heads = t.policy.output();
        let mut next_a = Vec::with_capacity(rows * d);
        let mut log_probs = Vec::with_capacity(rows);
        for r in 0..rows {
            let draw = row_draw(self.head(heads, r), &self.eps(eps, r));
            next_a.extend(draw.a.iter().map(|&v| v as f32));
            log_probs.push(draw.log_prob as f32);
        }
        concat_rows(&b.next_obs, self.obs_dim, &next_a, d, &mut t.input);
        for (net, acts) in targets.iter().zip(t.targets.iter_mut()) {
            net.forward(&t.input, rows, acts)?;
        }
        let (t1, t2) = (t.targets[0].output(), t.targets[1].output());
        t.y.clear();
        for r in 0..rows {
            let v = t1[r].min(t2[r]) - self.alpha * log_probs[r];
            t.y.push(b.rewards[r] + b.discount[r] * v);
        }
        Ok(())
    }

    /// The critics' losses ½ mean w (Q − y)², their output gradients (into `c.d_out`) and
    /// each row's largest |TD error|. O(rows).
    fn critic_losses(&self, c: &mut CriticSide, y: &[f32]) -> (f32, f32, Vec<f32>) {
        let (b, rows) = (self.b, self.rows);
        let mut losses = [0f32; 2];
        let mut td = vec![0f32; rows];
        for ((loss, acts), dq) in losses.iter_mut().zip(&c.acts).zip(&mut c.d_out) {
            let q = acts.output();
            dq.clear();
            for r in 0..rows {
                let e = q[r] - y[r];
                *loss += b.weights[r] * e * e;
                // ∂(½ mean w e²)/∂Q = w e / B.
                dq.push(b.weights[r] * e / rows as f32);
                td[r] = td[r].max(e.abs());
            }
            *loss *= 0.5 / rows as f32;
        }
        (losses[0], losses[1], td)
    }

    /// The policy at s (and at s′ with smoothing, one pass over [s; s′]), the draws ã with
    /// `eps`, and the critics' input rows (s, ã) into `a.input`. O(rows · weights).
    fn actor_draws(&self, policy: &Net, a: &mut ActorSide, eps: &[f32]) -> Result<()> {
        let (b, rows, d) = (self.b, self.rows, self.d);
        let smooth = self.cfg.smooth_temporal > 0.0;
        // With smoothing, rows B.. are the greedy actions at s′.
        let policy_rows = if smooth { 2 * rows } else { rows };
        let x = if smooth {
            a.stacked.clear();
            a.stacked.extend_from_slice(&b.obs);
            a.stacked.extend_from_slice(&b.next_obs);
            &a.stacked
        } else {
            &b.obs
        };
        policy.forward(x, policy_rows, &mut a.policy)?;
        let heads = a.policy.output();
        a.draws.clear();
        let mut drawn = Vec::with_capacity(rows * d);
        for r in 0..rows {
            let draw = row_draw(self.head(heads, r), &self.eps(eps, r));
            drawn.extend(draw.a.iter().map(|&v| v as f32));
            a.draws.push(draw);
        }
        concat_rows(&b.obs, self.obs_dim, &drawn, d, &mut a.input);
        Ok(())
    }

    /// From the critics' gradients in ã (`a.dx`) and the values maximised (`q_used`), the
    /// policy heads' gradient (into `a.d_head`) of α log π(ã) − Q(s, ã) plus the smoothness
    /// term; returns the loss, the entropy estimate −mean log π and the smoothness term.
    /// O(rows).
    fn actor_head_gradient(&self, a: &mut ActorSide, q_used: &[f32]) -> (f32, f32, f32) {
        let (rows, d, cfg) = (self.rows, self.d, self.cfg);
        let smooth = cfg.smooth_temporal > 0.0;
        let policy_rows = if smooth { 2 * rows } else { rows };
        let heads = a.policy.output();
        let width = self.obs_dim + d;
        a.d_head.clear();
        a.d_head.resize(policy_rows * 2 * d, 0.0);
        let (mut loss, mut log_prob_sum) = (0f64, 0f64);
        let scale = 1.0 / rows as f64;
        let alpha = f64::from(self.alpha);
        for (r, (draw, q)) in a.draws.iter().zip(q_used).enumerate() {
            let at = |i: usize| r * width + self.obs_dim + i;
            let dq_da: Vec<f64> = (0..d)
                .map(|i| f64::from(a.dx[0][at(i)]) + f64::from(a.dx[1][at(i)]))
                .collect();
            let out = &mut a.d_head[r * 2 * d..(r + 1) * 2 * d];
            actor_row_gradient(self.head(heads, r), draw, &dq_da, alpha, scale, out);
            loss += alpha * draw.log_prob - f64::from(*q);
            log_prob_sum += draw.log_prob;
        }
        let mut smoothness = 0f64;
        if smooth {
            let (now, next) = a.d_head.split_at_mut(rows * 2 * d);
            for r in 0..rows {
                smoothness += smoothness_row_gradient(
                    self.head(heads, r),
                    self.head(heads, rows + r),
                    d,
                    cfg.smooth_temporal,
                    scale,
                    &mut now[r * 2 * d..(r + 1) * 2 * d],
                    &mut next[r * 2 * d..(r + 1) * 2 * d],
                );
            }
            smoothness *= scale;
        }
        (
            (loss * scale + smoothness) as f32,
            (-log_prob_sum * scale) as f32,
            smoothness as f32,
        )
    }

    /// The value the actor maximises per row, and into `dq` each critic's share of its
    /// gradient: the smaller critic's (both halves on a tie, as candle's `minimum` splits it),
    /// or their mean.
    fn maximised_values(&self, critics: &[Acts; 2], dq: &mut [Vec<f32>; 2]) -> Vec<f32> {
        let (q1, q2) = (critics[0].output(), critics[1].output());
        let mut q_used = Vec::with_capacity(self.rows);
        for d in dq.iter_mut() {
            d.clear();
        }
        for r in 0..self.rows {
            let (w1, w2) = if self.cfg.avg_q_actor {
                (0.5, 0.5)
            } else if q1[r] < q2[r] {
                (1.0, 0.0)
            } else if q2[r] < q1[r] {
                (0.0, 1.0)
            } else {
                (0.5, 0.5)
            };
            q_used.push(w1 * q1[r] + w2 * q2[r]);
            dq[0].push(w1);
            dq[1].push(w2);
        }
        q_used
    }
}
