//! Seeded initial weights: candle's CPU device cannot be seeded, so every network the learner
//! trains is created by candle and then overwritten from the project's own generator, with the
//! distributions candle's `linear` draws from — weights N(0, 2/fan_in) (Kaiming, ReLU gain),
//! biases U(−1/√fan_in, 1/√fan_in) — so the same seed gives the same networks on every run.
//!
//! Each variable draws from its own stream, keyed by the seed and the variable's name, so adding
//! a network elsewhere in a map changes nothing about the others.

use candle_core::Tensor;
use candle_nn::VarMap;
use rand_core::SeedableRng;
use rand_pcg::Pcg64;

use crate::{ModelError, is_trainable};

/// FNV-1a of a name: the per-variable part of its stream's seed.
fn name_hash(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Overwrites every trainable variable of `vars` (`*.weight` `[out, in]`, `*.bias` `[out]`)
/// with draws seeded by `seed`; the fixed input scales are left as they are. O(parameters).
pub fn seed_weights(vars: &VarMap, seed: u64) -> Result<(), ModelError> {
    let data = vars
        .data()
        .lock()
        .map_err(|_| ModelError::Weights("variable map lock poisoned".into()))?;
    let fan_in_of = |name: &str| -> Option<usize> {
        let stem = name.strip_suffix(".bias")?;
        data.get(&format!("{stem}.weight"))
            .and_then(|w| w.dims().get(1).copied())
    };
    let mut names: Vec<&String> = data.keys().filter(|n| is_trainable(n)).collect();
    names.sort();
    for name in names {
        let var = &data[name];
        let n = var.elem_count();
        let mut rng = Pcg64::seed_from_u64(seed ^ name_hash(name));
        let values: Vec<f32> = if name.ends_with(".weight") {
            let fan_in = var.dims().get(1).copied().unwrap_or(1).max(1);
            let std = (2.0 / fan_in as f64).sqrt();
            (0..n)
                .map(|_| (std * buoy_base::draw::normal(&mut rng)) as f32)
                .collect()
        } else {
            let fan_in = fan_in_of(name).unwrap_or(n).max(1);
            let bound = 1.0 / (fan_in as f64).sqrt();
            (0..n)
                .map(|_| (bound * (2.0 * buoy_base::draw::uniform(&mut rng) - 1.0)) as f32)
                .collect()
        };
        var.set(&Tensor::from_vec(values, var.shape(), var.device())?)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{MlpConfig, PolicyNet};
    use candle_core::{DType, Device};
    use candle_nn::VarBuilder;

    fn net(seed: u64) -> Vec<(String, Vec<f32>)> {
        let vars = VarMap::new();
        let cfg = MlpConfig {
            input: 6,
            hidden: vec![64, 64],
            output: 5,
        };
        PolicyNet::new(
            &cfg,
            VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu),
        )
        .expect("net");
        seed_weights(&vars, seed).expect("seeded");
        let data = vars.data().lock().expect("vars");
        let mut out: Vec<_> = data
            .iter()
            .map(|(n, v)| {
                let values = v
                    .as_tensor()
                    .flatten_all()
                    .and_then(|t| t.to_vec1::<f32>())
                    .expect("values");
                (n.clone(), values)
            })
            .collect();
        out.sort_by(|a, b| a.0.cmp(&b.0));
        out
    }

    #[test]
    fn a_seed_fixes_every_weight_and_another_seed_changes_them() {
        let (a, b, c) = (net(7), net(7), net(8));
        assert_eq!(a, b);
        for ((name, x), (_, z)) in a.iter().zip(&c) {
            if is_trainable(name) {
                assert_ne!(x, z, "{name}");
            }
        }
    }

    #[test]
    fn weights_and_biases_have_candle_s_scales() {
        for (name, v) in net(3) {
            let n = v.len() as f64;
            let mean = v.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
            let var = v
                .iter()
                .map(|&x| (f64::from(x) - mean).powi(2))
                .sum::<f64>()
                / n;
            if name == "policy.layers.1.weight" {
                // N(0, 2/64) over 4096 draws.
                assert!((var - 2.0 / 64.0).abs() < 0.1 * 2.0 / 64.0, "{var}");
                assert!(mean.abs() < 0.01, "{mean}");
            }
            if name == "policy.layers.1.bias" {
                let bound = 1.0 / 8.0;
                assert!(v.iter().all(|x| f64::from(x.abs()) <= bound));
            }
            if name.ends_with(crate::INPUT_SCALE) {
                assert!(v.iter().all(|&x| x == 1.0), "the input scale is not drawn");
            }
        }
    }
}
