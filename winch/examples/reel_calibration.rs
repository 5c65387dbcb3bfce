//! How `[env.reel]`'s defaults were chosen (`docs/reel.md`), rerun with
//! `cargo run -p buoy-winch --release --example reel_calibration` (about a minute):
//! the scripted greedy buoy on path1, path2 and seeded Env1/Env2 episodes, every winch
//! controller on the reel, an ideal predictor (the true L_AB ahead) in the predictive
//! controller's and the next-step transformer's place, the tension controllers tuned on other
//! seeded episodes first; for several drive time constants and torque limits it prints each
//! controller's peak cable tension, steps above the band, slack beyond the allowance and reel
//! travel.

use buoy_sim::controllers::{Controller as _, GreedyController};
use buoy_sim::{Env, EnvConfig, Mode, ReelConfig};
use buoy_winch::closed_loop::{Course, WinchController, tune};

/// The greedy buoy's course in `mode`, with an ideal predictor `horizon` steps ahead.
fn course(env: &EnvConfig, mode: Mode, seed: u64, horizon: usize) -> Course {
    let mut e = Env::new(env.clone(), mode, seed).expect("env");
    let mut obs = e.reset();
    let mut greedy = GreedyController::new(env);
    let u = e.winch_input();
    let (mut buoy, mut l_ab) = (vec![[u[0], u[1]]], vec![e.lengths().ab]);
    for _ in 0..env.horizon {
        let s = e.step(greedy.act(&obs)).expect("step");
        obs = s.obs;
        let u = s.winch_input();
        buoy.push([u[0], u[1]]);
        l_ab.push(s.l()[0]);
    }
    let predicted = (0..l_ab.len() - 1)
        .map(|t| l_ab[t + 1..(t + 1 + horizon).min(l_ab.len())].to_vec())
        .collect();
    Course {
        buoy,
        l_ab,
        predicted,
    }
}

fn main() {
    let horizon = 5;
    println!(
        "tau_s max_accel | mode controller peak_cable above_band slack_beyond travel | tuned gains"
    );
    for (tau, accel) in [(0.0, 1e9), (0.3, 1.0), (0.3, 2.0), (0.5, 1.0), (0.3, 0.5)] {
        let env = EnvConfig {
            reel: ReelConfig {
                drive_tau_s: tau,
                max_accel: accel,
                ..ReelConfig::default()
            },
            ..EnvConfig::default()
        };
        let training: Vec<Course> = [Mode::Env1, Mode::Env2]
            .into_iter()
            .flat_map(|m| (0..5).map(move |k| (m, 3_000_000 + k)))
            .map(|(m, s)| course(&env, m, s, horizon))
            .collect();
        let gains = tune(&env, &training);
        for (name, runs) in [
            ("path1", vec![(Mode::Path1, 0)]),
            ("path2", vec![(Mode::Path2, 0)]),
            (
                "env1x5",
                (0..5).map(|k| (Mode::Env1, 1_000_000 + k)).collect(),
            ),
            (
                "env2x5",
                (0..5).map(|k| (Mode::Env2, 1_000_000 + k)).collect(),
            ),
        ] {
            let courses: Vec<Course> = runs
                .iter()
                .map(|&(m, s)| course(&env, m, s, horizon))
                .collect();
            for c in WinchController::ALL {
                let (mut peak, mut above, mut slack, mut travel, mut n) =
                    (0.0f64, 0.0, 0.0, 0.0, 0.0);
                for co in &courses {
                    let s = co.run(&env, c, gains).score();
                    peak = peak.max(s.peak_tension);
                    above += s.above_band * s.steps as f64;
                    slack += s.slack_beyond * s.steps as f64;
                    travel += s.reel_travel;
                    n += s.steps as f64;
                }
                println!(
                    "{tau} {accel} | {name} {} {peak:.3} {:.3} {:.3} {:.2} | {gains:?}",
                    c.name(),
                    above / n,
                    slack / n,
                    travel / courses.len() as f64
                );
            }
        }
    }
}
