//! Paths, determinism, `VecEnv` equivalence and auto-reset, and config validation.

use buoy_sim::controllers::ControllerKind;
use buoy_sim::{Action, Env, EnvConfig, EpisodeMetrics, Mode, SimError, VecEnv};

fn roll(mode: Mode, seed: u64) -> Vec<[f64; 11]> {
    let mut env = Env::new(EnvConfig::default(), mode, seed).expect("valid");
    let mut out = vec![env.observation()];
    for t in 0..100u32 {
        out.push(env.step(t % 5).expect("valid").obs);
    }
    out
}

#[test]
fn path1_positions_follow_the_waypoint_rule() {
    let mut env = Env::new(EnvConfig::default(), Mode::Path1, 0).expect("valid");
    let s0 = env.observation();
    assert_eq!(
        &s0[0..4],
        &[0.15, -0.10, 0.0, 0.0],
        "buoy starts at r_0 + (0.15, -0.10)"
    );
    assert!((s0[4] - 0.15f64.hypot(0.10)).abs() < 1e-15);
    let mut r = vec![[0.0f64; 2]];
    let mut depth = vec![];
    for _ in 0..100 {
        let s = env.step(0).expect("valid");
        r.push(s.robot.p);
        depth.push(s.depth);
    }
    // Steps 1..9 head for waypoint 1 = (0.3, 0.1) at 0.02 per step.
    let dir = [0.3 / 0.1f64.hypot(0.3), 0.1 / 0.1f64.hypot(0.3)];
    for (t, rt) in r.iter().enumerate().take(10).skip(1) {
        let want = [0.02 * t as f64 * dir[0], 0.02 * t as f64 * dir[1]];
        assert!(
            (rt[0] - want[0]).abs() < 1e-12 && (rt[1] - want[1]).abs() < 1e-12,
            "t={t}"
        );
    }
    // Step 10 turns toward waypoint 2 = (0.1, 0.4).
    let d = [0.1 - r[9][0], 0.4 - r[9][1]];
    let n = d[0].hypot(d[1]);
    assert!((r[10][0] - (r[9][0] + 0.02 * d[0] / n)).abs() < 1e-12);
    // Every move is 0.02 until the final snap onto (0, 0).
    for t in 1..98 {
        let step = (r[t][0] - r[t - 1][0]).hypot(r[t][1] - r[t - 1][1]);
        assert!((step - 0.02).abs() < 1e-12, "t={t} moved {step}");
    }
    assert_eq!(r[100], [0.0, 0.0]);
    for (i, h) in depth.iter().enumerate() {
        let t = (i + 1) as f64;
        assert!((h - (0.6 + 0.2 * (2.0 * std::f64::consts::PI * t / 50.0).sin())).abs() < 1e-12);
    }
}

#[test]
fn path2_positions_follow_the_circle_and_velocity_is_the_finite_difference() {
    let mut env = Env::new(EnvConfig::default(), Mode::Path2, 0).expect("valid");
    let s0 = env.observation();
    assert!(
        (s0[0] - 0.15).abs() < 1e-15 && (s0[1] + 0.10).abs() < 1e-15,
        "r_0 = (0, 0)"
    );
    let mut prev = [0.0, 0.0];
    for t in 1..=100 {
        let s = env.step(1).expect("valid");
        let a = 2.0 * std::f64::consts::PI * t as f64 / 200.0;
        let want = [0.4 * a.cos() - 0.4, 0.4 * a.sin()];
        assert!((s.robot.p[0] - want[0]).abs() < 1e-12 && (s.robot.p[1] - want[1]).abs() < 1e-12);
        let h = 0.6 + 0.1 * (2.0 * std::f64::consts::PI * t as f64 / 100.0).sin();
        assert!((s.depth - h).abs() < 1e-12);
        let v = [
            (s.robot.p[0] - prev[0]) / 0.1,
            (s.robot.p[1] - prev[1]) / 0.1,
        ];
        assert!((s.obs[7] - v[0]).abs() < 1e-12 && (s.obs[8] - v[1]).abs() < 1e-12);
        prev = s.robot.p;
    }
}

#[test]
fn same_seed_gives_identical_trajectories_and_other_seeds_differ() {
    for mode in Mode::TRAINING {
        assert_eq!(roll(mode, 4), roll(mode, 4), "{mode}: same seed");
        assert_ne!(roll(mode, 4), roll(mode, 5), "{mode}: other seed");
    }
    assert_eq!(
        roll(Mode::Path1, 1),
        roll(Mode::Path1, 2),
        "paths draw no random numbers"
    );
}

#[test]
fn vec_env_matches_single_envs_bit_for_bit_on_any_thread_count() {
    let cfg = EnvConfig::default();
    let n = 19; // two full blocks and a partial one
    for (mode, threads) in [(Mode::Env2, 1), (Mode::Env2, 2), (Mode::Turns, 2)] {
        let mut venv = VecEnv::new(cfg.clone(), mode, n, 77, threads).expect("valid");
        let mut envs: Vec<Env> = (0..n)
            .map(|i| Env::new(cfg.clone(), mode, VecEnv::env_seed(77, i)).expect("valid"))
            .collect();
        for (i, e) in envs.iter().enumerate() {
            assert_eq!(venv.acting_obs(i), Some(&e.observation()));
        }
        for t in 0..250usize {
            let acts: Vec<Action> = (0..n)
                .map(|i| Action::Discrete(((i * 3 + t) % 5) as u32))
                .collect();
            let steps = venv.step(&acts).expect("valid").to_vec();
            for (i, (e, vs)) in envs.iter_mut().zip(&steps).enumerate() {
                let s = e.step(acts[i]).expect("valid");
                assert_eq!(vs.step, s, "{mode} env {i} step {t} threads {threads}");
                if s.truncated {
                    let o = e.reset();
                    assert_eq!(vs.reset_obs, Some(o), "auto-reset observation");
                    assert_eq!(vs.acting_obs(), &o);
                } else {
                    assert_eq!(vs.reset_obs, None);
                }
                assert_eq!(venv.acting_obs(i), Some(vs.acting_obs()));
            }
        }
    }
}

/// The turning world's robot over one episode: positions and depths, t = 1..=T.
fn turning_robot(seed: u64) -> (Vec<[f64; 2]>, Vec<f64>) {
    let mut env = Env::new(EnvConfig::default(), Mode::Turns, seed).expect("valid");
    let mut r = vec![];
    let mut depth = vec![];
    for _ in 0..100 {
        let s = env.step(0).expect("valid");
        r.push(s.robot.p);
        depth.push(s.depth);
    }
    (r, depth)
}

#[test]
fn the_turning_world_turns_as_sharply_as_path1_inside_its_box_and_redraws_every_episode() {
    let cfg = EnvConfig::default();
    let mut sharp_turns = 0;
    for seed in 0..20 {
        let (r, depth) = turning_robot(seed);
        let moves: Vec<[f64; 2]> = r
            .windows(2)
            .map(|w| [w[1][0] - w[0][0], w[1][1] - w[0][1]])
            .collect();
        let speeds: Vec<f64> = moves.iter().map(|m| m[0].hypot(m[1])).collect();
        // One speed per episode in 0.5..1.5 × path1's, except when snapping onto a waypoint.
        let top = speeds.iter().cloned().fold(0.0, f64::max);
        assert!(
            (0.01..=0.03 + 1e-12).contains(&top),
            "seed {seed}: top speed {top}"
        );
        assert!(speeds.iter().all(|&v| v <= top + 1e-12));
        // Turns: between consecutive moves at full speed, headings change by more than 60°.
        sharp_turns += moves
            .windows(2)
            .filter(|w| {
                let (a, b) = (w[0], w[1]);
                let (na, nb) = (a[0].hypot(a[1]), b[0].hypot(b[1]));
                na > 0.9 * top && nb > 0.9 * top && (a[0] * b[0] + a[1] * b[1]) / (na * nb) < 0.5
            })
            .count();
        for p in &r {
            assert!(
                p[0].abs() <= cfg.start_box && p[1].abs() <= cfg.start_box,
                "seed {seed}: {p:?}"
            );
        }
        for h in &depth {
            assert!(
                (cfg.depth_min..=cfg.depth_max).contains(h),
                "seed {seed}: depth {h}"
            );
        }
    }
    assert!(
        sharp_turns >= 40,
        "only {sharp_turns} turns over 60° in 20 episodes"
    );
    // The next episode of the same environment draws a new polyline.
    let mut env = Env::new(cfg.clone(), Mode::Turns, 3).expect("valid");
    let first: Vec<[f64; 2]> = (0..100)
        .map(|_| env.step(0).expect("valid").robot.p)
        .collect();
    env.reset();
    let second: Vec<[f64; 2]> = (0..100)
        .map(|_| env.step(0).expect("valid").robot.p)
        .collect();
    assert_ne!(first, second);
    // Neither held-out path is drawn: the polyline never follows path1's waypoints.
    let mut p1 = Env::new(cfg, Mode::Path1, 0).expect("valid");
    let path1: Vec<[f64; 2]> = (0..100)
        .map(|_| p1.step(0).expect("valid").robot.p)
        .collect();
    assert!((0..20).all(|seed| turning_robot(seed).0 != path1));
}

#[test]
fn vec_env_auto_resets_with_the_final_observation_kept_for_learning() {
    let mut venv = VecEnv::new(EnvConfig::default(), Mode::Env1, 3, 1, 1).expect("valid");
    let mut last = Vec::new();
    for t in 1..=100 {
        last = venv
            .step(&[1, 2, 3].map(Action::Discrete))
            .expect("valid")
            .to_vec();
        assert!(last.iter().all(|s| s.step.truncated == (t == 100)));
    }
    for s in &last {
        let reset = s.reset_obs.expect("reset after truncation");
        assert_ne!(
            reset, s.step.obs,
            "final and reset observations are distinct"
        );
        assert_eq!(reset[5..7], [0.0, 0.0], "the new episode starts at rest");
    }
    let next = venv
        .step(&[0, 0, 0].map(Action::Discrete))
        .expect("valid")
        .to_vec();
    assert!(
        next.iter().all(|s| s.step.t == 1),
        "the next step is the new episode's first"
    );
    let mut buf = vec![0f32; 3 * 11];
    venv.write_observations(&mut buf).expect("right size");
    assert_eq!(buf[0], next[0].step.obs[0] as f32);
    assert!(venv.write_observations(&mut [0f32; 5]).is_err());
}

#[test]
fn vec_env_refuses_bad_batches_without_moving() {
    let mut venv = VecEnv::new(EnvConfig::default(), Mode::Env2, 4, 1, 1).expect("valid");
    let before = *venv.acting_obs(0).expect("exists");
    assert_eq!(
        venv.step(&[0, 1].map(Action::Discrete)).err(),
        Some(SimError::WrongBatch {
            expected: 4,
            got: 2
        })
    );
    assert_eq!(
        venv.step(&[0, 1, 2, 9].map(Action::Discrete)).err(),
        Some(SimError::InvalidAction {
            action: 9,
            num_actions: 5
        })
    );
    assert_eq!(venv.acting_obs(0), Some(&before));
    assert_eq!(
        venv.step(&[0, 0, 0, 0].map(Action::Discrete))
            .expect("valid")[0]
            .step
            .t,
        1
    );
}

#[test]
fn streak_in_observation_switch_extends_the_policy_observation() {
    let cfg = EnvConfig {
        obs_include_streak: true,
        ..EnvConfig::default()
    };
    assert_eq!(cfg.policy_obs_dim(), 12);
    let mut venv = VecEnv::new(cfg, Mode::Path1, 1, 0, 1).expect("valid");
    let mut buf = [0f32; 12];
    venv.write_observations(&mut buf).expect("size");
    assert_eq!(buf[11], 0.0);
    let mut mpc = ControllerKind::Mpc
        .build(&EnvConfig::default(), 0, None)
        .expect("discrete");
    let mut streak = 0;
    for _ in 0..100 {
        let a = mpc.act(venv.acting_obs(0).expect("exists"));
        let s = venv.step(&[a]).expect("valid")[0];
        streak = s.step.streak;
        if s.step.truncated {
            break;
        }
        venv.write_observations(&mut buf).expect("size");
        assert_eq!(buf[11], (f64::from(streak) / 100.0) as f32);
    }
    assert!(streak > 0, "MPC ends path1 inside the tolerance");
}

fn path_error(kind: ControllerKind, mode: Mode) -> f64 {
    let cfg = EnvConfig::default();
    let mut env = Env::new(cfg.clone(), mode, 0).expect("valid");
    let mut c = kind.build(&cfg, 0, None).expect("discrete");
    let mut obs = env.observation();
    let mut errors = vec![];
    for _ in 0..100 {
        let s = env.step(c.act(&obs)).expect("valid");
        errors.push(s.error());
        obs = s.obs;
    }
    EpisodeMetrics::from_errors(&errors, &cfg).tracking_error
}

#[test]
fn mpc_tracks_both_paths_within_0_025() {
    let (p1, p2) = (
        path_error(ControllerKind::Mpc, Mode::Path1),
        path_error(ControllerKind::Mpc, Mode::Path2),
    );
    assert!(p1 <= 0.025 && p2 <= 0.025, "mpc path1 {p1}, path2 {p2}");
}

#[test]
fn greedy_tracks_both_paths_within_0_035() {
    let (p1, p2) = (
        path_error(ControllerKind::Greedy, Mode::Path1),
        path_error(ControllerKind::Greedy, Mode::Path2),
    );
    assert!(p1 <= 0.035 && p2 <= 0.035, "greedy path1 {p1}, path2 {p2}");
}

#[test]
fn random_controller_is_far_worse_than_the_scripted_ones() {
    let p = path_error(ControllerKind::Random, Mode::Path1);
    assert!(p > 0.1, "random path1 {p}");
}

#[test]
fn config_round_trips_through_toml_and_rejects_bad_values() {
    let cfg = EnvConfig {
        mu: 5.0,
        bonus_cap: Some(10),
        ..EnvConfig::default()
    };
    let back = EnvConfig::from_toml_str(&cfg.to_toml_string()).expect("round trip");
    assert_eq!(back, cfg);
    assert_eq!(
        EnvConfig::from_toml_str("").expect("empty is the default"),
        EnvConfig::default()
    );
    let partial = EnvConfig::from_toml_str("mu = 2.0\n[paths]\npath2_radius = 0.3\n").expect("ok");
    assert_eq!((partial.mu, partial.paths.path2_radius), (2.0, 0.3));
    let field = |text: &str| match EnvConfig::from_toml_str(text) {
        Err(SimError::InvalidSetting(e)) => e.key.to_string(),
        Err(SimError::ConfigParse(m)) => format!("parse: {m}"),
        other => panic!("{text:?} accepted: {other:?}"),
    };
    assert_eq!(field("dt_s = -0.1"), "dt_s");
    assert_eq!(field("n_ab = 1"), "n_ab");
    assert_eq!(field("n_bc = 0"), "n_bc");
    assert_eq!(field("damping = 1.0"), "damping");
    assert_eq!(field("substeps = 1"), "substeps", "h·2√K = 4: unstable");
    assert_eq!(field("depth_max = 0.2"), "depth_max");
    assert_eq!(field("robot_redraw_p = 1.5"), "robot_redraw_p");
    assert_eq!(field("bonus_cap = 0"), "bonus_cap");
    assert!(
        field("no_such_key = 1").starts_with("parse:"),
        "unknown keys are refused"
    );
    assert!(field("mu = \"high\"").starts_with("parse:"));
    assert!(
        Env::new(
            EnvConfig {
                horizon: 0,
                ..EnvConfig::default()
            },
            Mode::Env1,
            0
        )
        .is_err()
    );
}
