//! The learner's in-place kernels on candle tensors: a tensor's f32 storage read where it lies
//! ([`with_values`]) and rewritten where it lies by a candle in-place custom op
//! ([`rewrite`]), so that optimiser steps, target updates and the fused update touch each
//! parameter once, with no temporary tensor.

use std::cell::RefCell;

use candle_core::{CpuStorage, InplaceOp1, Layout, Result, Storage, Tensor};

fn not_cpu_f32(what: &str) -> candle_core::Error {
    candle_core::Error::Msg(format!(
        "{what}: the in-place kernels need contiguous f32 tensors on the CPU"
    ))
}

/// Calls `f` with `t`'s values (row-major, contiguous) without copying them. Holds `t`'s
/// storage read lock for the call.
pub fn with_values<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> Result<R> {
    let (storage, layout) = t.storage_and_layout();
    match &*storage {
        Storage::Cpu(CpuStorage::F32(v)) => {
            let (start, end) = layout
                .contiguous_offsets()
                .ok_or_else(|| not_cpu_f32("read"))?;
            Ok(f(&v[start..end]))
        }
        _ => Err(not_cpu_f32("read")),
    }
}

/// An in-place candle op that hands the storage to a closure, once.
struct Rewrite<F>(RefCell<Option<F>>);

impl<F: FnOnce(&mut [f32])> InplaceOp1 for Rewrite<F> {
    fn name(&self) -> &'static str {
        "buoy-rewrite"
    }

    fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> Result<()> {
        let CpuStorage::F32(v) = storage else {
            return Err(not_cpu_f32("rewrite"));
        };
        let (start, end) = layout
            .contiguous_offsets()
            .ok_or_else(|| not_cpu_f32("rewrite"))?;
        if let Some(f) = self.0.borrow_mut().take() {
            f(&mut v[start..end]);
        }
        Ok(())
    }
}

/// Rewrites `t`'s values in place with `f` (a candle in-place custom op: `t` keeps its
/// storage, every tensor sharing it sees the change). Holds `t`'s storage write lock for the
/// call, so `f` must not read `t` through another handle.
pub fn rewrite(t: &Tensor, f: impl FnOnce(&mut [f32])) -> Result<()> {
    t.inplace_op1(&Rewrite(RefCell::new(Some(f))))
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn a_rewrite_changes_the_variable_every_handle_sees() {
        let v = Var::from_slice(&[1f32, 2.0, 3.0], 3, &Device::Cpu).expect("var");
        let alias = v.as_tensor().clone();
        rewrite(v.as_tensor(), |x| x.iter_mut().for_each(|a| *a *= 2.0)).expect("rewrite");
        assert_eq!(alias.to_vec1::<f32>().expect("values"), [2.0, 4.0, 6.0]);
        let sum = with_values(&alias, |x| x.iter().sum::<f32>()).expect("read");
        assert_eq!(sum, 12.0);
    }

    #[test]
    fn other_dtypes_are_refused() {
        let t = Tensor::new(&[1u32, 2], &Device::Cpu).expect("tensor");
        assert!(with_values(&t, |_| ()).is_err());
        assert!(rewrite(&t, |_| ()).is_err());
    }
}
