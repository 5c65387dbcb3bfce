//! The SAC update on tiny problems whose answers are known.

use buoy_learner::{Sac, SacBatch, SacConfig};
use buoy_model::PolicyHead;
use candle_core::{Device, Tensor};

/// Two one-step "episodes" (terminated, so y = r): in state A action 3 pays 1, in state B
/// action 1 pays 1, everything else pays 0. Every (state, action) pair appears.
fn bandit_batch() -> SacBatch {
    let dev = Device::Cpu;
    let (mut obs, mut actions, mut rewards) = (Vec::new(), Vec::new(), Vec::new());
    for rep in 0..4 {
        for (state, best) in [(0.0f32, 3u32), (1.0, 1)] {
            for a in 0..5u32 {
                obs.extend_from_slice(&[state, 1.0 - state, 0.1 * rep as f32]);
                actions.push(a);
                rewards.push(if a == best { 1.0f32 } else { 0.0 });
            }
        }
    }
    let n = actions.len();
    let obs = Tensor::from_vec(obs, (n, 3), &dev).expect("obs");
    SacBatch {
        next_obs: obs.clone(),
        obs,
        actions: Tensor::from_vec(actions, n, &dev).expect("actions"),
        rewards: Tensor::from_vec(rewards, n, &dev).expect("rewards"),
        discount: Tensor::zeros(n, candle_core::DType::F32, &dev).expect("zeros"),
        weights: None,
    }
}

fn small() -> SacConfig {
    SacConfig {
        lr: 3e-3,
        hidden: vec![32, 32],
        batch_size: 40,
        ..SacConfig::default()
    }
}

fn flat(t: &Tensor) -> Vec<f32> {
    t.flatten_all()
        .expect("flat")
        .to_vec1::<f32>()
        .expect("vec")
}

#[test]
fn one_update_moves_every_policy_and_critic_parameter() {
    let mut agent = Sac::new(small(), 3, PolicyHead::Categorical(5)).expect("agent");
    let snapshot = |vars: &candle_nn::VarMap| -> Vec<(String, Vec<f32>)> {
        let mut v: Vec<_> = vars
            .data()
            .lock()
            .expect("lock")
            .iter()
            .filter(|(n, _)| buoy_model::is_trainable(n))
            .map(|(n, var)| (n.clone(), flat(var.as_tensor())))
            .collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    };
    let (p0, c0) = (snapshot(agent.actor_vars()), snapshot(agent.critic_vars()));
    agent.update(&bandit_batch()).expect("update");
    let (p1, c1) = (snapshot(agent.actor_vars()), snapshot(agent.critic_vars()));
    for ((name, before), (_, after)) in p0.iter().zip(&p1).chain(c0.iter().zip(&c1)) {
        assert_ne!(before, after, "{name} received no gradient");
    }
}

#[test]
fn updates_learn_the_rewards_and_the_best_actions() {
    let mut agent = Sac::new(small(), 3, PolicyHead::Categorical(5)).expect("agent");
    let b = bandit_batch();
    let first = agent.update(&b).expect("update");
    let mut last = first;
    for _ in 0..400 {
        last = agent.update(&b).expect("update");
    }
    assert!(
        last.q1_loss < 0.1 * first.q1_loss,
        "critic loss {} → {}",
        first.q1_loss,
        last.q1_loss
    );
    assert!(last.q2_loss < 0.1 * first.q2_loss);
    let probe = Tensor::from_vec(vec![0.0f32, 1.0, 0.0, 1.0, 0.0, 0.0], (2, 3), &Device::Cpu)
        .expect("probe");
    assert_eq!(
        agent.policy().greedy(&probe).expect("greedy"),
        vec![3, 1],
        "the paying action in each state"
    );
    let (q1, _) = agent.critics().forward(&probe).expect("q");
    let q = q1.to_vec2::<f32>().expect("q");
    assert!(
        (q[0][3] - 1.0).abs() < 0.15 && q[0][0].abs() < 0.15,
        "Q ≈ r: {:?}",
        q[0]
    );
    assert!(
        last.entropy < first.entropy,
        "entropy {} → {}",
        first.entropy,
        last.entropy
    );
    assert_eq!(agent.updates(), 401);
    assert!(last.alpha.is_finite() && last.alpha > 0.0);
}

#[test]
fn the_input_scale_is_fixed_and_saved_with_the_policy() {
    let cfg = SacConfig {
        scale_inputs: true,
        ..small()
    };
    let mut agent = Sac::new(cfg, 3, PolicyHead::Categorical(5)).expect("agent");
    agent.update(&bandit_batch()).expect("update");
    let bytes = agent.policy_safetensors(7).expect("bytes");
    let w = buoy_model::weights::from_safetensors(&bytes, &Device::Cpu).expect("decode");
    assert_eq!(w.version, 7);
    let scale = flat(&w.tensors["policy.input_scale"]);
    assert_eq!(scale, buoy_model::default_input_scale(3));
    let runner = buoy_model::PolicyRunner::from_bytes(&bytes).expect("runner");
    let obs = [0.0f32, 1.0, 0.0, 1.0, 0.0, 0.3];
    let b = Tensor::from_slice(&obs, (2, 3), &Device::Cpu).expect("t");
    assert_eq!(
        runner.greedy(&obs, 2).expect("greedy"),
        agent
            .policy()
            .greedy(&b)
            .expect("greedy")
            .into_iter()
            .map(buoy_sim::Action::Discrete)
            .collect::<Vec<_>>()
    );
    assert_eq!(runner.config().hidden, vec![32, 32]);
}

#[test]
fn a_restored_agent_continues_exactly() {
    let b = bandit_batch();
    let mut a = Sac::new(small(), 3, PolicyHead::Categorical(5)).expect("agent");
    for _ in 0..5 {
        a.update(&b).expect("update");
    }
    let state = a.state(3).expect("state");
    let mut r = Sac::restore(small(), 3, PolicyHead::Categorical(5), &state).expect("restore");
    assert_eq!(r.updates(), 5);
    assert_eq!(r.alpha().expect("alpha"), a.alpha().expect("alpha"));
    // Same state, same batch: the next update must give identical results.
    let sa = a.update(&b).expect("update");
    let sr = r.update(&b).expect("update");
    assert_eq!(sa, sr);
    let (qa, _) = a.critics().forward(&b.obs).expect("q");
    let (qr, _) = r.critics().forward(&b.obs).expect("q");
    assert_eq!(flat(&qa), flat(&qr));
}

#[test]
fn two_update_threads_give_the_same_update_as_one() {
    let b = bandit_batch();
    let one = SacConfig {
        threads: 1,
        ..small()
    };
    let two = SacConfig {
        threads: 2,
        ..small()
    };
    let mut a = Sac::new(one.clone(), 3, PolicyHead::Categorical(5)).expect("agent");
    a.update(&b).expect("update");
    let state = a.state(1).expect("state");
    let mut p = Sac::restore(two, 3, PolicyHead::Categorical(5), &state).expect("restore");
    for _ in 0..3 {
        assert_eq!(a.update(&b).expect("update"), p.update(&b).expect("update"));
    }
    let (qa, _) = a.critics().forward(&b.obs).expect("q");
    let (qp, _) = p.critics().forward(&b.obs).expect("q");
    assert_eq!(flat(&qa), flat(&qp));
    let la = a.policy().logits(&b.obs).expect("logits");
    let lp = p.policy().logits(&b.obs).expect("logits");
    assert_eq!(flat(&la), flat(&lp));
    assert!(
        SacConfig {
            threads: 3,
            ..small()
        }
        .validate()
        .is_err()
    );
}

#[test]
fn a_corrupt_optimiser_state_is_refused() {
    let a = Sac::new(small(), 3, PolicyHead::Categorical(5)).expect("agent");
    let mut state = a.state(1).expect("state");
    let n = state.optim.len();
    state.optim.truncate(n / 2);
    let err = Sac::restore(small(), 3, PolicyHead::Categorical(5), &state).expect_err("refused");
    assert!(err.to_string().contains("weights"), "{err}");
    let mut state = a.state(1).expect("state");
    state.critics = a.state(1).expect("state").policy;
    assert!(Sac::restore(small(), 3, PolicyHead::Categorical(5), &state).is_err());
}

#[test]
fn importance_weights_reach_the_critic_loss() {
    let critics = |agent: &Sac| -> Vec<Vec<f32>> {
        let mut v: Vec<_> = agent
            .critic_vars()
            .data()
            .lock()
            .expect("lock")
            .iter()
            .map(|(n, var)| (n.clone(), flat(var.as_tensor())))
            .collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v.into_iter().map(|(_, x)| x).collect()
    };
    let agent = Sac::new(small(), 3, PolicyHead::Categorical(5)).expect("agent");
    let copy = |a: &Sac| {
        Sac::restore(
            small(),
            3,
            PolicyHead::Categorical(5),
            &a.state(1).expect("state"),
        )
        .expect("restore")
    };
    let b = bandit_batch();
    let rows = b.rewards.dims()[0];
    // Zero weights: no critic gradient, so the critics do not move (their Adam step is 0).
    let mut zero = copy(&agent);
    let before = critics(&zero);
    let (_, td) = zero
        .update_with_td(
            &bandit_batch()
                .with_weights(&vec![0.0; rows])
                .expect("weights"),
        )
        .expect("update");
    assert_eq!(
        critics(&zero),
        before,
        "zero weights leave the critics as they were"
    );
    assert_eq!(td.len(), rows);
    assert!(td.iter().all(|d| d.is_finite() && *d >= 0.0));
    assert!(td.iter().any(|d| *d > 0.0), "{td:?}");
    // Unit weights move them exactly as no weights do.
    let mut ones = copy(&agent);
    ones.update(
        &bandit_batch()
            .with_weights(&vec![1.0; rows])
            .expect("weights"),
    )
    .expect("update");
    let mut plain = copy(&agent);
    plain.update(&b).expect("update");
    assert_ne!(critics(&ones), before);
    assert_eq!(critics(&ones), critics(&plain));
}

/// A batch with everything the update reads varying: 11-value observations, every action,
/// rewards of the task's magnitude, one-step and n-step discounts, a terminal row, and
/// importance weights.
fn varied_batch(rows: usize, seed: u32) -> SacBatch {
    let dev = Device::Cpu;
    let wave = |i: usize, f: f32| ((i as f32 + seed as f32 * 13.0) * f).sin();
    let obs: Vec<f32> = (0..rows * 11).map(|i| wave(i, 0.37)).collect();
    let next: Vec<f32> = (0..rows * 11).map(|i| wave(i, 0.53)).collect();
    let actions: Vec<u32> = (0..rows as u32).map(|i| (i * 3 + seed) % 5).collect();
    let rewards: Vec<f32> = (0..rows).map(|i| 20.0 * wave(i, 0.91) + 10.0).collect();
    let discount: Vec<f32> = (0..rows)
        .map(|i| match i % 7 {
            0 => 0.0,
            1 | 2 => 0.99f32.powi(3),
            _ => 0.99,
        })
        .collect();
    let weights: Vec<f32> = (0..rows).map(|i| 0.5 + 0.5 * wave(i, 0.29).abs()).collect();
    SacBatch {
        obs: Tensor::from_vec(obs, (rows, 11), &dev).expect("obs"),
        next_obs: Tensor::from_vec(next, (rows, 11), &dev).expect("next"),
        actions: Tensor::from_vec(actions, rows, &dev).expect("actions"),
        rewards: Tensor::from_vec(rewards, rows, &dev).expect("rewards"),
        discount: Tensor::from_vec(discount, rows, &dev).expect("discount"),
        weights: None,
    }
    .with_weights(&weights)
    .expect("weights")
}

/// Every variable of `vars`, sorted by name.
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

#[test]
fn the_fused_update_is_candle_autograds_update() {
    use buoy_learner::UpdateEngine;
    for (threads, avg_q_actor, clip) in [(1, false, None), (2, true, Some(5.0)), (2, false, None)] {
        let cfg = |engine| SacConfig {
            lr: 1e-3,
            adam_eps: 1e-4,
            target_entropy_ratio: 0.5,
            hidden: vec![64, 48],
            threads,
            avg_q_actor,
            max_grad_norm: clip,
            engine,
            ..SacConfig::default()
        };
        let mut fused =
            Sac::new(cfg(UpdateEngine::Fused), 11, PolicyHead::Categorical(5)).expect("agent");
        let state = fused.state(1).expect("state");
        let mut reference = Sac::restore(
            cfg(UpdateEngine::Autograd),
            11,
            PolicyHead::Categorical(5),
            &state,
        )
        .expect("restore");
        for step in 0..6 {
            let b = varied_batch(64, step);
            let (sf, tdf) = fused.update_with_td(&b).expect("fused update");
            let (sr, tdr) = reference.update_with_td(&b).expect("autograd update");
            let what = format!("threads {threads}, avg {avg_q_actor}, step {step}");
            let stats = |s: &buoy_learner::UpdateStats| {
                [
                    s.q1_loss,
                    s.q2_loss,
                    s.policy_loss,
                    s.alpha_loss,
                    s.alpha,
                    s.entropy,
                ]
            };
            assert_close(&format!("{what}: stats"), &stats(&sf), &stats(&sr), 2e-4);
            assert_close(&format!("{what}: td"), &tdf, &tdr, 2e-4);
        }
        for (mine, theirs) in [
            (fused.actor_vars(), reference.actor_vars()),
            (fused.critic_vars(), reference.critic_vars()),
        ] {
            for ((name, a), (_, b)) in params(mine).iter().zip(params(theirs).iter()) {
                assert_close(&format!("threads {threads}: {name}"), a, b, 1e-4);
            }
        }
        assert_close(
            "alpha",
            &[fused.alpha().expect("alpha") as f32],
            &[reference.alpha().expect("alpha") as f32],
            1e-5,
        );
    }
}
