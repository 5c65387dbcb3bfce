//! The networks: shapes, parameter names, and weights that survive the safetensors round trip.

use buoy_model::weights::{
    WireDtype, from_safetensors, load_into, policy_safetensors_as, to_safetensors,
};
use buoy_model::{MlpConfig, ModelError, PolicyHead, PolicyNet, TwinQ};
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};

fn cfg() -> MlpConfig {
    MlpConfig {
        input: 11,
        hidden: vec![32, 16],
        output: 5,
    }
}

fn obs(rows: usize) -> Tensor {
    let values: Vec<f32> = (0..rows * 11)
        .map(|i| ((i * 7) % 13) as f32 / 13.0 - 0.5)
        .collect();
    Tensor::from_vec(values, (rows, 11), &Device::Cpu).expect("obs")
}

#[test]
fn outputs_have_one_value_per_action_and_names_mirror_the_structs() {
    let vars = VarMap::new();
    let vb = VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu);
    let policy = PolicyNet::new(&cfg(), vb.clone()).expect("policy");
    let q = TwinQ::new(&cfg(), vb).expect("critics");
    assert_eq!(policy.logits(&obs(7)).expect("logits").dims(), &[7, 5]);
    let (q1, q2) = q.forward(&obs(3)).expect("q");
    assert_eq!((q1.dims(), q2.dims()), (&[3usize, 5][..], &[3usize, 5][..]));
    assert_ne!(
        q1.to_vec2::<f32>().expect("v"),
        q2.to_vec2::<f32>().expect("v"),
        "independent critics"
    );
    let mut names: Vec<String> = vars.data().lock().expect("lock").keys().cloned().collect();
    names.sort();
    assert!(
        names.contains(&"policy.layers.0.weight".to_string()),
        "{names:?}"
    );
    assert!(names.contains(&"q2.layers.2.bias".to_string()), "{names:?}");
    assert!(names.contains(&"q1.input_scale".to_string()), "{names:?}");
    assert_eq!(
        names.len(),
        3 * 7,
        "three MLPs of three layers, weight and bias each, and an input scale"
    );
    let greedy = policy.greedy(&obs(4)).expect("greedy");
    assert!(greedy.iter().all(|&a| a < 5));
}

#[test]
fn weights_round_trip_through_safetensors_with_their_version() {
    let src = VarMap::new();
    let policy = PolicyNet::new(
        &cfg(),
        VarBuilder::from_varmap(&src, DType::F32, &Device::Cpu),
    )
    .expect("policy");
    let bytes = to_safetensors(&src, "policy.", 42).expect("serialise");
    let w = from_safetensors(&bytes, &Device::Cpu).expect("decode");
    assert_eq!(w.version, 42);
    assert_eq!(w.tensors.len(), 7);

    let dst = VarMap::new();
    let copy = PolicyNet::new(
        &cfg(),
        VarBuilder::from_varmap(&dst, DType::F32, &Device::Cpu),
    )
    .expect("policy");
    let x = obs(5);
    assert_ne!(
        copy.logits(&x).expect("l").to_vec2::<f32>().expect("v"),
        policy.logits(&x).expect("l").to_vec2::<f32>().expect("v")
    );
    load_into(&dst, "policy.", &w).expect("load");
    assert_eq!(
        copy.logits(&x).expect("l").to_vec2::<f32>().expect("v"),
        policy.logits(&x).expect("l").to_vec2::<f32>().expect("v")
    );
}

#[test]
fn f16_weights_are_half_the_bytes_and_each_value_within_its_rounding() {
    let src = VarMap::new();
    let _policy = PolicyNet::new(
        &cfg(),
        VarBuilder::from_varmap(&src, DType::F32, &Device::Cpu),
    )
    .expect("policy");
    let head = PolicyHead::Categorical(5);
    let exact = policy_safetensors_as(&src, 7, head, WireDtype::F32).expect("f32");
    let half = policy_safetensors_as(&src, 7, head, WireDtype::F16).expect("f16");
    let values = |bytes: &[u8]| {
        let w = from_safetensors(bytes, &Device::Cpu).expect("decode");
        assert_eq!((w.version, w.tensors.len()), (7, 7));
        let mut names: Vec<&String> = w.tensors.keys().collect();
        names.sort();
        names
            .iter()
            .flat_map(|n| {
                w.tensors[*n]
                    .flatten_all()
                    .expect("flat")
                    .to_vec1::<f32>()
                    .expect("values")
            })
            .collect::<Vec<f32>>()
    };
    let (a, b) = (values(&exact), values(&half));
    assert_eq!(a.len(), b.len());
    // 11 significant bits: the relative error of a normal f16 is at most 2⁻¹¹ (the weights
    // here are far above f16's smallest normal, 6.1e-5, or exactly 0).
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() <= x.abs() / 2048.0 + 1e-7, "{x} → {y}");
    }
    assert!(a.iter().zip(&b).any(|(x, y)| x != y), "rounded");
    // The tensors' bytes halve; the header stays.
    let data = 4 * a.len();
    assert!(
        half.len() + data / 2 <= exact.len() + 64,
        "{} vs {}",
        half.len(),
        exact.len()
    );
}

#[test]
fn mismatched_or_corrupt_weights_are_refused_and_change_nothing() {
    let src = VarMap::new();
    PolicyNet::new(
        &cfg(),
        VarBuilder::from_varmap(&src, DType::F32, &Device::Cpu),
    )
    .expect("policy");
    let bytes = to_safetensors(&src, "policy.", 1).expect("serialise");
    let wide = MlpConfig {
        hidden: vec![64, 16],
        ..cfg()
    };
    let dst = VarMap::new();
    let other = PolicyNet::new(
        &wide,
        VarBuilder::from_varmap(&dst, DType::F32, &Device::Cpu),
    )
    .expect("policy");
    let before = other
        .logits(&obs(2))
        .expect("l")
        .to_vec2::<f32>()
        .expect("v");
    let w = from_safetensors(&bytes, &Device::Cpu).expect("decode");
    assert!(
        matches!(load_into(&dst, "policy.", &w), Err(ModelError::Weights(m)) if m.contains("shape"))
    );
    assert_eq!(
        other
            .logits(&obs(2))
            .expect("l")
            .to_vec2::<f32>()
            .expect("v"),
        before,
        "all or nothing"
    );
    assert!(
        from_safetensors(&bytes[..bytes.len() / 2], &Device::Cpu).is_err(),
        "truncated"
    );
    assert!(from_safetensors(b"not safetensors", &Device::Cpu).is_err());
    assert!(
        MlpConfig {
            hidden: vec![0],
            ..cfg()
        }
        .validate()
        .is_err()
    );
}
