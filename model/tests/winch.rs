//! The winch transformer: shapes, the causal and padding masks, gradients, and learning.

use buoy_model::{WinchConfig, WinchTransformer};
use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};

fn model() -> (VarMap, WinchTransformer) {
    let vars = VarMap::new();
    let m = WinchTransformer::new(
        &WinchConfig {
            max_len: 8,
            ..WinchConfig::default()
        },
        VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu),
    )
    .expect("model");
    (vars, m)
}

fn tokens(b: usize, t: usize, salt: f32) -> Vec<f32> {
    (0..b * t * 15)
        .map(|i| (i as f32 * 0.37 + salt).sin())
        .collect()
}

fn run(m: &WinchTransformer, x: &[f32], mask: &[f32], b: usize, t: usize) -> Vec<f32> {
    let x = Tensor::from_slice(x, (b, t, 15), &Device::Cpu).expect("x");
    let mask = Tensor::from_slice(mask, (b, t), &Device::Cpu).expect("mask");
    m.forward(&x, &mask)
        .expect("forward")
        .flatten_all()
        .expect("flat")
        .to_vec1()
        .expect("vec")
}

#[test]
fn one_prediction_of_three_lengths_per_position() {
    let (_, m) = model();
    let out = run(&m, &tokens(2, 5, 0.0), &[1.0; 10], 2, 5);
    assert_eq!(out.len(), 2 * 5 * 3);
    let x = Tensor::zeros((1, 9, 15), DType::F32, &Device::Cpu).expect("x");
    let mask = Tensor::ones((1, 9), DType::F32, &Device::Cpu).expect("m");
    assert!(
        m.forward(&x, &mask).is_err(),
        "longer than max_len is refused"
    );
}

#[test]
fn a_future_token_never_changes_an_earlier_prediction() {
    let (_, m) = model();
    let a = tokens(1, 6, 0.0);
    let mut b = a.clone();
    for v in &mut b[3 * 15..4 * 15] {
        *v += 5.0;
    }
    let (pa, pb) = (run(&m, &a, &[1.0; 6], 1, 6), run(&m, &b, &[1.0; 6], 1, 6));
    for pos in 0..3 {
        assert_eq!(
            pa[pos * 3..pos * 3 + 3],
            pb[pos * 3..pos * 3 + 3],
            "position {pos}"
        );
    }
    assert_ne!(
        pa[3 * 3..4 * 3],
        pb[3 * 3..4 * 3],
        "the changed position itself moves"
    );
}

#[test]
fn padding_is_never_attended_to() {
    let (_, m) = model();
    let mask = [0.0, 0.0, 1.0, 1.0, 1.0];
    let a = tokens(1, 5, 1.0);
    let mut b = a.clone();
    for v in &mut b[..2 * 15] {
        *v = -3.0;
    }
    let (pa, pb) = (run(&m, &a, &mask, 1, 5), run(&m, &b, &mask, 1, 5));
    assert_eq!(pa[2 * 3..], pb[2 * 3..]);
}

#[test]
fn training_reduces_the_loss_and_every_parameter_gets_a_gradient() {
    let (vars, m) = model();
    let (b, t) = (8, 6);
    let x = Tensor::from_vec(tokens(b, t, 2.0), (b, t, 15), &Device::Cpu).expect("x");
    // Target: a fixed function of the current token (the first three inputs, scaled).
    let y = (x.narrow(2, 0, 3).expect("narrow") * 0.5).expect("y");
    let mask = Tensor::ones((b, t), DType::F32, &Device::Cpu).expect("mask");
    let loss = |m: &WinchTransformer| {
        (m.forward(&x, &mask).expect("fwd") - &y)
            .expect("diff")
            .sqr()
            .expect("sq")
            .mean_all()
            .expect("mean")
    };
    let l0 = loss(&m);
    let grads = l0.backward().expect("backward");
    let data = vars.data().lock().expect("lock");
    for (name, var) in data.iter() {
        let g = grads
            .get(var.as_tensor())
            .unwrap_or_else(|| panic!("{name} has no gradient"));
        let n: f32 = g
            .sqr()
            .expect("sq")
            .sum_all()
            .expect("sum")
            .to_scalar()
            .expect("s");
        assert!(n > 0.0, "{name} has a zero gradient");
    }
    drop(data);
    let mut opt = AdamW::new(
        vars.all_vars(),
        ParamsAdamW {
            lr: 3e-3,
            weight_decay: 0.0,
            ..ParamsAdamW::default()
        },
    )
    .expect("opt");
    let first: f32 = l0.to_scalar().expect("s");
    let mut last = first;
    for _ in 0..150 {
        let l = loss(&m);
        last = l.to_scalar().expect("s");
        opt.backward_step(&l).expect("step");
    }
    assert!(last < first * 0.2, "loss {first} -> {last}");
}
