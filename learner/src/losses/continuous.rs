//! The continuous-SAC losses (Haarnoja et al. 2018) over the disc-squashed Gaussian of
//! `buoy_model::gaussian`, twice: as candle tensor functions (what the autograd engine
//! differentiates) and as per-row gradients written out (what the fused engine applies), each
//! checked against the other and against hand-computed values. Shapes: `B` rows, `d` action
//! values, policy head rows `[μ, ρ]` of 2d values.
//!
//! - a draw: u = μ + σ ε, a = tanh(‖u‖) u/‖u‖, log π(a) = log N(u; μ, σ) − log|det ∂a/∂u|
//! - soft value of the next state, one sample: V(s′) = min(Q̄₁, Q̄₂)(s′, a′) − α log π(a′|s′)
//! - critic target and loss: as the discrete ones (y = r + γᵏ V(s′); ½ mean w (Q(s, a) − y)²)
//! - actor loss: mean_B α log π(ã|s) − min(Q₁, Q₂)(s, ã), ã reparameterised, Q held constant
//! - temperature loss: −α (H̄ − H) with H = −mean log π, whose gradient in log α is itself
//! - smoothness (CAPS' temporal term, squared): λ mean_B ‖ā(s) − ā(s′)‖², ā the greedy action.

use buoy_model::gaussian::{
    LOG_STD_MAX, LOG_STD_MIN, log_det_jacobian_slope, log_std, log_std_grad, norm, radial_gain,
    radial_gain_slope_over_r,
};
use candle_core::{D, Result, Tensor};

/// ½ log 2π.
const HALF_LN_TAU: f64 = 0.918_938_533_204_672_7;
/// Added to ‖u‖² before the square root, so that the radius has a gradient at u = 0.
const RADIUS_EPS: f64 = 1e-12;

/// The radius ‖u‖ of each row, `[B, 1]`.
fn radius(u: &Tensor) -> Result<Tensor> {
    (u.sqr()?.sum_keepdim(D::Minus1)? + RADIUS_EPS)?.sqrt()
}

/// tanh(r) u / r, row by row (`r` from [`radius`]).
fn squash(u: &Tensor, r: &Tensor) -> Result<Tensor> {
    u.broadcast_mul(&(r.tanh()? / r)?)
}

/// Draws the policy's actions: `head: [B, 2d]` (`[μ, ρ]`), `eps: [B, d]` standard normal →
/// (`a: [B, d]`, `log π(a): [B]`), differentiable in `head`.
pub fn sample(head: &Tensor, eps: &Tensor) -> Result<(Tensor, Tensor)> {
    let d = eps.dim(1)?;
    let mu = head.narrow(1, 0, d)?;
    let rho = head.narrow(1, d, d)?;
    let half_span = 0.5 * (LOG_STD_MAX - LOG_STD_MIN);
    let ls = (((rho.tanh()? + 1.0)? * half_span)? + LOG_STD_MIN)?;
    let u = (mu + ls.exp()?.mul(eps)?)?;
    let r = radius(&u)?;
    let a = squash(&u, &r)?;
    let log_n = ((eps.sqr()? * -0.5)? - &ls)?.sum(D::Minus1)? - d as f64 * HALF_LN_TAU;
    // log(1 − tanh²r) = 2 (ln 2 − r − log(1 + e^{−2r})); log(tanh r / r).
    let log_sech2 =
        (((r.neg()? * 2.0)?.exp()? + 1.0)?.log()? + &r)?.neg()? + std::f64::consts::LN_2;
    let log_det = ((log_sech2? * 2.0)? + ((r.tanh()? / &r)?.log()? * (d as f64 - 1.0))?)?;
    let log_prob = (log_n? - log_det.squeeze(1)?)?;
    Ok((a, log_prob))
}

/// The greedy actions tanh(‖μ‖) μ/‖μ‖, `[B, d]`, of `head: [B, 2d]`.
pub fn mean_action(head: &Tensor, d: usize) -> Result<Tensor> {
    let mu = head.narrow(1, 0, d)?;
    let r = radius(&mu)?;
    squash(&mu, &r)
}

/// V(s′) = min(Q̄₁, Q̄₂) − α log π(a′|s′), `[B]`, from the target critics' `[B, 1]` values at
/// the sampled a′ and its log-probability `[B]`.
pub fn soft_value(
    target_q1: &Tensor,
    target_q2: &Tensor,
    next_log_prob: &Tensor,
    alpha: f64,
) -> Result<Tensor> {
    target_q1.minimum(target_q2)?.squeeze(1)? - (next_log_prob * alpha)?
}

/// ½ mean w (Q − y)², a scalar, for `q: [B, 1]`.
pub fn critic_loss(q: &Tensor, target: &Tensor, weights: Option<&Tensor>) -> Result<Tensor> {
    let sq = (q.squeeze(1)? - target)?.sqr()?;
    let sq = match weights {
        Some(w) => (sq * w)?,
        None => sq,
    };
    sq.mean_all()? * 0.5
}

/// mean α log π − Q, a scalar; `q` (`[B, 1]`, the critics' value of the drawn action) carries
/// the gradient into the action, the critics' weights stay out of the actor's step.
pub fn actor_loss(log_prob: &Tensor, q: &Tensor, alpha: f64) -> Result<Tensor> {
    ((log_prob * alpha)? - q.squeeze(1)?)?.mean_all()
}

/// −exp(log α)(H̄ − H), a scalar, H = −mean log π (pass `log_prob` detached).
pub fn alpha_loss(log_alpha: &Tensor, log_prob: &Tensor, target_entropy: f64) -> Result<Tensor> {
    let entropy = log_prob.mean_all()?.neg()?;
    log_alpha.exp()?.neg()? * (entropy.neg()? + target_entropy)?
}

/// λ mean ‖ā(s) − ā(s′)‖², a scalar, from the greedy actions at s and s′ (`[B, d]` each).
pub fn smoothness_loss(at_s: &Tensor, at_next: &Tensor, weight: f64) -> Result<Tensor> {
    (at_s - at_next)?.sqr()?.sum(D::Minus1)?.mean_all()? * weight
}

/// One row's draw with what its gradients need: ε, σ, u, r, a and log π.
#[derive(Clone, Debug, PartialEq)]
pub struct RowDraw {
    /// The standard normal noise.
    pub eps: Vec<f64>,
    /// σ per dimension.
    pub std: Vec<f64>,
    /// u = μ + σ ε.
    pub u: Vec<f64>,
    /// ‖u‖.
    pub r: f64,
    /// The action.
    pub a: Vec<f64>,
    /// log π(a).
    pub log_prob: f64,
}

/// The draw of one head row (`[μ, ρ]`) with noise `eps`. O(d).
pub fn row_draw(head: &[f32], eps: &[f64]) -> RowDraw {
    let d = eps.len();
    let std: Vec<f64> = (0..d)
        .map(|i| log_std(f64::from(head[d + i])).exp())
        .collect();
    let u: Vec<f64> = (0..d)
        .map(|i| f64::from(head[i]) + std[i] * eps[i])
        .collect();
    let r = (u.iter().map(|x| x * x).sum::<f64>() + RADIUS_EPS).sqrt();
    let g = r.tanh() / r;
    let a = u.iter().map(|x| g * x).collect();
    let log_n: f64 = (0..d)
        .map(|i| -0.5 * eps[i] * eps[i] - std[i].ln() - HALF_LN_TAU)
        .sum();
    let log_prob = log_n - buoy_model::gaussian::log_det_jacobian(r, d);
    RowDraw {
        eps: eps.to_vec(),
        std,
        u,
        r,
        a,
        log_prob,
    }
}

/// Jᵀ v for the squash at `u` (radius `r`): g(r) v + (g′(r)/r) u (u · v); J is symmetric.
fn squash_vjp(u: &[f64], r: f64, v: &[f64]) -> Vec<f64> {
    let (g, k) = (radial_gain(r), radial_gain_slope_over_r(r));
    let uv: f64 = u.iter().zip(v).map(|(a, b)| a * b).sum();
    u.iter()
        .zip(v)
        .map(|(ui, vi)| g * vi + k * ui * uv)
        .collect()
}

/// ∂/∂head of one row's actor loss α log π(a) − Q(s, a), times `scale` (1/B for a mean), into
/// `out` (2d values: μ then ρ). `dq_da` is ∂Q/∂a at the draw. O(d).
pub fn actor_row_gradient(
    head: &[f32],
    draw: &RowDraw,
    dq_da: &[f64],
    alpha: f64,
    scale: f64,
    out: &mut [f32],
) {
    let d = draw.eps.len();
    // ∂Q/∂u through the squash; ∂ log|det| / ∂u = slope(r) u / r.
    let dq_du = squash_vjp(&draw.u, draw.r, dq_da);
    let slope = log_det_jacobian_slope(draw.r, d) / draw.r;
    for i in 0..d {
        let dlogdet_du = slope * draw.u[i];
        // u_i = μ_i + σ_i ε_i: ∂u_i/∂μ_i = 1, ∂u_i/∂ log σ_i = σ_i ε_i; log N's own ∂/∂ log σ_i = −1.
        let dl_du = -alpha * dlogdet_du - dq_du[i];
        let dl_dmu = dl_du;
        let dl_dls = -alpha + dl_du * draw.std[i] * draw.eps[i];
        out[i] = (scale * dl_dmu) as f32;
        out[d + i] = (scale * dl_dls * log_std_grad(f64::from(head[d + i]))) as f32;
    }
}

/// Adds ∂/∂head of λ ‖ā(s) − ā(s′)‖² · `scale` for one pair of head rows to `out_s` and
/// `out_next` (their μ parts). O(d).
pub fn smoothness_row_gradient(
    head_s: &[f32],
    head_next: &[f32],
    d: usize,
    weight: f64,
    scale: f64,
    out_s: &mut [f32],
    out_next: &mut [f32],
) -> f64 {
    let mu = |h: &[f32]| -> Vec<f64> { h[..d].iter().map(|&v| f64::from(v)).collect() };
    let (m, n) = (mu(head_s), mu(head_next));
    let (rm, rn) = (
        (norm(&m).powi(2) + RADIUS_EPS).sqrt(),
        (norm(&n).powi(2) + RADIUS_EPS).sqrt(),
    );
    let am: Vec<f64> = m.iter().map(|x| x * rm.tanh() / rm).collect();
    let an: Vec<f64> = n.iter().map(|x| x * rn.tanh() / rn).collect();
    let diff: Vec<f64> = am.iter().zip(&an).map(|(a, b)| a - b).collect();
    let loss = weight * diff.iter().map(|x| x * x).sum::<f64>();
    let up: Vec<f64> = diff.iter().map(|x| 2.0 * weight * scale * x).collect();
    let gs = squash_vjp(&m, rm, &up);
    let gn = squash_vjp(&n, rn, &up);
    for i in 0..d {
        out_s[i] += gs[i] as f32;
        out_next[i] -= gn[i] as f32;
    }
    loss
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    fn t(rows: &[&[f32]]) -> Tensor {
        let r = rows.len();
        let c = rows[0].len();
        Tensor::from_vec(rows.concat(), (r, c), &Device::Cpu).expect("tensor")
    }

    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol * (1.0 + b.abs()), "{a} vs {b}");
    }

    #[test]
    fn the_squashed_log_probability_includes_the_jacobian_by_hand() {
        // μ = (0.5, −0.2), ρ = 0 → log σ = −1.5; ε = (1, −0.5):
        // u = (0.5 + e^{−1.5}, −0.2 − 0.5 e^{−1.5}), r = ‖u‖,
        // log π = −½(1 + 0.25) − 2(−1.5) − ln 2π − ln(1 − tanh² r) − ln(tanh r / r).
        let head = t(&[&[0.5, -0.2, 0.0, 0.0]]);
        let eps = t(&[&[1.0, -0.5]]);
        let (a, lp) = sample(&head, &eps).expect("sample");
        let s = (-1.5f64).exp();
        let u = [0.5 + s, f64::from(-0.2f32) - 0.5 * s];
        let r = norm(&u);
        let want = -0.625 + 3.0
            - (2.0 * std::f64::consts::PI).ln()
            - (1.0 - r.tanh().powi(2)).ln()
            - (r.tanh() / r).ln();
        let got = f64::from(lp.to_vec1::<f32>().expect("v")[0]);
        close(got, want, 1e-5);
        let a = a.to_vec2::<f32>().expect("a");
        close(f64::from(a[0][0]), u[0] * r.tanh() / r, 1e-6);
        let row = row_draw(&[0.5, -0.2, 0.0, 0.0], &[1.0, -0.5]);
        close(row.log_prob, want, 1e-9);
        assert!(norm(&row.a) < 1.0);
    }

    #[test]
    fn the_soft_value_critic_and_temperature_losses_match_hand_values() {
        // min(Q̄₁, Q̄₂) = [1, 0.5]; log π′ = [−1, 2]; α = 0.5: V = [1.5, −0.5].
        let v = soft_value(
            &t(&[&[1.0], &[3.0]]),
            &t(&[&[2.0], &[0.5]]),
            &Tensor::new(&[-1.0f32, 2.0], &Device::Cpu).expect("lp"),
            0.5,
        )
        .expect("v");
        assert_eq!(v.to_vec1::<f32>().expect("v"), [1.5, -0.5]);
        // Q = [1, 4], y = [2, 1], w = [1, 0.5]: ½ mean(1, 0.5·9) = 1.375.
        let w = Tensor::new(&[1.0f32, 0.5], &Device::Cpu).expect("w");
        let y = Tensor::new(&[2.0f32, 1.0], &Device::Cpu).expect("y");
        let loss = critic_loss(&t(&[&[1.0], &[4.0]]), &y, Some(&w)).expect("loss");
        close(f64::from(loss.to_scalar::<f32>().expect("s")), 1.375, 1e-6);
        // log π = [−3, −1] → H = 2; H̄ = −2; log α = 0: L = −(−2 − 2) = 4, gradient 4 > 0
        // (entropy above target → α falls).
        let la = Var::new(0.0f32, &Device::Cpu).expect("log α");
        let lp = Tensor::new(&[-3.0f32, -1.0], &Device::Cpu).expect("lp");
        let l = alpha_loss(la.as_tensor(), &lp, -2.0).expect("loss");
        close(f64::from(l.to_scalar::<f32>().expect("s")), 4.0, 1e-6);
        let g = l.backward().expect("grads");
        let g = g.get(&la).expect("g").to_scalar::<f32>().expect("s");
        close(f64::from(g), 4.0, 1e-6);
    }

    /// A critic stand-in with a known action gradient: Q(a) = c · a + ½ k ‖a‖².
    fn q_of(a: &Tensor, c: &[f32], k: f64) -> Tensor {
        let c = Tensor::new(c, &Device::Cpu).expect("c");
        let lin = a
            .broadcast_mul(&c)
            .expect("c·a")
            .sum_keepdim(1)
            .expect("sum");
        let quad = (a.sqr().expect("a²").sum_keepdim(1).expect("sum") * (0.5 * k)).expect("k");
        (lin + quad).expect("q")
    }

    #[test]
    fn the_written_out_actor_gradient_is_candle_autograds() {
        let heads: [[f32; 4]; 4] = [
            [0.5, -0.2, 0.3, -1.1],
            [2.0, 1.5, -0.4, 0.9],
            [1e-4, -2e-4, -3.0, -2.5],
            [-0.7, 0.1, 1.7, 0.0],
        ];
        let eps: [[f64; 2]; 4] = [[1.0, -0.5], [-0.3, 0.8], [0.01, 0.02], [2.2, -1.4]];
        let (c, k, alpha) = ([0.7f32, -1.3], 0.4, 0.3);
        let head =
            Var::from_tensor(&t(&heads.iter().map(|h| &h[..]).collect::<Vec<_>>())).expect("head");
        let eps_t = Tensor::from_vec(
            eps.iter().flatten().map(|&e| e as f32).collect::<Vec<_>>(),
            (4, 2),
            &Device::Cpu,
        )
        .expect("eps");
        let (a, lp) = sample(head.as_tensor(), &eps_t).expect("sample");
        let loss = actor_loss(&lp, &q_of(&a, &c, k), alpha).expect("loss");
        let grads = loss.backward().expect("backward");
        let want = grads.get(&head).expect("g").to_vec2::<f32>().expect("v");
        for (row, (h, e)) in heads.iter().zip(&eps).enumerate() {
            let e32 = [f64::from(e[0] as f32), f64::from(e[1] as f32)];
            let draw = row_draw(h, &e32);
            let dq: Vec<f64> = (0..2).map(|i| f64::from(c[i]) + k * draw.a[i]).collect();
            let mut out = [0f32; 4];
            actor_row_gradient(h, &draw, &dq, alpha, 0.25, &mut out);
            for i in 0..4 {
                close(f64::from(out[i]), f64::from(want[row][i]), 2e-3);
            }
        }
    }

    #[test]
    fn the_written_out_smoothness_gradient_is_candle_autograds() {
        let hs = t(&[&[0.5, -0.2, 9.0, 9.0], &[1.5, 2.0, 9.0, 9.0]]);
        let hn = t(&[&[0.1, 0.4, 9.0, 9.0], &[1.4, 2.2, 9.0, 9.0]]);
        let (vs, vn) = (
            Var::from_tensor(&hs).expect("s"),
            Var::from_tensor(&hn).expect("n"),
        );
        let loss = smoothness_loss(
            &mean_action(vs.as_tensor(), 2).expect("a"),
            &mean_action(vn.as_tensor(), 2).expect("a"),
            0.7,
        )
        .expect("loss");
        let g = loss.backward().expect("grads");
        let (ws, wn) = (
            g.get(&vs).expect("g").to_vec2::<f32>().expect("v"),
            g.get(&vn).expect("g").to_vec2::<f32>().expect("v"),
        );
        let rows_s = hs.to_vec2::<f32>().expect("v");
        let rows_n = hn.to_vec2::<f32>().expect("v");
        let mut total = 0.0;
        for r in 0..2 {
            let (mut os, mut on) = ([0f32; 4], [0f32; 4]);
            total += smoothness_row_gradient(&rows_s[r], &rows_n[r], 2, 0.7, 0.5, &mut os, &mut on);
            for i in 0..4 {
                close(f64::from(os[i]), f64::from(ws[r][i]), 1e-4);
                close(f64::from(on[i]), f64::from(wn[r][i]), 1e-4);
            }
        }
        close(
            total / 2.0,
            f64::from(loss.to_scalar::<f32>().expect("s")),
            1e-5,
        );
    }
}
