//! Matrix products on flat `f32` buffers, straight to `gemm` with strides: the kernels of the
//! hand-written networks (the winch transformer, the fused SAC update).

/// `dst[m×n] (+)= a[m×k] · b[k×n]`, each operand given by its row and column strides.
#[allow(clippy::too_many_arguments)]
pub fn matmul(
    (m, n, k): (usize, usize, usize),
    dst: &mut [f32],
    dst_rs: usize,
    accumulate: bool,
    a: &[f32],
    (a_rs, a_cs): (usize, usize),
    b: &[f32],
    (b_rs, b_cs): (usize, usize),
) {
    if m == 0 || n == 0 {
        return;
    }
    let end = |rows: usize, cols: usize, rs: usize, cs: usize| (rows - 1) * rs + (cols - 1) * cs;
    assert!(end(m, n, dst_rs, 1) < dst.len(), "gemm: dst out of bounds");
    if k == 0 {
        if !accumulate {
            for r in 0..m {
                dst[r * dst_rs..r * dst_rs + n].fill(0.0);
            }
        }
        return;
    }
    assert!(end(m, k, a_rs, a_cs) < a.len(), "gemm: lhs out of bounds");
    assert!(end(k, n, b_rs, b_cs) < b.len(), "gemm: rhs out of bounds");
    // SAFETY: every element the product reads or writes lies inside the slices (checked
    // above), `dst` is exclusively borrowed and does not alias `a` or `b`.
    #[allow(unsafe_code)]
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            accumulate,
            a.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}
