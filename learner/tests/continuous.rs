//! Continuous SAC on problems whose answers are known: the fused update is candle autograd's,
//! a bandit over the disc is learned, a seed fixes the run, a checkpoint continues it exactly.

use buoy_learner::{Sac, SacBatch, SacConfig, UpdateEngine};
use buoy_model::PolicyHead;
use candle_core::{Device, Tensor};

const HEAD: PolicyHead = PolicyHead::Gaussian(2);

fn flat(t: &Tensor) -> Vec<f32> {
    t.flatten_all()
        .and_then(|t| t.to_vec1::<f32>())
        .expect("values")
}

fn params(vars: &candle_nn::VarMap) -> Vec<(String, Vec<f32>)> {
    let mut v: Vec<_> = vars
        .data()
        .lock()
        .expect("lock")
        .iter()
        .map(|(n, var)| (n.clone(), flat(var.as_tensor())))
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

fn assert_close(what: &str, a: &[f32], b: &[f32], tol: f32) {
    assert_eq!(a.len(), b.len(), "{what}");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tol * (1.0 + x.abs().max(y.abs())),
            "{what}[{i}]: {x} vs {y}"
        );
    }
}

/// A batch of `rows` varied rows of 11 observation values with actions inside the disc.
fn varied_batch(rows: usize, step: usize) -> SacBatch {
    let dev = Device::Cpu;
    let f = |i: usize, k: f32| ((i + 31 * step) as f32 * k).sin();
    let obs: Vec<f32> = (0..rows * 11).map(|i| f(i, 0.37)).collect();
    let next: Vec<f32> = (0..rows * 11).map(|i| f(i, 0.53)).collect();
    let actions: Vec<f32> = (0..rows * 2).map(|i| 0.7 * f(i, 1.3)).collect();
    let rewards: Vec<f32> = (0..rows).map(|i| f(i, 0.91)).collect();
    let discount: Vec<f32> = (0..rows)
        .map(|i| if i % 7 == 0 { 0.0 } else { 0.99 })
        .collect();
    let weights: Vec<f32> = (0..rows).map(|i| 0.5 + 0.5 * f(i, 0.2).abs()).collect();
    SacBatch {
        obs: Tensor::from_vec(obs, (rows, 11), &dev).expect("obs"),
        next_obs: Tensor::from_vec(next, (rows, 11), &dev).expect("next"),
        actions: Tensor::from_vec(actions, (rows, 2), &dev).expect("actions"),
        rewards: Tensor::from_vec(rewards, rows, &dev).expect("rewards"),
        discount: Tensor::from_vec(discount, rows, &dev).expect("discount"),
        weights: None,
    }
    .with_weights(&weights)
    .expect("weights")
}

#[test]
fn the_fused_continuous_update_is_candle_autograds_update() {
    for (threads, avg_q_actor, smooth) in [(1, false, 0.0), (2, true, 0.5), (2, false, 0.2)] {
        let cfg = |engine| SacConfig {
            lr: 1e-3,
            adam_eps: 1e-4,
            hidden: vec![64, 48],
            threads,
            avg_q_actor,
            smooth_temporal: smooth,
            engine,
            seed: 5,
            ..SacConfig::default()
        };
        let mut fused = Sac::new(cfg(UpdateEngine::Fused), 11, HEAD).expect("agent");
        let mut reference = Sac::new(cfg(UpdateEngine::Autograd), 11, HEAD).expect("agent");
        assert_eq!(
            params(fused.actor_vars()),
            params(reference.actor_vars()),
            "same seed"
        );
        for step in 0..6 {
            let b = varied_batch(64, step);
            let (sf, tdf) = fused.update_with_td(&b).expect("fused update");
            let (sr, tdr) = reference.update_with_td(&b).expect("autograd update");
            let what =
                format!("threads {threads}, avg {avg_q_actor}, smooth {smooth}, step {step}");
            let stats = |s: &buoy_learner::UpdateStats| {
                [
                    s.q1_loss,
                    s.q2_loss,
                    s.policy_loss,
                    s.alpha_loss,
                    s.alpha,
                    s.entropy,
                    s.smoothness,
                ]
            };
            assert_close(&format!("{what}: stats"), &stats(&sf), &stats(&sr), 5e-4);
            assert_close(&format!("{what}: td"), &tdf, &tdr, 5e-4);
        }
        for (mine, theirs) in [
            (fused.actor_vars(), reference.actor_vars()),
            (fused.critic_vars(), reference.critic_vars()),
        ] {
            for ((name, a), (_, b)) in params(mine).iter().zip(params(theirs).iter()) {
                assert_close(&format!("threads {threads}: {name}"), a, b, 2e-4);
            }
        }
    }
}

/// One-step episodes (terminated, so y = r) of two states; in each, the reward is
/// −‖a − a*(s)‖² for a point a* inside the disc.
fn bandit(rows: usize, step: usize) -> SacBatch {
    let dev = Device::Cpu;
    let best = [[0.5f32, -0.3], [-0.4, 0.4]];
    let (mut obs, mut actions, mut rewards) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..rows {
        let s = (i + step) % 2;
        obs.extend_from_slice(&[s as f32, 1.0 - s as f32, 0.0]);
        let th = (i * 7 + step * 13) as f32 * 0.61;
        let r = 0.95 * (((i * 5 + step) % 11) as f32 / 10.0).sqrt();
        let a = [r * th.cos(), r * th.sin()];
        actions.extend_from_slice(&a);
        let (dx, dy) = (a[0] - best[s][0], a[1] - best[s][1]);
        rewards.push(-(dx * dx + dy * dy));
    }
    SacBatch {
        obs: Tensor::from_vec(obs.clone(), (rows, 3), &dev).expect("obs"),
        next_obs: Tensor::from_vec(obs, (rows, 3), &dev).expect("next"),
        actions: Tensor::from_vec(actions, (rows, 2), &dev).expect("actions"),
        rewards: Tensor::from_vec(rewards, rows, &dev).expect("rewards"),
        discount: Tensor::from_vec(vec![0.0f32; rows], rows, &dev).expect("discount"),
        weights: None,
    }
}

#[test]
fn continuous_sac_learns_the_best_point_of_the_disc_in_each_state() {
    let cfg = SacConfig {
        lr: 3e-3,
        hidden: vec![64, 64],
        initial_alpha: 0.05,
        seed: 11,
        ..SacConfig::default()
    };
    let mut agent = Sac::new(cfg, 3, HEAD).expect("agent");
    for step in 0..400 {
        agent.update(&bandit(64, step)).expect("update");
    }
    let probe = Tensor::from_vec(vec![0.0f32, 1.0, 0.0, 1.0, 0.0, 0.0], (2, 3), &Device::Cpu)
        .expect("probe");
    let out = flat(&agent.policy().logits(&probe).expect("outputs"));
    let greedy = HEAD.greedy(&out);
    for (got, want) in greedy.iter().zip([[0.5, -0.3], [-0.4, 0.4]]) {
        let buoy_sim::Action::Continuous(a) = got else {
            panic!("a continuous action")
        };
        let err = (a[0] - want[0]).hypot(a[1] - want[1]);
        assert!(err < 0.1, "greedy {a:?}, best {want:?}");
    }
}

#[test]
fn a_seed_fixes_the_networks_and_the_updates() {
    let cfg = |seed| SacConfig {
        hidden: vec![32],
        seed,
        ..SacConfig::default()
    };
    let mut a = Sac::new(cfg(3), 11, HEAD).expect("agent");
    let mut b = Sac::new(cfg(3), 11, HEAD).expect("agent");
    let c = Sac::new(cfg(4), 11, HEAD).expect("agent");
    assert_eq!(params(a.critic_vars()), params(b.critic_vars()));
    assert_ne!(params(a.actor_vars()), params(c.actor_vars()));
    for step in 0..3 {
        let (sa, sb) = (
            a.update(&varied_batch(32, step)).expect("a"),
            b.update(&varied_batch(32, step)).expect("b"),
        );
        assert_eq!(sa, sb, "step {step}");
    }
    assert_eq!(params(a.actor_vars()), params(b.actor_vars()));
}

#[test]
fn two_update_threads_give_the_same_continuous_updates_as_one() {
    let cfg = |threads| SacConfig {
        hidden: vec![32, 32],
        threads,
        max_grad_norm: Some(0.5),
        ..SacConfig::default()
    };
    let mut one = Sac::new(cfg(1), 11, HEAD).expect("agent");
    let mut two = Sac::new(cfg(2), 11, HEAD).expect("agent");
    for step in 0..4 {
        let b = varied_batch(33, step);
        assert_eq!(
            one.update(&b).expect("one"),
            two.update(&b).expect("two"),
            "step {step}"
        );
    }
    for (which, a, b) in [
        ("actor", one.actor_vars(), two.actor_vars()),
        ("critics", one.critic_vars(), two.critic_vars()),
        ("targets", one.target_vars(), two.target_vars()),
    ] {
        assert_eq!(params(a), params(b), "{which}");
    }
}

#[test]
fn a_restored_checkpoint_continues_exactly_and_a_discrete_one_is_refused() {
    let cfg = SacConfig {
        hidden: vec![32],
        seed: 9,
        ..SacConfig::default()
    };
    let mut a = Sac::new(cfg.clone(), 11, HEAD).expect("agent");
    a.update(&varied_batch(32, 0)).expect("update");
    let state = a.state(1).expect("state");
    let mut r = Sac::restore(cfg.clone(), 11, HEAD, &state).expect("restore");
    let (sa, sr) = (
        a.update(&varied_batch(32, 1)).expect("a"),
        r.update(&varied_batch(32, 1)).expect("r"),
    );
    assert_eq!(sa, sr);
    assert_eq!(params(a.actor_vars()), params(r.actor_vars()));
    let bytes = a.policy_safetensors(4).expect("bytes");
    let runner = buoy_model::PolicyRunner::from_bytes(&bytes).expect("runner");
    assert_eq!(runner.head(), HEAD);
    let acts = runner.greedy(&[0.1; 22], 2).expect("greedy");
    assert!(
        acts.iter()
            .all(|a| matches!(a, buoy_sim::Action::Continuous(_)))
    );
    assert!(
        Sac::restore(cfg, 11, PolicyHead::Categorical(5), &state).is_err(),
        "the networks' shapes differ"
    );
}
