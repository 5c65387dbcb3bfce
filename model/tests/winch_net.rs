//! The hand-written winch transformer against candle's autograd on the same weights, its
//! causal mask, and its single-decision path.

use buoy_model::{WinchConfig, WinchNet, WinchTransformer, Workspace};
use candle_core::{Device, Tensor};
use candle_nn::{VarBuilder, VarMap};

fn cfg() -> WinchConfig {
    WinchConfig {
        max_len: 8,
        ..WinchConfig::default()
    }
}

fn tokens(b: usize, t: usize, salt: f32) -> Vec<f32> {
    (0..b * t * 15)
        .map(|i| (i as f32 * 0.37 + salt).sin())
        .collect()
}

/// A candle model and a WinchNet holding the same weights.
fn twins() -> (VarMap, WinchTransformer, WinchNet) {
    let vars = VarMap::new();
    let reference = WinchTransformer::new(
        &cfg(),
        VarBuilder::from_varmap(&vars, candle_core::DType::F32, &Device::Cpu),
    )
    .expect("candle model");
    let mut net = WinchNet::new(&cfg(), 7).expect("net");
    let data = vars.data().lock().expect("lock");
    for (name, var) in data.iter() {
        let values: Vec<f32> = var
            .as_tensor()
            .flatten_all()
            .and_then(|t| t.to_vec1())
            .expect("values");
        net.set(name, var.dims(), &values)
            .expect("same names and shapes");
    }
    assert_eq!(data.len(), net.named().len(), "the same parameter set");
    drop(data);
    (vars, reference, net)
}

#[test]
fn forward_and_gradients_match_candle_autograd() {
    let (vars, reference, net) = twins();
    let (b, t) = (3, 7);
    let x = tokens(b, t, 0.3);
    // Left padding in the second window, as at an episode start.
    let mut keep = vec![1.0f32; b * t];
    keep[t..t + 3].fill(0.0);
    // The loss Σ r ⊙ output, with r = 0 at padding positions (never scored).
    let r: Vec<f32> = (0..b * t * 3)
        .map(|i| {
            if keep[i / 3] == 0.0 {
                0.0
            } else {
                (i as f32 * 0.91).cos()
            }
        })
        .collect();
    let dev = Device::Cpu;
    let xt = Tensor::from_slice(&x, (b, t, 15), &dev).expect("x");
    let mt = Tensor::from_slice(&keep, (b, t), &dev).expect("mask");
    let rt = Tensor::from_slice(&r, (b, t, 3), &dev).expect("r");
    let out = reference.forward(&xt, &mt).expect("forward");
    let loss = (&out * &rt).and_then(|l| l.sum_all()).expect("loss");
    let grads = loss.backward().expect("backward");
    let out_ref: Vec<f32> = out.flatten_all().and_then(|o| o.to_vec1()).expect("out");

    let mut ws = Workspace::default();
    net.forward(&x, &keep, b, t, &mut ws).expect("forward");
    for (i, (a, e)) in ws.output().iter().zip(&out_ref).enumerate() {
        if keep[i / 3] != 0.0 {
            assert!((a - e).abs() < 1e-4, "output {i}: {a} vs {e}");
        }
    }
    let mut grad = vec![0.0f32; net.params().len()];
    net.backward(&mut ws, &r, &mut grad).expect("backward");
    let data = vars.data().lock().expect("lock");
    for (name, _, ours) in net.split(&grad) {
        let expected: Vec<f32> = grads
            .get(data[name].as_tensor())
            .expect("candle gradient")
            .flatten_all()
            .and_then(|g| g.to_vec1())
            .expect("vec");
        let scale = expected.iter().fold(1e-3f32, |m, g| m.max(g.abs()));
        for (k, (a, e)) in ours.iter().zip(&expected).enumerate() {
            assert!(
                (a - e).abs() <= 2e-3 * scale,
                "{name}[{k}]: {a} vs {e} (scale {scale})"
            );
        }
    }
}

#[test]
fn a_future_token_never_changes_an_earlier_prediction() {
    let net = WinchNet::new(&cfg(), 1).expect("net");
    let a = tokens(1, 6, 0.0);
    let mut b = a.clone();
    for v in &mut b[3 * 15..4 * 15] {
        *v += 5.0;
    }
    let mut ws = Workspace::default();
    net.forward(&a, &[1.0; 6], 1, 6, &mut ws).expect("a");
    let pa = ws.output().to_vec();
    net.forward(&b, &[1.0; 6], 1, 6, &mut ws).expect("b");
    let pb = ws.output().to_vec();
    assert_eq!(pa[..9], pb[..9], "positions 0..3 unchanged");
    assert_ne!(pa[9..12], pb[9..12], "the changed position itself moves");
}

#[test]
fn the_decision_path_equals_the_last_position_of_the_full_pass() {
    let net = WinchNet::new(&cfg(), 3).expect("net");
    let x = tokens(1, 8, 2.0);
    let mut ws = Workspace::default();
    net.forward(&x, &[1.0; 8], 1, 8, &mut ws).expect("forward");
    let full = ws.output()[7 * 3..].to_vec();
    let last = net
        .predict_last(&x, 8, &mut Workspace::default())
        .expect("last");
    for (a, e) in last.iter().zip(&full) {
        assert!((a - e).abs() < 1e-5, "{last:?} vs {full:?}");
    }
    assert!(
        net.predict_last(&tokens(1, 9, 0.0), 9, &mut ws).is_err(),
        "over max_len"
    );
    assert!(
        net.forward(&x, &[1.0; 7], 1, 8, &mut ws).is_err(),
        "mask length"
    );
}
