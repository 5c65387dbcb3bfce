//! The continuous action space: the five discrete actions as points of the disc, the
//! projection onto it, refusals, the vector environment, and the controllers that act in it.

use buoy_sim::action::ACTION_DIRS;
use buoy_sim::action::{GRID9, GRID17, GRID33};
use buoy_sim::controllers::{ControllerKind, MpcController};
use buoy_sim::{Action, ActionSpace, Env, EnvConfig, EpisodeMetrics, Mode, SimError, VecEnv};

fn continuous() -> EnvConfig {
    EnvConfig {
        action_space: ActionSpace::Continuous,
        ..EnvConfig::default()
    }
}

#[test]
fn the_five_discrete_actions_as_points_of_the_disc_give_the_discrete_trajectory_bit_for_bit() {
    for mode in Mode::ALL {
        let mut d = Env::new(EnvConfig::default(), mode, 11).expect("discrete");
        let mut c = Env::new(continuous(), mode, 11).expect("continuous");
        assert_eq!(d.observation(), c.observation());
        for t in 0..100u32 {
            let a = (t * 7 + t / 3) % 5;
            let sd = d.step(a).expect("discrete step");
            let sc = c.step(ACTION_DIRS[a as usize]).expect("continuous step");
            assert_eq!(sd.obs, sc.obs, "{mode} step {t}");
            assert_eq!(sd.lengths, sc.lengths, "{mode} step {t}");
            assert_eq!(sd.reward, sc.reward, "{mode} step {t}");
            assert_eq!(sc.action, Action::Continuous(ACTION_DIRS[a as usize]));
        }
    }
}

#[test]
fn a_command_beyond_the_disc_moves_the_buoy_as_its_projection_does() {
    let mut far = Env::new(continuous(), Mode::Path2, 0).expect("env");
    let mut edge = Env::new(continuous(), Mode::Path2, 0).expect("env");
    for _ in 0..20 {
        let a = far.step([3.0, -4.0]).expect("far");
        let b = edge.step([0.6, -0.8]).expect("edge");
        assert_eq!(a.buoy, b.buoy);
    }
    // A half push accelerates half as much: from rest, v = accel · dt · 0.5.
    let mut env = Env::new(continuous(), Mode::Env1, 3).expect("env");
    let before = env.observation();
    let s = env.step([0.5, 0.0]).expect("step");
    assert!((s.buoy.v[0] - 0.1).abs() < 1e-15, "{:?}", s.buoy.v);
    assert_eq!(s.buoy.v[1], 0.0);
    assert_ne!(before[0], s.obs[0]);
}

#[test]
fn bad_actions_are_refused_and_nothing_moves() {
    let mut env = Env::new(continuous(), Mode::Env2, 5).expect("env");
    let before = env.observation();
    assert!(matches!(
        env.step([f64::NAN, 0.0]),
        Err(SimError::NonFiniteAction { .. })
    ));
    assert!(matches!(
        env.step([0.0, f64::INFINITY]),
        Err(SimError::NonFiniteAction { .. })
    ));
    assert!(matches!(
        env.step(2),
        Err(SimError::WrongActionSpace {
            expected: "continuous",
            got: "discrete"
        })
    ));
    assert_eq!(env.observation(), before);
    assert_eq!(env.t(), 0);
    let mut discrete = Env::new(EnvConfig::default(), Mode::Env2, 5).expect("env");
    assert!(matches!(
        discrete.step([0.0, 1.0]),
        Err(SimError::WrongActionSpace { .. })
    ));
    let mut venv = VecEnv::new(continuous(), Mode::Env1, 3, 0, 1).expect("venv");
    let bad = [
        Action::Continuous([0.0; 2]),
        Action::Continuous([f64::NEG_INFINITY, 0.0]),
        Action::Continuous([0.0; 2]),
    ];
    assert!(venv.step(&bad).is_err());
    let ok = [Action::Continuous([0.0; 2]); 3];
    assert_eq!(
        venv.step(&ok).expect("valid")[0].step.t,
        1,
        "nothing moved before"
    );
}

#[test]
fn a_continuous_vec_env_steps_exactly_like_single_environments() {
    let cfg = continuous();
    let n = 11;
    let mut venv = VecEnv::new(cfg.clone(), Mode::Env2, n, 9, 2).expect("venv");
    let mut envs: Vec<Env> = (0..n)
        .map(|i| Env::new(cfg.clone(), Mode::Env2, VecEnv::env_seed(9, i)).expect("env"))
        .collect();
    for t in 0..150 {
        let actions: Vec<Action> = (0..n)
            .map(|i| {
                let th = 0.37 * (t * n + i) as f64;
                Action::Continuous([1.3 * th.cos(), 0.9 * th.sin()])
            })
            .collect();
        let steps = venv.step(&actions).expect("valid").to_vec();
        for (i, e) in envs.iter_mut().enumerate() {
            let s = e.step(actions[i]).expect("valid");
            assert_eq!(s, steps[i].step, "env {i} step {t}");
            if s.truncated {
                e.reset();
            }
        }
    }
}

#[test]
fn the_continuous_switching_cost_is_the_distance_between_commands() {
    let cfg = EnvConfig {
        switch_penalty: 0.5,
        ..continuous()
    };
    let mut env = Env::new(cfg, Mode::Env1, 0).expect("env");
    assert_eq!(
        env.step([0.3, 0.0]).expect("1").reward.switch,
        0.0,
        "none at the start"
    );
    let s = env.step([0.3, 0.4]).expect("2");
    assert!(
        (s.reward.switch + 0.5 * 0.4).abs() < 1e-15,
        "{}",
        s.reward.switch
    );
    // Beyond the disc the command counts as its projection: [0, 5] is [0, 1].
    let s = env.step([0.0, 5.0]).expect("3");
    let want = 0.5 * (0.3f64).hypot(0.6);
    assert!(
        (s.reward.switch + want).abs() < 1e-15,
        "{}",
        s.reward.switch
    );
}

fn path_error(cfg: &EnvConfig, kind: ControllerKind, horizon: Option<usize>, mode: Mode) -> f64 {
    let mut env = Env::new(cfg.clone(), mode, 0).expect("valid");
    let mut c = kind.build(cfg, 0, horizon).expect("builds");
    let mut obs = env.observation();
    let mut errors = vec![];
    for _ in 0..cfg.horizon {
        let s = env.step(c.act(&obs)).expect("valid");
        errors.push(s.error());
        obs = s.obs;
    }
    EpisodeMetrics::from_errors(&errors, cfg).tracking_error
}

#[test]
fn the_sampling_mpc_over_the_disc_beats_the_five_action_search_on_both_paths() {
    let cfg = continuous();
    for mode in [Mode::Path1, Mode::Path2] {
        let five = path_error(&EnvConfig::default(), ControllerKind::Mpc, Some(3), mode);
        let cem = path_error(&cfg, ControllerKind::Cem, None, mode);
        let grid = path_error(&cfg, ControllerKind::Grid(&GRID17), None, mode);
        assert!(cem < 0.8 * five, "{mode}: cem {cem}, mpc-h3 {five}");
        assert!(grid < five, "{mode}: mpc17 {grid}, mpc-h3 {five}");
    }
}

#[test]
fn the_five_action_search_in_a_continuous_world_scores_as_in_the_discrete_one() {
    for mode in [Mode::Path1, Mode::Path2] {
        let d = path_error(&EnvConfig::default(), ControllerKind::Mpc, Some(3), mode);
        let c = path_error(&continuous(), ControllerKind::Mpc, Some(3), mode);
        assert_eq!(c, d, "{mode}");
    }
    assert_eq!(MpcController::DEFAULT_HORIZON, 8);
}

#[test]
fn a_finer_discrete_set_moves_the_buoy_as_its_points_do_in_the_continuous_world() {
    // The same search over the same 17 points, answering indices in the discrete17 world and
    // the points themselves in the continuous one: the same errors, bit for bit.
    let grid = EnvConfig {
        action_space: ActionSpace::Discrete(&GRID17),
        ..EnvConfig::default()
    };
    for mode in [Mode::Path1, Mode::Path2] {
        let d = path_error(&grid, ControllerKind::Mpc, Some(2), mode);
        let c = path_error(&continuous(), ControllerKind::Grid(&GRID17), Some(2), mode);
        assert_eq!(d, c, "{mode}");
        let own = path_error(&grid, ControllerKind::Grid(&GRID17), Some(2), mode);
        assert_eq!(own, d, "{mode}: mpc17 in its own world is its mpc");
    }
    assert!(ControllerKind::Grid(&GRID9).build(&grid, 0, None).is_err());
}

#[test]
fn continuous_only_controllers_are_refused_in_a_discrete_world() {
    let cfg = EnvConfig::default();
    for kind in [ControllerKind::Cem, ControllerKind::Grid(&GRID9)] {
        assert!(matches!(
            kind.build(&cfg, 0, None),
            Err(SimError::ControllerSpace { .. })
        ));
    }
    assert_eq!(
        "mpc17".parse::<ControllerKind>(),
        Ok(ControllerKind::Grid(&GRID17))
    );
    assert_eq!(ControllerKind::Cem.label(2), "cem");
    assert_eq!(ControllerKind::Cem.label(5), "cem-h5");
}

#[test]
fn greedy_and_random_act_in_the_continuous_world() {
    let cfg = continuous();
    for mode in [Mode::Path1, Mode::Path2] {
        let g = path_error(&cfg, ControllerKind::Greedy, None, mode);
        let gd = path_error(&EnvConfig::default(), ControllerKind::Greedy, None, mode);
        assert!(
            g < gd,
            "{mode}: continuous greedy {g}, discrete greedy {gd}"
        );
    }
    let r = path_error(&cfg, ControllerKind::Random, None, Mode::Path1);
    assert!(r > 0.1, "random {r}");
}

/// The bound's figures (`docs/experiments/continuous/report.md`): every MPC variant on both
/// paths (deterministic; `--no-capture` prints the table), and the disc's worth to a planner.
#[test]
fn mpc_bound_table() {
    let cfg = continuous();
    let best = |a: (f64, f64), b: (f64, f64)| (a.0.min(b.0), a.1.min(b.1));
    let mut cem = (f64::INFINITY, f64::INFINITY);
    for h in 1..=10 {
        let p1 = path_error(&cfg, ControllerKind::Cem, Some(h), Mode::Path1);
        let p2 = path_error(&cfg, ControllerKind::Cem, Some(h), Mode::Path2);
        println!("cem h{h}: {p1:.5} / {p2:.5}");
        cem = best(cem, (p1, p2));
    }
    let mut five = (f64::INFINITY, f64::INFINITY);
    for kind in [
        ControllerKind::Mpc,
        ControllerKind::Grid(&GRID9),
        ControllerKind::Grid(&GRID17),
        ControllerKind::Grid(&GRID33),
    ] {
        for h in 1..=5 {
            let p1 = path_error(&cfg, kind, Some(h), Mode::Path1);
            let p2 = path_error(&cfg, kind, Some(h), Mode::Path2);
            println!("{} h{h}: {p1:.5} / {p2:.5}", kind.name());
            if kind == ControllerKind::Mpc {
                five = best(five, (p1, p2));
            }
        }
    }
    // The report's bound: the disc is worth 35 % on path1 and 63 % on path2 to a planner.
    assert!(
        cem.0 < 0.7 * five.0 && cem.1 < 0.45 * five.1,
        "cem {cem:?}, mpc {five:?}"
    );
}
