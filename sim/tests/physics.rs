//! Closed-form checks of the particle dynamics, the walls and the Env2 robot (sections 2–4).

use buoy_sim::action::ACTION_DIRS;
use buoy_sim::particle::{Particle, ParticleParams};
use buoy_sim::{Action, Env, EnvConfig, Mode, SimError, VecEnv};

const EAST: u32 = 3;

/// A buoy at the centre, at rest, in Env1 (robot far enough not to matter).
fn centre_env() -> Env {
    let mut env = Env::new(EnvConfig::default(), Mode::Env1, 0).expect("valid");
    env.place(
        Particle {
            p: [-0.9, 0.0],
            v: [0.0; 2],
        },
        Particle {
            p: [0.5, 0.5],
            v: [0.0; 2],
        },
        0.5,
    );
    env
}

fn x_after(env: &mut Env, actions: &[u32]) -> f64 {
    let mut x = env.observation()[0];
    for &a in actions {
        x = env.step(a).expect("valid").obs[0];
    }
    x
}

#[test]
fn first_step_from_rest_moves_0_02() {
    let mut env = centre_env();
    let dx = x_after(&mut env, &[EAST]) + 0.9;
    assert!((dx - 0.02).abs() < 1e-9, "first-step displacement {dx}");
}

#[test]
fn displacement_per_step_at_vmax_is_0_05() {
    let mut env = centre_env();
    let mut prev = env.observation()[0];
    for t in 1..=30 {
        let s = env.step(EAST).expect("valid");
        // Speeds 0.2, 0.35, 0.4625, then the clamp at 0.5 from the fourth step on.
        if t >= 4 {
            assert!(
                (s.obs[0] - prev - 0.05).abs() < 1e-9,
                "step {t}: {}",
                s.obs[0] - prev
            );
            assert!((s.obs[9] - 0.5).abs() < 1e-12, "speed {}", s.obs[9]);
        }
        prev = s.obs[0];
    }
}

#[test]
fn one_impulse_then_stay_drifts_0_08_in_total() {
    let mut env = centre_env();
    let mut actions = vec![EAST];
    actions.extend(std::iter::repeat_n(0, 99));
    let drift = x_after(&mut env, &actions) + 0.9;
    // 0.02 · Σ_{k<100} 0.75^k, the series summed exactly as far as the episode goes.
    let series: f64 = (0..100).map(|k| 0.02 * 0.75f64.powi(k)).sum();
    assert!(
        (drift - series).abs() < 1e-9,
        "drift {drift} vs series {series}"
    );
    assert!((drift - 0.08).abs() < 1e-9, "drift {drift}");
}

#[test]
fn coasting_from_vmax_covers_0_15() {
    let mut env = centre_env();
    let at_vmax = x_after(&mut env, &[EAST; 6]);
    let coast = x_after(&mut env, &[0; 94]) - at_vmax;
    let series: f64 = (1..=94).map(|k| 0.5 * 0.75f64.powi(k) * 0.1).sum();
    assert!(
        (coast - series).abs() < 1e-9,
        "coast {coast} vs series {series}"
    );
    assert!((coast - 0.15).abs() < 1e-9, "coast {coast}");
}

#[test]
fn walls_clamp_position_and_zero_outward_velocity() {
    let cfg = EnvConfig::default();
    let k = ParticleParams::buoy(&cfg);
    let mut p = Particle {
        p: [0.99, -0.99],
        v: [0.5, -0.3],
    };
    p.integrate(ACTION_DIRS[EAST as usize], &k);
    assert_eq!(p.p[0], 1.0);
    assert_eq!(p.v[0], 0.0, "outward x velocity is zeroed");
    // y: v = -0.3·0.75 = -0.225 → p = -1.0125 → clamped to -1 and zeroed.
    assert_eq!(p.p[1], -1.0);
    assert_eq!(p.v[1], 0.0);
    // Inward velocity at the wall is kept.
    let mut q = Particle {
        p: [1.0, 0.0],
        v: [-0.4, 0.0],
    };
    q.integrate(ACTION_DIRS[0], &k);
    assert!(q.v[0] < 0.0 && q.p[0] < 1.0);
}

#[test]
fn env2_robot_stays_in_its_box_below_its_speed_limit() {
    let mut venv = VecEnv::new(EnvConfig::default(), Mode::Env2, 64, 11, 1).expect("valid");
    let mut max_speed: f64 = 0.0;
    let mut redraws = 0usize;
    let mut prev_v: Vec<[f64; 2]> = vec![[0.0; 2]; 64];
    for t in 0..2000 {
        let acts: Vec<Action> = (0..64)
            .map(|i| Action::Discrete(((i + t) % 5) as u32))
            .collect();
        for (i, s) in venv.step(&acts).expect("valid").iter().enumerate() {
            let r = s.step.robot;
            max_speed = max_speed.max(r.speed());
            assert!(
                r.p[0].abs() <= 0.9 && r.p[1].abs() <= 0.9,
                "robot left its box: {:?}",
                r.p
            );
            assert!(
                (0.3..=1.0).contains(&s.step.depth),
                "depth {}",
                s.step.depth
            );
            redraws += usize::from(r.v != prev_v[i]);
            prev_v[i] = r.v;
        }
    }
    assert!(max_speed <= 0.2 + 1e-12, "robot speed {max_speed}");
    assert!(
        max_speed > 0.19,
        "the robot does reach its speed limit ({max_speed})"
    );
    assert!(redraws > 0);
}

#[test]
fn env1_robot_and_depth_stay_put_and_episode_truncates_at_100() {
    let mut env = Env::new(EnvConfig::default(), Mode::Env1, 2).expect("valid");
    let s0 = env.observation();
    let h0 = env.depth();
    for t in 1..=100u32 {
        let s = env.step(t % 5).expect("valid");
        assert_eq!(&s.obs[2..4], &s0[2..4]);
        assert_eq!(s.depth, h0);
        assert!(!s.terminated);
        assert_eq!(s.truncated, t == 100);
    }
    assert_eq!(env.step(0), Err(SimError::EpisodeOver { horizon: 100 }));
    env.reset();
    assert_eq!(env.t(), 0);
    assert!(env.step(0).is_ok());
}

#[test]
fn invalid_action_is_refused_and_changes_nothing() {
    let mut env = Env::new(EnvConfig::default(), Mode::Env2, 3).expect("valid");
    let before = env.clone().step(1).expect("valid");
    assert_eq!(
        env.step(5),
        Err(SimError::InvalidAction {
            action: 5,
            num_actions: 5
        })
    );
    assert_eq!(env.t(), 0);
    assert_eq!(
        env.step(1).expect("valid"),
        before,
        "the refused action left no trace"
    );
}

#[test]
fn position_first_order_moves_with_the_old_velocity() {
    let cfg = EnvConfig {
        integration_order: buoy_sim::IntegrationOrder::PositionFirst,
        ..EnvConfig::default()
    };
    let k = ParticleParams::buoy(&cfg);
    let mut p = Particle::default();
    p.integrate(ACTION_DIRS[EAST as usize], &k);
    assert_eq!(
        p.p[0], 0.0,
        "from rest the position-first order does not move on the first step"
    );
    assert!((p.v[0] - 0.2).abs() < 1e-15);
    p.integrate(ACTION_DIRS[0], &k);
    assert!((p.p[0] - 0.02).abs() < 1e-15);
}
