//! The discrete-SAC losses as pure functions. Shapes: `B` rows, `A` actions.
//!
//! With five actions the expectations over the policy are computed exactly (a sum over the
//! actions weighted by π), never sampled:
//!
//! - soft value of the next state: V(s′) = Σ_a π(a|s′) · (min(Q̄₁, Q̄₂)(s′, a) − α · log π(a|s′))
//! - critic target: y = r + γ · (1 − terminated) · V(s′) (truncation bootstraps)
//! - critic loss, each critic: ½ · mean_B w · (Q_i(s, a) − y)², w the importance weights of
//!   prioritized replay (1 without)
//! - actor loss: mean_B Σ_a π(a|s) · (α · log π(a|s) − min(Q₁, Q₂)(s, a)), with Q held constant
//! - temperature loss: mean_B Σ_a π(a|s) · (−α · (log π(a|s) + H̄)), π and log π held constant,
//!   α = exp(log α); H̄ is the target entropy.

use candle_core::{D, Result, Tensor};

pub mod continuous;

/// π and log π from policy logits, `[B, A]` each (composed ops, so gradients flow).
pub fn policy_distribution(logits: &Tensor) -> Result<(Tensor, Tensor)> {
    let log_probs = candle_nn::ops::log_softmax(logits, D::Minus1)?;
    Ok((log_probs.exp()?, log_probs))
}

/// V(s′), `[B]`.
pub fn soft_value(
    next_probs: &Tensor,
    next_log_probs: &Tensor,
    target_q1: &Tensor,
    target_q2: &Tensor,
    alpha: f64,
) -> Result<Tensor> {
    let q_min = target_q1.minimum(target_q2)?;
    let inner = (q_min - (next_log_probs * alpha)?)?;
    (next_probs * inner)?.sum(D::Minus1)
}

/// y = r + d · V(s′), `[B]`: `d` is each row's bootstrap discount, γ^k for a k-step row and 0
/// where it terminated ([`bootstrap_discounts`]).
pub fn critic_target(rewards: &Tensor, discount: &Tensor, next_value: &Tensor) -> Result<Tensor> {
    rewards + (discount * next_value)?
}

/// Each row's bootstrap discount γ^k · (1 − terminated), k its step count (`steps` empty: 1).
/// A truncated row bootstraps: truncation is not termination.
pub fn bootstrap_discounts(gamma: f64, terminated: &[bool], steps: &[u32]) -> Vec<f32> {
    terminated
        .iter()
        .enumerate()
        .map(|(i, &done)| {
            if done {
                0.0
            } else {
                let k = steps.get(i).copied().unwrap_or(1);
                gamma.powi(k as i32) as f32
            }
        })
        .collect()
}

/// Q(s, a) of the taken actions, `[B]`, from `q: [B, A]` and `actions: [B]` (u32).
pub fn taken(q: &Tensor, actions: &Tensor) -> Result<Tensor> {
    q.gather(&actions.unsqueeze(1)?, 1)?.squeeze(1)
}

/// ½ · mean w · (Q(s, a) − y)², a scalar; `weights` (`[B]`) are prioritized replay's
/// importance weights, none meaning all 1.
pub fn critic_loss(
    q: &Tensor,
    actions: &Tensor,
    target: &Tensor,
    weights: Option<&Tensor>,
) -> Result<Tensor> {
    let sq = (taken(q, actions)? - target)?.sqr()?;
    let sq = match weights {
        Some(w) => (sq * w)?,
        None => sq,
    };
    sq.mean_all()? * 0.5
}

/// |Q(s, a) − y| of each row, `[B]`: a critic's TD error, what prioritized replay's priorities
/// are made of.
pub fn td_error(q: &Tensor, actions: &Tensor, target: &Tensor) -> Result<Tensor> {
    (taken(q, actions)? - target)?.abs()
}

/// mean_B Σ_a π · (α · log π − Q_min), a scalar; pass `q_min` detached.
pub fn actor_loss(
    probs: &Tensor,
    log_probs: &Tensor,
    q_min: &Tensor,
    alpha: f64,
) -> Result<Tensor> {
    let inner = ((log_probs * alpha)? - q_min)?;
    (probs * inner)?.sum(D::Minus1)?.mean_all()
}

/// mean_B Σ_a π · (−exp(log α) · (log π + H̄)), a scalar; pass π and log π detached.
pub fn alpha_loss(
    log_alpha: &Tensor,
    probs: &Tensor,
    log_probs: &Tensor,
    target_entropy: f64,
) -> Result<Tensor> {
    let shifted = (log_probs + target_entropy)?;
    let weighted = (probs * shifted)?.sum(D::Minus1)?.mean_all()?;
    log_alpha.exp()?.neg()? * weighted
}

/// Entropy of each row, `[B]`.
pub fn entropy(probs: &Tensor, log_probs: &Tensor) -> Result<Tensor> {
    (probs * log_probs)?.sum(D::Minus1)?.neg()
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Tensor, Var};

    use super::*;

    fn t(rows: &[&[f32]]) -> Tensor {
        let r = rows.len();
        let c = rows[0].len();
        Tensor::from_vec(rows.concat(), (r, c), &Device::Cpu).expect("tensor")
    }

    fn v(xs: &[f32]) -> Tensor {
        Tensor::new(xs, &Device::Cpu).expect("tensor")
    }

    fn close(a: f32, b: f64) {
        assert!((f64::from(a) - b).abs() < 1e-5, "{a} vs {b}");
    }

    #[test]
    fn soft_value_is_the_exact_expectation_over_actions() {
        // π = [0.25, 0.75]; Q̄₁ = [1, 2], Q̄₂ = [1.5, 1] → min = [1, 1]; α = 0.5:
        // V = 0.25·(1 − 0.5·ln 0.25) + 0.75·(1 − 0.5·ln 0.75) = 1 + 0.173287 + 0.107883 = 1.281170
        let p = t(&[&[0.25, 0.75]]);
        let lp = p.log().expect("log");
        let value =
            soft_value(&p, &lp, &t(&[&[1.0, 2.0]]), &t(&[&[1.5, 1.0]]), 0.5).expect("value");
        let want = 0.25 * (1.0 - 0.5 * 0.25f64.ln()) + 0.75 * (1.0 - 0.5 * 0.75f64.ln());
        close(value.to_vec1::<f32>().expect("vec")[0], want);
    }

    #[test]
    fn critic_target_bootstraps_unless_terminated() {
        // One-step rows, γ = 0.9: d = [0.9, 0] (the second terminated); y = r + d·V:
        // [1 + 0.9·2, −1 + 0]
        let d = bootstrap_discounts(0.9, &[false, true], &[]);
        assert_eq!(d, [0.9f32, 0.0]);
        let y = critic_target(&v(&[1.0, -1.0]), &v(&d), &v(&[2.0, 5.0])).expect("y");
        let y = y.to_vec1::<f32>().expect("vec");
        close(y[0], 2.8);
        close(y[1], -1.0);
    }

    #[test]
    fn n_step_rows_bootstrap_with_gamma_to_their_step_count() {
        // γ = 0.9; rows of 3, 1 and 2 steps (the last cut by the episode's end), one terminal:
        // d = [0.729, 0.9, 0.81, 0]; V = 10 → y = r + d·10.
        let d = bootstrap_discounts(0.9, &[false, false, false, true], &[3, 1, 2, 2]);
        for (got, want) in d.iter().zip([0.729, 0.9, 0.81, 0.0]) {
            close(*got, want);
        }
        let y = critic_target(&v(&[1.0, 2.0, 3.0, 4.0]), &v(&d), &v(&[10.0; 4])).expect("y");
        let y = y.to_vec1::<f32>().expect("vec");
        for (got, want) in y.iter().zip([8.29, 11.0, 11.1, 4.0]) {
            close(*got, want);
        }
    }

    #[test]
    fn critic_loss_uses_the_taken_actions_only() {
        // Q = [[1, 2, 3], [4, 5, 6]], a = [2, 0] → Q(s,a) = [3, 4]; y = [2, 6]:
        // ½·mean(1², 2²) = ½·2.5 = 1.25
        let q = t(&[&[1.0, 2.0, 3.0], &[4.0, 5.0, 6.0]]);
        let a = Tensor::new(&[2u32, 0], &Device::Cpu).expect("actions");
        let loss = critic_loss(&q, &a, &v(&[2.0, 6.0]), None).expect("loss");
        close(loss.to_scalar::<f32>().expect("scalar"), 1.25);
    }

    #[test]
    fn importance_weights_scale_each_rows_squared_error() {
        // As above, errors [1, −2]; w = [0.5, 0.25]: ½·mean(0.5·1, 0.25·4) = ½·0.75 = 0.375.
        let q = t(&[&[1.0, 2.0, 3.0], &[4.0, 5.0, 6.0]]);
        let a = Tensor::new(&[2u32, 0], &Device::Cpu).expect("actions");
        let w = v(&[0.5, 0.25]);
        let loss = critic_loss(&q, &a, &v(&[2.0, 6.0]), Some(&w)).expect("loss");
        close(loss.to_scalar::<f32>().expect("scalar"), 0.375);
        let td = td_error(&q, &a, &v(&[2.0, 6.0])).expect("td");
        assert_eq!(td.to_vec1::<f32>().expect("vec"), [1.0, 2.0]);
    }

    #[test]
    fn actor_loss_and_its_gradient_match_hand_values() {
        // One row, logits z = [0, ln 3] → π = [0.25, 0.75]; Q = [1, 3]; α = 0.2:
        // L = 0.25·(0.2·ln 0.25 − 1) + 0.75·(0.2·ln 0.75 − 3)
        let z = Var::from_tensor(&t(&[&[0.0, 3.0f32.ln()]])).expect("var");
        let (p, lp) = policy_distribution(z.as_tensor()).expect("dist");
        let loss = actor_loss(&p, &lp, &t(&[&[1.0, 3.0]]), 0.2).expect("loss");
        let want = 0.25 * (0.2 * 0.25f64.ln() - 1.0) + 0.75 * (0.2 * 0.75f64.ln() - 3.0);
        close(loss.to_scalar::<f32>().expect("scalar"), want);
        // With g = α·log π − Q: dL/dz_k = π_k·(g_k − Σ_j π_j·g_j), because the derivative of
        // the α·log π factor itself, α·Σ_j π_j·(δ_jk − π_k), is zero.
        let grads = loss.backward().expect("backward");
        let g = grads
            .get(&z)
            .expect("gradient")
            .flatten_all()
            .expect("flat")
            .to_vec1::<f32>()
            .expect("vec");
        let gs = [0.2 * 0.25f64.ln() - 1.0, 0.2 * 0.75f64.ln() - 3.0];
        let mean = 0.25 * gs[0] + 0.75 * gs[1];
        close(g[0], 0.25 * (gs[0] - mean));
        close(g[1], 0.75 * (gs[1] - mean));
    }

    #[test]
    fn alpha_loss_pushes_the_entropy_toward_its_target() {
        // π = [0.5, 0.5] (entropy ln 2 ≈ 0.693), H̄ = 0.3·ln 5 ≈ 0.483 < ln 2, log α = 0:
        // L = −1·Σπ(ln 0.5 + H̄) = −(−0.693147 + 0.482831) = 0.210316; dL/dlogα = L.
        let log_alpha = Var::new(0.0f32, &Device::Cpu).expect("var");
        let p = t(&[&[0.5, 0.5]]);
        let lp = p.log().expect("log");
        let target = 0.3 * 5f64.ln();
        let loss = alpha_loss(log_alpha.as_tensor(), &p, &lp, target).expect("loss");
        let want = -(0.5f64.ln() + target);
        close(loss.to_scalar::<f32>().expect("scalar"), want);
        let g = loss
            .backward()
            .expect("backward")
            .get(&log_alpha)
            .expect("grad")
            .to_scalar::<f32>()
            .expect("s");
        close(g, want);
        assert!(g > 0.0, "entropy above target → gradient descent lowers α");
        let h = entropy(&p, &lp)
            .expect("entropy")
            .to_vec1::<f32>()
            .expect("vec");
        close(h[0], 2f64.ln());
    }
}
