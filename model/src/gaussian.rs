//! The continuous policy's distribution: a diagonal Gaussian in ℝ^d squashed radially onto the
//! open unit ball, so that every action it draws is a point the environment takes as it is (no
//! clipping, nothing the critics see that the buoy did not do) and its density is exact.
//!
//! The policy network's output row is `[μ (d values), ρ (d values)]`; log σ = m + ½(M − m)·
//! (tanh ρ + 1) keeps the scale in [e^m, e^M] smoothly (m = −5, M = 2). A draw is
//! u = μ + σ ⊙ ε with ε ~ N(0, I) and
//!
//! a = tanh(r) · u / r,  r = ‖u‖,
//!
//! a tanh squash of the radius. Its Jacobian is tanh(r)/r · I + g′(r) u uᵀ / r with
//! g(r) = tanh(r)/r, whose eigenvalues are 1 − tanh²r (along u) and tanh(r)/r (d − 1 times
//! across), so
//!
//! log π(a) = Σᵢ (−½ εᵢ² − log σᵢ − ½ log 2π) − log(1 − tanh²r) − (d − 1) log(tanh(r)/r).
//!
//! The greedy action is the squashed mean, tanh(‖μ‖) μ / ‖μ‖. Everything here is computed in f64
//! per row; below r = 10⁻³ the series of tanh(r)/r and of the log-determinant are used.

/// Lower bound m of log σ.
pub const LOG_STD_MIN: f64 = -5.0;
/// Upper bound M of log σ.
pub const LOG_STD_MAX: f64 = 2.0;
/// Below this radius the series are used.
const SMALL_R: f64 = 1e-3;

/// log σ from the network's raw scale output ρ: m + ½(M − m)(tanh ρ + 1).
pub fn log_std(rho: f64) -> f64 {
    LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (rho.tanh() + 1.0)
}

/// ∂ log σ / ∂ρ = ½(M − m)(1 − tanh²ρ).
pub fn log_std_grad(rho: f64) -> f64 {
    let t = rho.tanh();
    0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (1.0 - t * t)
}

/// g(r) = tanh(r)/r (1 at r = 0).
pub fn radial_gain(r: f64) -> f64 {
    if r < SMALL_R {
        1.0 - r * r / 3.0
    } else {
        r.tanh() / r
    }
}

/// g′(r) / r, the coefficient of u uᵀ in the Jacobian: (r(1 − tanh²r) − tanh r) / r³
/// (→ −2/3 + 8r²/15 near 0).
pub fn radial_gain_slope_over_r(r: f64) -> f64 {
    if r < SMALL_R {
        -2.0 / 3.0 + 8.0 / 15.0 * r * r
    } else {
        let t = r.tanh();
        (r * (1.0 - t * t) - t) / (r * r * r)
    }
}

/// log(1 − tanh²r) = 2(log 2 − r − softplus(−2r)), stable for large r.
pub fn log_sech2(r: f64) -> f64 {
    2.0 * (std::f64::consts::LN_2 - r - (-2.0 * r).exp().ln_1p())
}

/// The squash's log-determinant in `d` dimensions: log(1 − tanh²r) + (d − 1) log(tanh(r)/r).
pub fn log_det_jacobian(r: f64, d: usize) -> f64 {
    let log_gain = if r < SMALL_R {
        -r * r / 3.0
    } else {
        (r.tanh() / r).ln()
    };
    log_sech2(r) + (d as f64 - 1.0) * log_gain
}

/// ∂/∂r of [`log_det_jacobian`]: −2 tanh r + (d − 1)((1 − tanh²r)/tanh r − 1/r)
/// (→ −(2 + 2(d − 1)/3) r near 0).
pub fn log_det_jacobian_slope(r: f64, d: usize) -> f64 {
    let t = r.tanh();
    let across = if r < SMALL_R {
        -2.0 * r / 3.0
    } else {
        (1.0 - t * t) / t - 1.0 / r
    };
    -2.0 * t + (d as f64 - 1.0) * across
}

/// `u` squashed onto the open unit ball: tanh(‖u‖) u / ‖u‖, into `a`.
pub fn squash(u: &[f64], a: &mut [f64]) {
    let g = radial_gain(norm(u));
    for (a, u) in a.iter_mut().zip(u) {
        *a = g * u;
    }
}

/// Euclidean norm.
pub fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// ½ log 2π.
const HALF_LN_TAU: f64 = 0.918_938_533_204_672_7;

/// One draw of the squashed Gaussian for one row.
#[derive(Clone, Debug, PartialEq)]
pub struct Draw {
    /// The pre-squash point u = μ + σ ε.
    pub u: Vec<f64>,
    /// The action a (inside the unit ball).
    pub a: Vec<f64>,
    /// log π(a).
    pub log_prob: f64,
}

/// Draws the action of one output row `head` (`[μ, ρ]`, 2d values) with the standard normal
/// noise `eps` (d values).
pub fn draw(head: &[f32], eps: &[f64]) -> Draw {
    let d = eps.len();
    let mut u = vec![0.0; d];
    let mut log_prob = 0.0;
    for i in 0..d {
        let ls = log_std(f64::from(head[d + i]));
        u[i] = f64::from(head[i]) + ls.exp() * eps[i];
        log_prob += -0.5 * eps[i] * eps[i] - ls - HALF_LN_TAU;
    }
    let mut a = vec![0.0; d];
    squash(&u, &mut a);
    log_prob -= log_det_jacobian(norm(&u), d);
    Draw { u, a, log_prob }
}

/// The greedy action of one output row: the squashed mean, into `a` (d values).
pub fn mean_action(head: &[f32], a: &mut [f64]) {
    let d = a.len();
    let mu: Vec<f64> = head[..d].iter().map(|&v| f64::from(v)).collect();
    squash(&mu, a);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_squash_maps_onto_the_open_ball_radially() {
        let mut a = [0.0; 2];
        squash(&[3.0, 4.0], &mut a);
        let t = 5f64.tanh();
        assert!((a[0] - 0.6 * t).abs() < 1e-15 && (a[1] - 0.8 * t).abs() < 1e-15);
        assert!(norm(&a) < 1.0);
        squash(&[0.0, 0.0], &mut a);
        assert_eq!(a, [0.0, 0.0]);
        squash(&[1e-5, 0.0], &mut a);
        assert!((a[0] - 1e-5).abs() < 1e-15);
    }

    #[test]
    fn the_log_determinant_is_that_of_a_finite_difference_jacobian() {
        // d = 2: |det J| from central differences against the closed form, at several radii,
        // on both sides of the series' switch.
        for &(x, y) in &[
            (0.3, -0.4),
            (1.2, 0.5),
            (4.0, -3.0),
            (2e-4, 1e-4),
            (0.02, 0.0),
        ] {
            let h = 1e-6 * (1.0 + norm(&[x, y]));
            let f = |u: [f64; 2]| {
                let mut a = [0.0; 2];
                squash(&u, &mut a);
                a
            };
            let dx = |i: usize| {
                let (mut p, mut m) = ([x, y], [x, y]);
                p[i] += h;
                m[i] -= h;
                let (fp, fm) = (f(p), f(m));
                [(fp[0] - fm[0]) / (2.0 * h), (fp[1] - fm[1]) / (2.0 * h)]
            };
            let (c0, c1) = (dx(0), dx(1));
            let det = c0[0] * c1[1] - c1[0] * c0[1];
            let want = det.abs().ln();
            let got = log_det_jacobian(norm(&[x, y]), 2);
            assert!((got - want).abs() < 1e-6, "({x}, {y}): {got} vs {want}");
        }
    }

    #[test]
    fn slopes_match_finite_differences() {
        for &r in &[1e-4, 5e-4, 2e-3, 0.1, 0.7, 2.5, 8.0] {
            let h = 1e-7 * (1.0 + r);
            let num = |f: &dyn Fn(f64) -> f64| (f(r + h) - f(r - h)) / (2.0 * h);
            let want = num(&|r| log_det_jacobian(r, 2));
            assert!((log_det_jacobian_slope(r, 2) - want).abs() < 1e-5, "r {r}");
            let want = num(&radial_gain) / r;
            assert!((radial_gain_slope_over_r(r) - want).abs() < 1e-4, "r {r}");
        }
        let want = (log_std(0.3 + 1e-7) - log_std(0.3 - 1e-7)) / 2e-7;
        assert!((log_std_grad(0.3) - want).abs() < 1e-6);
    }

    #[test]
    fn a_draw_s_log_probability_is_the_gaussian_s_less_the_log_determinant() {
        // μ = (0.5, −0.2), ρ = 0 (log σ = −1.5), ε = (1, −0.5), by hand:
        // u = μ + e^{−1.5} ε; log N = −½(1 + 0.25) − 2·(−1.5) − log 2π.
        let head = [0.5f32, -0.2, 0.0, 0.0];
        let s = (-1.5f64).exp();
        let d = draw(&head, &[1.0, -0.5]);
        let u = [0.5 + s, f64::from(-0.2f32) - 0.5 * s];
        assert!((d.u[0] - u[0]).abs() < 1e-12 && (d.u[1] - u[1]).abs() < 1e-12);
        let log_n = -0.625 + 3.0 - (2.0 * std::f64::consts::PI).ln();
        let r = norm(&u);
        let want = log_n - (1.0 - r.tanh().powi(2)).ln() - (r.tanh() / r).ln();
        assert!(
            (d.log_prob - want).abs() < 1e-12,
            "{} vs {want}",
            d.log_prob
        );
        assert!(norm(&d.a) < 1.0);
        assert_eq!(log_std(0.0), -1.5);
    }
}
