//! Weights ↔ safetensors bytes. The file's metadata carries the format and the policy version,
//! so a weight update on the wire is self-describing.

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;

use crate::{ModelError, PolicyHead};

/// Metadata key of the format name.
pub const FORMAT_KEY: &str = "format";
/// Format name of policy weights.
pub const FORMAT: &str = "buoy-weights-v1";
/// Metadata key of the version.
pub const VERSION_KEY: &str = "policy_version";
/// Metadata key of a policy's head ([`PolicyHead::tag`]); absent: categorical.
pub const HEAD_KEY: &str = "policy_head";

/// Serialises every variable of `vars` whose name starts with `prefix` (all with `""`), as f32,
/// with `version` in the metadata.
pub fn to_safetensors(vars: &VarMap, prefix: &str, version: u64) -> Result<Vec<u8>, ModelError> {
    to_safetensors_with(vars, prefix, version, &[])
}

/// A policy's weights (`policy.*` of `vars`) with `version` and its head in the metadata.
pub fn policy_safetensors(
    vars: &VarMap,
    version: u64,
    head: PolicyHead,
) -> Result<Vec<u8>, ModelError> {
    policy_safetensors_as(vars, version, head, WireDtype::F32)
}

/// How the weights a learner publishes are stored: f32 (exact), or f16, half the bytes to
/// every watcher, each value rounded to 11 significant bits (a relative error ≤ 2⁻¹¹; the
/// actors act with the rounded policy, the learner trains and evaluates its own f32 one).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WireDtype {
    /// Exact.
    #[default]
    F32,
    /// Half the bytes.
    F16,
}

/// [`policy_safetensors`] with its values stored as `dtype`.
pub fn policy_safetensors_as(
    vars: &VarMap,
    version: u64,
    head: PolicyHead,
    dtype: WireDtype,
) -> Result<Vec<u8>, ModelError> {
    to_safetensors_as(vars, "policy.", version, &[(HEAD_KEY, head.tag())], dtype)
}

/// The variables of `vars` whose names start with `prefix`.
fn prefixed(vars: &VarMap, prefix: &str) -> Result<Vec<(String, Tensor)>, ModelError> {
    let data = vars
        .data()
        .lock()
        .map_err(|_| ModelError::Weights("variable map lock poisoned".into()))?;
    Ok(data
        .iter()
        .filter(|(name, _)| name.starts_with(prefix))
        .map(|(name, var)| (name.clone(), var.as_tensor().clone()))
        .collect())
}

/// [`to_safetensors`] with `extra` metadata entries.
pub fn to_safetensors_with(
    vars: &VarMap,
    prefix: &str,
    version: u64,
    extra: &[(&str, String)],
) -> Result<Vec<u8>, ModelError> {
    to_safetensors_as(vars, prefix, version, extra, WireDtype::F32)
}

/// [`to_safetensors_with`] with the values stored as `dtype`.
fn to_safetensors_as(
    vars: &VarMap,
    prefix: &str,
    version: u64,
    extra: &[(&str, String)],
    dtype: WireDtype,
) -> Result<Vec<u8>, ModelError> {
    let tensors = prefixed(vars, prefix)?;
    let mut metadata: HashMap<String, String> = HashMap::from([
        (FORMAT_KEY.into(), FORMAT.into()),
        (VERSION_KEY.into(), version.to_string()),
    ]);
    for (k, v) in extra {
        metadata.insert((*k).to_string(), v.clone());
    }
    encode_tensors_as(&tensors, metadata, dtype)
}

/// Serialises named tensors (as f32, sorted by name) with `metadata`: the safetensors layout
/// shared by weights and the learner's checkpoint files.
pub fn encode_tensors(
    tensors: &[(String, Tensor)],
    metadata: HashMap<String, String>,
) -> Result<Vec<u8>, ModelError> {
    encode_tensors_as(tensors, metadata, WireDtype::F32)
}

/// [`encode_tensors`] with the values stored as `dtype`. O(values).
pub fn encode_tensors_as(
    tensors: &[(String, Tensor)],
    metadata: HashMap<String, String>,
    dtype: WireDtype,
) -> Result<Vec<u8>, ModelError> {
    let mut views = tensors
        .iter()
        .map(|(name, t)| {
            let shape = t.dims().to_vec();
            let values = t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
            let bytes: Vec<u8> = match dtype {
                WireDtype::F32 => values.iter().flat_map(|v| v.to_le_bytes()).collect(),
                WireDtype::F16 => values
                    .iter()
                    .flat_map(|&v| half::f16::from_f32(v).to_le_bytes())
                    .collect(),
            };
            Ok((name.clone(), shape, bytes))
        })
        .collect::<Result<Vec<_>, candle_core::Error>>()?;
    views.sort_by(|a, b| a.0.cmp(&b.0));
    let stored = match dtype {
        WireDtype::F32 => safetensors::Dtype::F32,
        WireDtype::F16 => safetensors::Dtype::F16,
    };
    let owned: Vec<(String, safetensors::tensor::TensorView<'_>)> = views
        .iter()
        .map(|(name, shape, bytes)| {
            safetensors::tensor::TensorView::new(stored, shape.clone(), bytes)
                .map(|v| (name.clone(), v))
                .map_err(|e| ModelError::Weights(e.to_string()))
        })
        .collect::<Result<_, _>>()?;
    safetensors::serialize(owned, Some(metadata)).map_err(|e| ModelError::Weights(e.to_string()))
}

/// Tensors by name.
pub type NamedTensors = HashMap<String, Tensor>;

/// Decodes safetensors bytes of finite f32 (or f16, widened to f32) tensors: tensors by
/// name, and the metadata.
pub fn decode_tensors(
    bytes: &[u8],
    device: &Device,
) -> Result<(NamedTensors, HashMap<String, String>), ModelError> {
    let bad = |m: String| ModelError::Weights(m);
    let (_, meta) =
        safetensors::SafeTensors::read_metadata(bytes).map_err(|e| bad(e.to_string()))?;
    let meta = meta.metadata().clone().unwrap_or_default();
    let st = safetensors::SafeTensors::deserialize(bytes).map_err(|e| bad(e.to_string()))?;
    let mut tensors = HashMap::new();
    for (name, view) in st.tensors() {
        let values: Vec<f32> = match view.dtype() {
            safetensors::Dtype::F32 => view
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            safetensors::Dtype::F16 => view
                .data()
                .chunks_exact(2)
                .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
            other => {
                return Err(bad(format!("{name}: dtype {other:?}, expected F32 or F16")));
            }
        };
        if values.iter().any(|v| !v.is_finite()) {
            return Err(bad(format!("{name}: non-finite value")));
        }
        tensors.insert(name, Tensor::from_vec(values, view.shape(), device)?);
    }
    Ok((tensors, meta))
}

/// Decoded weights: tensors by name, the policy version and the head.
#[derive(Debug)]
pub struct Weights {
    /// Tensors by parameter name.
    pub tensors: HashMap<String, Tensor>,
    /// The policy version they belong to.
    pub version: u64,
    /// The `policy_head` metadata, when present.
    pub head: Option<String>,
}

/// Decodes safetensors bytes written by [`to_safetensors`].
pub fn from_safetensors(bytes: &[u8], device: &Device) -> Result<Weights, ModelError> {
    let bad = |m: String| ModelError::Weights(m);
    let (tensors, meta) = decode_tensors(bytes, device)?;
    if meta.get(FORMAT_KEY).map(String::as_str) != Some(FORMAT) {
        return Err(bad(format!(
            "not {FORMAT} weights (format {:?})",
            meta.get(FORMAT_KEY)
        )));
    }
    let version = meta
        .get(VERSION_KEY)
        .and_then(|v| v.parse().ok())
        .ok_or_else(|| bad("missing or malformed policy_version".into()))?;
    Ok(Weights {
        tensors,
        version,
        head: meta.get(HEAD_KEY).cloned(),
    })
}

/// Copies `weights` into the matching variables of `vars`. Every variable under `prefix` must
/// be present with the same shape; nothing is changed unless all are.
pub fn load_into(vars: &VarMap, prefix: &str, weights: &Weights) -> Result<(), ModelError> {
    let data = vars
        .data()
        .lock()
        .map_err(|_| ModelError::Weights("variable map lock poisoned".into()))?;
    let targets: Vec<_> = data.iter().filter(|(n, _)| n.starts_with(prefix)).collect();
    for (name, var) in &targets {
        let t = weights
            .tensors
            .get(*name)
            .ok_or_else(|| ModelError::Weights(format!("missing tensor {name}")))?;
        if t.dims() != var.dims() {
            return Err(ModelError::Weights(format!(
                "{name}: shape {:?}, expected {:?}",
                t.dims(),
                var.dims()
            )));
        }
    }
    for (name, var) in targets {
        if let Some(t) = weights.tensors.get(name) {
            var.set(&t.to_dtype(var.dtype())?)?;
        }
    }
    Ok(())
}
