//! The residual form of the winch model: the network's output is added to linear
//! extrapolation's standardised Δl, so a network that outputs nothing predicts exactly
//! l_t + (l_t − l_{t−1}); the form is saved with the weights.

use buoy_dataset::{L_DIM, Standardizer, TOKEN_DIM};
use buoy_model::WinchConfig;
use buoy_winch::WinchModel;

fn silenced(residual: bool) -> WinchModel {
    let cfg = WinchConfig::default();
    let tokens = Standardizer {
        mean: (0..TOKEN_DIM).map(|i| 0.1 * i as f64).collect(),
        std: vec![0.5; TOKEN_DIM],
    };
    let delta = Standardizer {
        mean: vec![0.002, -0.001, 0.0005],
        std: vec![0.01, 0.02, 0.005],
    };
    let mut m = WinchModel::fresh(&cfg, tokens, delta, 50, 7).expect("model");
    m.residual = residual;
    let (w, o) = (cfg.width, cfg.output);
    m.net
        .set("head.weight", &[o, w], &vec![0.0; o * w])
        .expect("head weight");
    m.net
        .set("head.bias", &[o], &vec![0.0; o])
        .expect("head bias");
    m
}

fn history(n: usize) -> Vec<[f32; TOKEN_DIM]> {
    (0..n)
        .map(|t| {
            std::array::from_fn(|j| {
                if j >= TOKEN_DIM - L_DIM {
                    // Lengths growing by 0.01, 0.02, 0.03 per step.
                    1.0 + (j - (TOKEN_DIM - L_DIM) + 1) as f32 * 0.01 * t as f32
                } else {
                    (t * TOKEN_DIM + j) as f32 * 0.01
                }
            })
        })
        .collect()
}

#[test]
fn a_residual_model_that_outputs_nothing_extrapolates_linearly_and_survives_a_save() {
    let mut m = silenced(true);
    let h = history(10);
    let next = m.predict_next(&h).expect("predict");
    let last = &h[9][TOKEN_DIM - L_DIM..];
    for j in 0..L_DIM {
        let lin = last[j] + 0.01 * (j + 1) as f32;
        assert!((next[j] - lin).abs() < 1e-5, "{j}: {} vs {lin}", next[j]);
    }
    // One row of history: nothing to extrapolate from, so persistence.
    let one = m.predict_next(&h[..1]).expect("predict");
    for j in 0..L_DIM {
        assert!((one[j] - h[0][TOKEN_DIM - L_DIM + j]).abs() < 1e-6);
    }
    let mut back = WinchModel::from_bytes(&m.to_bytes().expect("save")).expect("load");
    assert!(back.residual);
    assert_eq!(back.predict_next(&h).expect("predict"), next);
}

#[test]
fn a_direct_model_that_outputs_nothing_predicts_the_mean_change() {
    let mut m = silenced(false);
    let h = history(10);
    let next = m.predict_next(&h).expect("predict");
    let last = &h[9][TOKEN_DIM - L_DIM..];
    for (j, mean) in [0.002f32, -0.001, 0.0005].iter().enumerate() {
        assert!((next[j] - (last[j] + mean)).abs() < 1e-6, "{j}");
    }
    let back = WinchModel::from_bytes(&m.to_bytes().expect("save")).expect("load");
    assert!(!back.residual);
}

#[test]
fn a_silent_residual_model_of_horizon_three_extrapolates_each_step_ahead_linearly() {
    let cfg = WinchConfig {
        output: 3 * L_DIM,
        ..WinchConfig::default()
    };
    let tokens = Standardizer {
        mean: vec![0.0; TOKEN_DIM],
        std: vec![1.0; TOKEN_DIM],
    };
    // Step k's change has its own statistics (its spread grows with k).
    let delta = Standardizer {
        mean: (0..3 * L_DIM).map(|i| 0.001 * i as f64).collect(),
        std: (0..3 * L_DIM)
            .map(|i| 0.01 * (1 + i / L_DIM) as f64)
            .collect(),
    };
    let mut m = WinchModel::fresh(&cfg, tokens, delta, 50, 3).expect("model");
    m.residual = true;
    assert_eq!(m.horizon, 3);
    let (w, o) = (cfg.width, cfg.output);
    m.net
        .set("head.weight", &[o, w], &vec![0.0; o * w])
        .expect("w");
    m.net.set("head.bias", &[o], &vec![0.0; o]).expect("b");
    let h = history(10);
    let ahead = m.predict_ahead(&h).expect("predict");
    assert_eq!(ahead.len(), 3);
    let last = &h[9][TOKEN_DIM - L_DIM..];
    for (k, l) in ahead.iter().enumerate() {
        for j in 0..L_DIM {
            let lin = last[j] + (k + 1) as f32 * 0.01 * (j + 1) as f32;
            assert!(
                (l[j] - lin).abs() < 1e-5,
                "k {} j {j}: {} vs {lin}",
                k + 1,
                l[j]
            );
        }
    }
    assert_eq!(m.predict_next(&h).expect("next"), ahead[0]);
    let mut back = WinchModel::from_bytes(&m.to_bytes().expect("save")).expect("load");
    assert_eq!(back.horizon, 3);
    assert_eq!(back.predict_ahead(&h).expect("predict"), ahead);
}
