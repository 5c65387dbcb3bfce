//! The reward of section 8 on hand-made states.

use buoy_sim::{BonusCondition, CableLengths, EnvConfig, Reward};

/// An observation with the buoy at `b`, the robot at `r` and buoy speed `speed`.
fn obs(b: [f64; 2], r: [f64; 2], speed: f64) -> [f64; 11] {
    let d = (b[0] - r[0]).hypot(b[1] - r[1]);
    [b[0], b[1], r[0], r[1], d, speed, 0.0, 0.0, 0.0, speed, 0.0]
}

fn lengths(ab: f64, bc_3d: f64) -> CableLengths {
    CableLengths {
        ab,
        bc_3d,
        ..CableLengths::default()
    }
}

#[test]
fn base_reward_is_the_negative_l1_distance() {
    let cfg = EnvConfig {
        rope_coef: 0.0,
        ..EnvConfig::default()
    };
    let mut n = 0;
    let r = Reward::compute(
        &cfg,
        &obs([0.3, -0.2], [-0.1, 0.4], 0.0),
        &lengths(1.0, 1.0),
        &mut n,
    );
    assert!((r.base - -(0.4 + 0.6)).abs() < 1e-15, "{}", r.base);
    assert_eq!(r.bonus, 0.0);
    assert_eq!(r.total, r.base);
}

#[test]
fn bonus_streak_grows_by_mu_and_resets_on_leaving() {
    let cfg = EnvConfig {
        mu: 3.0,
        ..EnvConfig::default()
    };
    let (near, far) = (
        obs([0.0, 0.0], [0.03, 0.0], 0.4),
        obs([0.0, 0.0], [0.2, 0.0], 0.0),
    );
    let mut n = 0;
    let l = lengths(1.0, 0.5);
    let bonuses: Vec<f64> = [near, near, near, far, near, near]
        .iter()
        .map(|o| Reward::compute(&cfg, o, &l, &mut n).bonus)
        .collect();
    assert_eq!(bonuses, vec![3.0, 6.0, 9.0, 0.0, 3.0, 6.0]);
    assert_eq!(n, 2);
    // Exactly at the tolerance counts as inside.
    let mut m = 0;
    let edge = obs([0.0, 0.0], [0.05, 0.0], 0.0);
    assert_eq!(Reward::compute(&cfg, &edge, &l, &mut m).bonus, 3.0);
}

#[test]
fn speed_condition_gates_on_buoy_speed_not_distance() {
    let cfg = EnvConfig {
        bonus_condition: BonusCondition::Speed,
        ..EnvConfig::default()
    };
    let l = lengths(0.0, 0.0);
    let mut n = 0;
    let near_fast = obs([0.0, 0.0], [0.01, 0.0], 0.3);
    assert_eq!(Reward::compute(&cfg, &near_fast, &l, &mut n).bonus, 0.0);
    let far_slow = obs([0.0, 0.0], [0.8, 0.0], 0.04);
    assert_eq!(Reward::compute(&cfg, &far_slow, &l, &mut n).bonus, 1.0);
    assert_eq!(Reward::compute(&cfg, &far_slow, &l, &mut n).bonus, 2.0);
}

#[test]
fn rope_penalty_is_one_hundredth_of_the_cable_lengths() {
    let cfg = EnvConfig::default();
    let mut n = 0;
    let o = obs([0.5, 0.5], [0.5, 0.5], 0.0);
    let r = Reward::compute(&cfg, &o, &lengths(1.7, 0.9), &mut n);
    assert!((r.rope - -0.026).abs() < 1e-15, "{}", r.rope);
    assert!((r.total - (r.base + r.bonus + r.rope)).abs() < 1e-15);
    assert_eq!(r.base, 0.0);
    assert_eq!(r.bonus, 1.0);
}

#[test]
fn bonus_cap_and_reward_scale_switches() {
    let cfg = EnvConfig {
        mu: 2.0,
        bonus_cap: Some(2),
        reward_scale: 0.1,
        ..EnvConfig::default()
    };
    let o = obs([0.0, 0.0], [0.0, 0.0], 0.0);
    let l = lengths(0.0, 0.0);
    let mut n = 0;
    let r: Vec<Reward> = (0..4)
        .map(|_| Reward::compute(&cfg, &o, &l, &mut n))
        .collect();
    assert_eq!(
        r.iter().map(|r| r.bonus).collect::<Vec<_>>(),
        vec![2.0, 4.0, 4.0, 4.0]
    );
    assert_eq!(n, 4, "the streak keeps counting under the cap");
    assert!(
        (r[3].total - 0.4).abs() < 1e-15,
        "scaled total {}",
        r[3].total
    );
}

#[test]
fn a_tapered_bonus_pays_for_closeness_inside_the_hit_radius_and_is_refused_outside_0_1() {
    let cfg = EnvConfig {
        mu: 2.0,
        bonus_taper: 0.5,
        ..EnvConfig::default()
    };
    let l = lengths(0.0, 0.0);
    // D_br = 0.02 of a 0.05 radius: × (1 − 0.5·0.4) = 0.8 of μ·n.
    let near = obs([0.02, 0.0], [0.0, 0.0], 0.0);
    let mut n = 0;
    let b: Vec<f64> = (0..2)
        .map(|_| Reward::compute(&cfg, &near, &l, &mut n).bonus)
        .collect();
    assert!(
        (b[0] - 1.6).abs() < 1e-15 && (b[1] - 3.2).abs() < 1e-15,
        "{b:?}"
    );
    // On the robot: the whole bonus; untapered: bit-identical to the spec.
    let on = obs([0.0, 0.0], [0.0, 0.0], 0.0);
    assert_eq!(Reward::compute(&cfg, &on, &l, &mut 0).bonus, 2.0);
    let spec = EnvConfig {
        mu: 2.0,
        ..EnvConfig::default()
    };
    assert_eq!(Reward::compute(&spec, &near, &l, &mut 0).bonus, 2.0);
    for bad in [-0.1, 1.5, f64::NAN] {
        let e = EnvConfig {
            bonus_taper: bad,
            ..EnvConfig::default()
        }
        .validate();
        assert!(
            e.is_err_and(|e| e.to_string().contains("bonus_taper")),
            "{bad}"
        );
    }
}

#[test]
fn the_switching_cost_is_charged_when_the_action_changes_and_never_at_an_episodes_start() {
    let plain = EnvConfig::default();
    let costly = EnvConfig {
        switch_penalty: 0.5,
        ..EnvConfig::default()
    };
    let mut a = buoy_sim::Env::new(costly, buoy_sim::Mode::Env2, 9).expect("env");
    let mut b = buoy_sim::Env::new(plain, buoy_sim::Mode::Env2, 9).expect("env");
    for (t, action) in [1u32, 1, 2, 2, 0, 3].into_iter().enumerate() {
        let (ra, rb) = (
            a.step(action).expect("a").reward,
            b.step(action).expect("b").reward,
        );
        let switched = matches!(t, 2 | 4 | 5);
        assert_eq!(ra.switch, if switched { -0.5 } else { 0.0 }, "step {t}");
        assert_eq!(rb.switch, 0.0);
        let want = if switched { rb.total - 0.5 } else { rb.total };
        assert!((ra.total - want).abs() < 1e-12, "step {t}");
        assert_eq!((ra.base, ra.bonus, ra.rope), (rb.base, rb.bonus, rb.rope));
    }
    // A new episode starts with no previous action.
    a.reset();
    assert_eq!(a.step(4).expect("a").reward.switch, 0.0);
}
