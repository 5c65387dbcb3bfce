//! `[env.disturbance]` against closed forms: a current carries a buoy without thrust to the
//! water's velocity at the rate its damping sets and bows the surface cable downstream; the
//! sensor noise has the configured spread and never reaches the reward; a delay of k applies
//! action t at step t + k; depth variation offsets and scales the depth law; and a VecEnv runs
//! the same disturbed arithmetic as an Env.

use buoy_sim::cable::{CableBlock, CableEnds};
use buoy_sim::particle::Particle;
use buoy_sim::{Action, DisturbanceConfig, Env, EnvConfig, Mode, VecEnv};

fn with(d: DisturbanceConfig) -> EnvConfig {
    EnvConfig {
        disturbance: d,
        ..EnvConfig::default()
    }
}

fn at_rest(env: &mut Env, buoy: [f64; 2]) {
    env.place(
        Particle {
            p: buoy,
            v: [0.0; 2],
        },
        Particle {
            p: [0.5, 0.5],
            v: [0.0; 2],
        },
        0.5,
    );
}

#[test]
fn a_constant_current_carries_a_buoy_without_thrust_to_the_waters_velocity() {
    // 0.2 units/s towards the north: v_t = 0.2 · (1 − 0.75^t), damping 0.25 per step.
    let cfg = with(DisturbanceConfig {
        current_speed: 0.2,
        current_heading: std::f64::consts::FRAC_PI_2,
        ..DisturbanceConfig::default()
    });
    let mut env = Env::new(cfg, Mode::Env1, 0).expect("valid");
    at_rest(&mut env, [0.0, -0.5]);
    let mut y = -0.5;
    for t in 1..=12 {
        let s = env.step(0).expect("step");
        let v = 0.2 * (1.0 - 0.75f64.powi(t));
        assert!((s.buoy.v[1] - v).abs() < 1e-12, "t {t}: {:?}", s.buoy.v);
        assert!(s.buoy.v[0].abs() < 1e-12);
        y += v * 0.1;
        assert!((s.buoy.p[1] - y).abs() < 1e-12);
    }
    // Thrust against the current: the speed limit is through the water, so heading south at
    // full power the buoy makes 0.5 − 0.2 over the ground.
    for _ in 0..8 {
        env.step(2).expect("step");
    }
    let s = env.step(2).expect("step");
    assert!((s.buoy.v[1] + 0.3).abs() < 1e-9, "{:?}", s.buoy.v);
}

#[test]
fn a_cross_current_bows_the_surface_cable_downstream() {
    let cfg = EnvConfig::default();
    let mut still = CableBlock::<1>::new(&cfg);
    let mut moving = CableBlock::<1>::new(&cfg);
    // Surface cable from A (0, −1) to B (0, 0), both held; water flowing east.
    let ends = [CableEnds {
        b: [0.0, 0.0],
        c: [0.3, 0.3, -0.5],
    }];
    still.reset_lane(0, &ends[0]);
    moving.reset_lane(0, &ends[0]);
    moving.set_water(0, [0.2, 0.0]);
    for _ in 0..300 {
        still.step(&ends, &ends);
        moving.step(&ends, &ends);
    }
    let (s, m) = (still.surface_nodes(0), moving.surface_nodes(0));
    let n = m.len();
    for i in 1..n - 1 {
        assert!(
            s[i][0].abs() < 1e-9,
            "still water leaves it straight: {:?}",
            s[i]
        );
        assert!(m[i][0] > 1e-4, "node {i} downstream: {:?}", m[i]);
    }
    // Deepest in the middle (a symmetric bow between two held ends).
    let mid = m[n / 2][0];
    assert!(m.iter().all(|p| p[0] <= mid + 1e-12), "{m:?}");
    // The ends stay where they are held.
    assert_eq!(m[0], [0.0, -1.0]);
    assert_eq!(m[n - 1], [0.0, 0.0]);
}

#[test]
fn sensor_noise_has_its_spread_and_never_reaches_the_reward() {
    let noisy = with(DisturbanceConfig {
        obs_noise_std: 0.03,
        ..DisturbanceConfig::default()
    });
    let mut a = Env::new(noisy, Mode::Env2, 4).expect("valid");
    let mut b = Env::new(EnvConfig::default(), Mode::Env2, 4).expect("valid");
    let (mut sum, mut sq, mut n) = (0.0, 0.0, 0.0);
    for k in 0..3000u32 {
        if k % 100 == 0 && k > 0 {
            a.reset();
            b.reset();
        }
        let action = k % 5;
        let (sa, sb) = (a.step(action).expect("a"), b.step(action).expect("b"));
        // The same world: the noise has a stream of its own.
        assert_eq!(sa.buoy, sb.buoy);
        assert_eq!(sa.reward, sb.reward);
        assert_eq!(sa.obs[4], sb.obs[4], "the distance stays true");
        for i in [0, 1, 2, 3, 5, 6, 7, 8] {
            let e = sa.obs[i] - sb.obs[i];
            sum += e;
            sq += e * e;
            n += 1.0;
        }
    }
    let mean = sum / n;
    let std = (sq / n - mean * mean).sqrt();
    assert!(mean.abs() < 0.002, "mean {mean}");
    assert!((std - 0.03).abs() < 0.0015, "std {std}");
}

#[test]
fn a_delay_of_k_applies_action_t_at_step_t_plus_k() {
    let delayed = with(DisturbanceConfig {
        action_delay_steps: 2,
        ..DisturbanceConfig::default()
    });
    let chosen = [1u32, 1, 3, 3, 3, 2, 4, 0, 1, 1, 3, 2];
    let mut a = Env::new(delayed, Mode::Env1, 0).expect("valid");
    let mut b = Env::new(EnvConfig::default(), Mode::Env1, 0).expect("valid");
    at_rest(&mut a, [0.0, 0.0]);
    at_rest(&mut b, [0.0, 0.0]);
    // The undelayed buoy gets the same actions two steps late, holding still before.
    let late: Vec<u32> = [0, 0].into_iter().chain(chosen).collect();
    for (t, &c) in chosen.iter().enumerate() {
        let sa = a.step(c).expect("a");
        let sb = b.step(late[t]).expect("b");
        assert_eq!(sa.buoy, sb.buoy, "step {t}");
        assert_eq!(
            sa.action,
            Action::Discrete(c),
            "the step reports the action chosen"
        );
    }
}

#[test]
fn depth_variation_offsets_and_scales_the_depth_law_once_per_episode() {
    let fixed = with(DisturbanceConfig {
        depth_offset_range: [0.1, 0.1],
        depth_scale_range: [2.0, 2.0],
        ..DisturbanceConfig::default()
    });
    let mut a = Env::new(fixed, Mode::Path1, 0).expect("valid");
    let mut b = Env::new(EnvConfig::default(), Mode::Path1, 0).expect("valid");
    let mean = EnvConfig::default().paths.path1_depth.mean;
    for _ in 0..100 {
        let (sa, sb) = (a.step(0).expect("a"), b.step(0).expect("b"));
        let want = mean + 0.1 + 2.0 * (sb.depth - mean);
        assert!((sa.depth - want).abs() < 1e-12, "{} vs {want}", sa.depth);
        assert!((sa.winch_input()[11] - want).abs() < 1e-12);
    }
    // Drawn ranges: one offset per episode, inside the range.
    let drawn = with(DisturbanceConfig {
        depth_offset_range: [-0.2, 0.2],
        ..DisturbanceConfig::default()
    });
    let mut c = Env::new(drawn, Mode::Env1, 3).expect("valid");
    let mut offsets = Vec::new();
    for _ in 0..20 {
        c.reset();
        let first = c.step(0).expect("step").depth;
        for _ in 0..5 {
            // Env1's robot holds its depth: the varied depth holds too.
            assert_eq!(c.step(0).expect("step").depth, first);
        }
        offsets.push(first);
    }
    let spread = offsets.iter().copied().fold(f64::MIN, f64::max)
        - offsets.iter().copied().fold(f64::MAX, f64::min);
    assert!(spread > 0.05, "episodes differ: {offsets:?}");
    let too_deep = 1.0 + 0.2 + 1e-12;
    assert!(
        offsets.iter().all(|d| (0.05..too_deep).contains(d)),
        "{offsets:?}"
    );
}

#[test]
fn a_vec_env_runs_the_same_disturbed_arithmetic_as_an_env() {
    let cfg = with(DisturbanceConfig {
        current_speed: 0.1,
        current_heading: 0.7,
        current_sigma: 0.05,
        current_tau: 3.0,
        depth_offset_range: [-0.1, 0.1],
        depth_scale_range: [0.5, 1.5],
        obs_noise_std: 0.01,
        action_delay_steps: 1,
    });
    let randomised = EnvConfig {
        randomize: buoy_sim::RandomizeConfig {
            enabled: true,
            ..buoy_sim::RandomizeConfig::default()
        },
        ..EnvConfig::default()
    };
    for cfg in [cfg, randomised] {
        same_in_vec_and_env(&cfg);
    }
}

fn same_in_vec_and_env(cfg: &EnvConfig) {
    let seeds: Vec<(Mode, u64)> = (0..10).map(|k| (Mode::Env2, 100 + k)).collect();
    let mut v = VecEnv::with_seeds(cfg.clone(), &seeds, 2).expect("vec");
    let mut envs: Vec<Env> = seeds
        .iter()
        .map(|&(m, s)| Env::new(cfg.clone(), m, s).expect("env"))
        .collect();
    for t in 0..150u32 {
        let actions: Vec<Action> = (0..10).map(|i| Action::Discrete((t + i) % 5)).collect();
        let out = v.step(&actions).expect("vec step");
        for (i, e) in envs.iter_mut().enumerate() {
            let s = e.step(actions[i]).expect("env step");
            assert_eq!(out[i].step, s, "env {i} step {t}");
            if s.truncated {
                e.reset();
            }
        }
    }
}

#[test]
fn randomised_episodes_draw_their_current_from_the_ranges() {
    let cfg = EnvConfig {
        randomize: buoy_sim::RandomizeConfig {
            enabled: true,
            current_speed: [0.1, 0.3],
            current_heading: [0.0, 0.0],
            current_sigma: [0.0, 0.0],
            depth_offset: [0.0, 0.0],
            depth_scale: [1.0, 1.0],
            obs_noise_std: [0.0, 0.0],
            action_delay_steps: [0, 0],
        },
        ..EnvConfig::default()
    };
    let mut env = Env::new(cfg, Mode::Env1, 5).expect("valid");
    let mut speeds = Vec::new();
    for _ in 0..12 {
        env.reset();
        at_rest(&mut env, [-0.9, 0.0]);
        let mut s = env.step(0).expect("step");
        for _ in 0..50 {
            s = env.step(0).expect("step");
        }
        // Drifting east at the episode's current speed (0.75^51 of the gap left).
        assert!(s.buoy.v[1].abs() < 1e-12);
        speeds.push(s.buoy.v[0]);
    }
    assert!(speeds.iter().all(|v| (0.1..=0.3).contains(v)), "{speeds:?}");
    let spread = speeds.iter().copied().fold(f64::MIN, f64::max)
        - speeds.iter().copied().fold(f64::MAX, f64::min);
    assert!(spread > 0.05, "episodes differ: {speeds:?}");
}

/// Mean tracking error of `c` on `mode` under `cfg`.
fn tracking(cfg: &EnvConfig, mode: Mode, c: &mut dyn buoy_sim::controllers::Controller) -> f64 {
    let mut env = Env::new(cfg.clone(), mode, 0).expect("valid");
    let mut obs = env.observation();
    let mut sum = 0.0;
    for _ in 0..cfg.horizon {
        let s = env.step(c.act(&obs)).expect("valid");
        sum += s.error();
        obs = s.obs;
    }
    sum / f64::from(cfg.horizon)
}

#[test]
fn an_mpc_told_the_current_tracks_better_than_one_planning_in_still_water() {
    use buoy_sim::controllers::MpcController;
    let cfg = with(DisturbanceConfig {
        current_speed: 0.2,
        current_heading: 0.0,
        ..DisturbanceConfig::default()
    });
    assert_eq!(cfg.disturbance.mean_current(), [0.2, 0.0]);
    for mode in [Mode::Path1, Mode::Path2] {
        let still = tracking(&cfg, mode, &mut MpcController::new(&cfg, 6));
        let told = tracking(
            &cfg,
            mode,
            &mut MpcController::with_current(&cfg, 6, cfg.disturbance.mean_current()),
        );
        assert!(
            told < 0.97 * still,
            "{mode:?}: told {told} vs still-water {still}"
        );
    }
    // Told that the water is still, it is the still-water MPC.
    let calm = EnvConfig::default();
    let a = tracking(&calm, Mode::Path1, &mut MpcController::new(&calm, 6));
    let b = tracking(
        &calm,
        Mode::Path1,
        &mut MpcController::with_current(&calm, 6, [0.0, 0.0]),
    );
    assert_eq!(a, b);
}
