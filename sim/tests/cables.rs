//! Cable behaviour (section 6): lengths bound below by the straight distances, relaxation to
//! the analytic equilibrium at rest, and no NaN/Inf over a million random Env2 steps.

use buoy_sim::{Action, Env, EnvConfig, Mode, Step, VecEnv};

fn hypot3(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// Straight-line [L_AB, L_BC(A), L_BC(L), ‖R_BC‖] between the end points of a step.
fn straight(cfg: &EnvConfig, s: &Step) -> [f64; 4] {
    let (a, b, r) = (cfg.winch, s.buoy.p, s.robot.p);
    let bc = [r[0] - b[0], r[1] - b[1], -s.depth];
    [
        (b[0] - a[0]).hypot(b[1] - a[1]),
        bc[0].hypot(bc[1]),
        s.depth,
        hypot3(bc),
    ]
}

#[test]
fn every_length_is_at_least_the_straight_distance() {
    let cfg = EnvConfig::default();
    let mut venv = VecEnv::new(cfg.clone(), Mode::Env2, 32, 4, 1).expect("valid");
    for t in 0..1000 {
        let acts: Vec<Action> = (0..32)
            .map(|i| Action::Discrete(((i * 3 + t * 7 + t / 5) % 5) as u32))
            .collect();
        for s in venv.step(&acts).expect("valid") {
            let l = s.step.lengths;
            let got = [l.ab, l.bc_a, l.bc_l, l.bc_3d];
            for (i, (g, w)) in got.iter().zip(straight(&cfg, &s.step)).enumerate() {
                assert!(*g >= w - 1e-12, "length {i}: {g} < straight {w}");
            }
        }
    }
}

/// Ten random actions, then ninety at rest: the horizontal lengths reach the straight
/// distances and the vertical chain its catenary-like equilibrium
/// z_i = lerp(0, −h, i/9) + g_w/(2K)·i·(i − 9).
#[test]
fn at_rest_lengths_converge_to_the_equilibrium() {
    let cfg = EnvConfig::default();
    for seed in 0..5u64 {
        let mut env = Env::new(cfg.clone(), Mode::Env1, seed).expect("valid");
        let mut last = None;
        for t in 0..100u32 {
            let a = if t < 10 { (seed as u32 + t * 3) % 5 } else { 0 };
            last = Some(env.step(a).expect("valid"));
        }
        let s = last.expect("stepped");
        let w = straight(&cfg, &s);
        assert!(
            (s.lengths.ab - w[0]).abs() < 1e-6,
            "L_AB {} vs {}",
            s.lengths.ab,
            w[0]
        );
        assert!((s.lengths.bc_a - w[1]).abs() < 1e-6);
        assert!((s.lengths.bc_l - w[2]).abs() < 1e-6);
        let n = cfg.n_bc - 1;
        let (b, r) = (s.buoy.p, s.robot.p);
        let eq: Vec<[f64; 3]> = (0..=n)
            .map(|i| {
                let f = i as f64 / n as f64;
                let sag = cfg.g_w / (2.0 * cfg.k_spring) * (i as f64) * (i as f64 - n as f64);
                [
                    (1.0 - f) * b[0] + f * r[0],
                    (1.0 - f) * b[1] + f * r[1],
                    -f * s.depth + sag,
                ]
            })
            .collect();
        let eq_len: f64 = eq
            .windows(2)
            .map(|p| hypot3([p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]]))
            .sum();
        assert!(
            (s.lengths.bc_3d - eq_len).abs() < 1e-6,
            "|R_BC| {} vs {eq_len}",
            s.lengths.bc_3d
        );
        assert!(s.lengths.bc_3d > w[3], "the vertical chain sags");
        for (node, e) in env.underwater_nodes().iter().zip(&eq) {
            assert!(
                (node[2] - e[2]).abs() < 1e-6,
                "node z {} vs {}",
                node[2],
                e[2]
            );
        }
        assert!(env.max_cable_node_speed() < 1e-4);
    }
}

#[test]
fn without_gravity_every_length_converges_to_the_straight_distance() {
    let cfg = EnvConfig {
        g_w: 0.0,
        ..EnvConfig::default()
    };
    let mut env = Env::new(cfg.clone(), Mode::Env1, 9).expect("valid");
    let mut s = env.step(1).expect("valid");
    for _ in 0..99 {
        s = env.step(0).expect("valid");
    }
    let w = straight(&cfg, &s);
    let got = [
        s.lengths.ab,
        s.lengths.bc_a,
        s.lengths.bc_l,
        s.lengths.bc_3d,
    ];
    for (g, w) in got.iter().zip(w) {
        assert!((g - w).abs() < 1e-6, "{g} vs {w}");
    }
}

#[test]
fn winch_tension_is_k_times_the_first_surface_segment() {
    let cfg = EnvConfig::default();
    let mut env = Env::new(cfg.clone(), Mode::Env2, 1).expect("valid");
    let s = env.step(2).expect("valid");
    let nodes = env.surface_nodes();
    let seg = (nodes[1][0] - nodes[0][0]).hypot(nodes[1][1] - nodes[0][1]);
    assert!((s.lengths.winch_tension - cfg.k_spring * seg).abs() < 1e-9);
    assert_eq!(nodes[0], [cfg.winch[0], cfg.winch[1]], "A never moves");
    assert_eq!(
        nodes[cfg.n_ab - 1],
        s.buoy.p,
        "the surface cable ends at the buoy"
    );
}

#[test]
fn no_nan_or_inf_over_a_million_random_env2_steps() {
    let mut venv = VecEnv::new(EnvConfig::default(), Mode::Env2, 1000, 5, 2).expect("valid");
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut acts = vec![Action::Discrete(0); 1000];
    for _ in 0..1000 {
        for a in acts.iter_mut() {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            *a = Action::Discrete((state % 5) as u32);
        }
        for s in venv.step(&acts).expect("valid") {
            let st = &s.step;
            let l = st.lengths;
            let extra = [l.ab, l.bc_a, l.bc_l, l.bc_3d, st.reward.total];
            for v in st.obs.iter().chain(&extra) {
                assert!(v.is_finite(), "non-finite value in {st:?}");
            }
            assert!(st.buoy.p[0].abs() <= 1.0 && st.buoy.p[1].abs() <= 1.0);
            assert!(st.buoy.speed() <= 0.5 + 1e-12);
        }
    }
}
