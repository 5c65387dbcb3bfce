//! How `[env.reel]`'s defaults were chosen (`docs/reel.md`), rerun with
//! `cargo test -p buoy-winch --release --test reel_calibration -- --ignored --nocapture`:
//! the scripted greedy buoy on path1, path2 and seeded Env1/Env2 episodes, each winch
//! controller fed the true next L_AB in place of a model (an ideal predictor), at several drags
//! and margins; it prints each one's peak cable tension, winch tension and slack.

use buoy_sim::controllers::{Controller as _, GreedyController};
use buoy_sim::{Env, EnvConfig, Mode, ReelConfig};
use buoy_winch::closed_loop::{Controller, Known, Loop};

fn episode(env: &EnvConfig, mode: Mode, seed: u64) -> (Vec<[f64; 2]>, Vec<f64>) {
    let mut e = Env::new(env.clone(), mode, seed).expect("env");
    let mut obs = e.reset();
    let mut greedy = GreedyController::new(env);
    let u = e.winch_input();
    let (mut b, mut l) = (vec![[u[0], u[1]]], vec![e.lengths().ab]);
    for _ in 0..env.horizon {
        let s = e.step(greedy.act(&obs)).expect("step");
        obs = s.obs;
        let u = s.winch_input();
        b.push([u[0], u[1]]);
        l.push(s.l()[0]);
    }
    (b, l)
}

#[test]
#[ignore = "prints the calibration table; minutes in debug builds"]
fn reel_calibration_table() {
    let base = EnvConfig::default();
    let runs: Vec<(Mode, u64)> = [(Mode::Path1, 0), (Mode::Path2, 0)]
        .into_iter()
        .chain((0..5).map(|k| (Mode::Env1, 1_000_000 + k)))
        .chain((0..5).map(|k| (Mode::Env2, 1_000_000 + k)))
        .collect();
    let eps: Vec<_> = runs
        .iter()
        .map(|&(m, s)| (m, episode(&base, m, s)))
        .collect();
    println!(
        "drag margin (PI: target kp ki) mode controller peak_cable peak_winch above slack_beyond travel"
    );
    let pi = [
        (0.3, 0.02, 0.1),
        (1.0, 0.02, 0.05),
        (1.0, 0.05, 0.0),
        (1.5, 0.02, 0.02),
    ];
    for drag in [4.0, 1.0] {
        for (margin, (target, kp, ki)) in [0.0, 0.02, 0.05, 0.1].into_iter().zip(pi) {
            let mut env = base.clone();
            env.reel = ReelConfig {
                drag,
                margin,
                tension_target: target,
                tension_kp: kp,
                tension_ki: ki,
                max_tension: 2.5,
                ..ReelConfig::default()
            };
            for c in Controller::ALL {
                for mode in [Mode::Path1, Mode::Path2, Mode::Env1, Mode::Env2] {
                    let (mut peak, mut winch, mut above, mut slack, mut travel, mut n) =
                        (0.0f64, 0.0f64, 0.0, 0.0, 0.0, 0.0);
                    for (_, (b, l)) in eps.iter().filter(|(m, _)| *m == mode) {
                        let mut lp = Loop::new(c, &env, b[0]);
                        for t in 0..b.len() - 1 {
                            let a = [env.winch[0], env.winch[1]];
                            let known = Known {
                                l_ab: l[t],
                                l_ab_prev: l[t.saturating_sub(1)],
                                predicted: l[t + 1],
                                span_next: (b[t + 1][0] - a[0]).hypot(b[t + 1][1] - a[1]),
                            };
                            lp.step(b[t + 1], &known);
                        }
                        let s = lp.score();
                        winch = winch.max(s.peak_winch_tension);
                        peak = peak.max(s.peak_tension);
                        above += s.above_band * s.steps as f64;
                        slack += s.slack_beyond * s.steps as f64;
                        travel += s.reel_travel;
                        n += s.steps as f64;
                    }
                    println!(
                        "{drag} {margin} ({target} {kp} {ki}) {mode:?} {} {peak:.3} {winch:.3} {:.3} {:.3} {travel:.2}",
                        c.name(),
                        above / n,
                        slack / n
                    );
                }
            }
        }
    }
}
