//! The hand-written numerics on flat `f32` buffers: matrix products straight to `gemm` with
//! strides, linear layers forward and backward, softmax and log-softmax — the kernels of the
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

/// `y[rows×o] = x[rows×i] · Wᵀ + b`, with `w` the weight `[o, i]` row-major and `b` the bias
/// `[o]` (`(i, o)` = `dims`). O(rows · i · o).
pub fn linear(x: &[f32], rows: usize, (i, o): (usize, usize), w: &[f32], b: &[f32], y: &mut [f32]) {
    for r in 0..rows {
        y[r * o..(r + 1) * o].copy_from_slice(&b[..o]);
    }
    matmul((rows, o, i), y, o, true, x, (i, 1), w, (1, i));
}

/// Backward of [`linear`] from `dy` (`[rows, o]`) and its input `x`: dW = dyᵀ·x into `dw`
/// (`[o, i]`) and db = Σ dy into `db`, added to them when `accumulate` and written otherwise.
/// O(rows · i · o).
#[allow(clippy::too_many_arguments)]
pub fn linear_backward(
    dy: &[f32],
    x: &[f32],
    rows: usize,
    (i, o): (usize, usize),
    dw: &mut [f32],
    db: &mut [f32],
    accumulate: bool,
) {
    matmul((o, i, rows), dw, i, accumulate, dy, (1, o), x, (i, 1));
    let db = &mut db[..o];
    if !accumulate {
        db.fill(0.0);
    }
    for row in dy[..rows * o].chunks_exact(o) {
        db.iter_mut().zip(row).for_each(|(s, d)| *s += d);
    }
}

/// The input gradient of [`linear`]: dx = dy·W (`[rows, i]`), added to `dx` when `accumulate`
/// and written otherwise. O(rows · i · o).
pub fn linear_input_gradient(
    dy: &[f32],
    rows: usize,
    (i, o): (usize, usize),
    w: &[f32],
    dx: &mut [f32],
    accumulate: bool,
) {
    matmul((rows, i, o), dx, i, accumulate, dy, (o, 1), w, (i, 1));
}

/// The gradient through a ReLU, in place: `grad` is zeroed wherever the ReLU's output `act`
/// is not positive. Written as a select rather than a branch so that it vectorises; it was a
/// quarter of an update's time as a conditional store. O(len).
pub fn relu_backward_in_place(grad: &mut [f32], act: &[f32]) {
    for (g, &a) in grad.iter_mut().zip(act) {
        *g = if a > 0.0 { *g } else { 0.0 };
    }
}

/// Softmax of `row` in place, its largest value subtracted first; entries of −∞ (masked ones)
/// get 0, and a row with nothing but them becomes zeros (nothing to attend to). O(len).
pub fn softmax_in_place(row: &mut [f32]) {
    let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if max == f32::NEG_INFINITY {
        row.fill(0.0);
        return;
    }
    let mut sum = 0.0f32;
    for v in row.iter_mut() {
        *v = (*v - max).exp();
        sum += *v;
    }
    let inv = 1.0 / sum;
    row.iter_mut().for_each(|v| *v *= inv);
}

/// `log π` of each row of `logits` (`[rows, n]`) into `log_probs` and `π` into `probs`: a
/// stable log-softmax (the row's largest logit subtracted first). O(rows · n).
pub fn log_softmax(logits: &[f32], n: usize, probs: &mut Vec<f32>, log_probs: &mut Vec<f32>) {
    probs.clear();
    log_probs.clear();
    for row in logits.chunks_exact(n) {
        let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let sum: f32 = row.iter().map(|z| (z - max).exp()).sum();
        let log_sum = sum.ln();
        for &z in row {
            let lp = z - max - log_sum;
            log_probs.push(lp);
            probs.push(lp.exp());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_linear_layer_and_its_gradients_match_the_hand_computed_values() {
        // Two rows through W = [[1, 2], [3, 4], [5, 6]] (3 outputs of 2 inputs), b = [1, 0, −1].
        let (w, b) = ([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], [1.0, 0.0, -1.0]);
        let x = [1.0, -1.0, 0.5, 2.0];
        let mut y = [9.0f32; 6];
        linear(&x, 2, (2, 3), &w, &b, &mut y);
        assert_eq!(y, [0.0, -1.0, -2.0, 5.5, 9.5, 13.5]);
        // dy = [[1, 0, 2], [0, 1, 0]]: dW = dyᵀ·x, db = Σ dy, dx = dy·W.
        let dy = [1.0, 0.0, 2.0, 0.0, 1.0, 0.0];
        let (mut dw, mut db) = ([7.0f32; 6], [7.0f32; 3]);
        linear_backward(&dy, &x, 2, (2, 3), &mut dw, &mut db, false);
        assert_eq!(dw, [1.0, -1.0, 0.5, 2.0, 2.0, -2.0]);
        assert_eq!(db, [1.0, 1.0, 2.0]);
        linear_backward(&dy, &x, 2, (2, 3), &mut dw, &mut db, true);
        assert_eq!(db, [2.0, 2.0, 4.0], "accumulated");
        assert_eq!(dw[5], -4.0);
        let mut dx = [0.0f32; 4];
        linear_input_gradient(&dy, 2, (2, 3), &w, &mut dx, false);
        assert_eq!(dx, [11.0, 14.0, 3.0, 4.0]);
    }

    #[test]
    fn the_relu_gradient_passes_only_where_the_output_was_positive() {
        let mut g = [1.0f32, -2.0, 3.0, 4.0, 5.0];
        relu_backward_in_place(&mut g, &[0.5, 2.0, 0.0, -1.0, f32::MIN_POSITIVE]);
        assert_eq!(g, [1.0, -2.0, 0.0, 0.0, 5.0]);
    }

    #[test]
    fn softmax_is_stable_masks_minus_infinity_and_empties_a_fully_masked_row() {
        let mut row = [1000.0, 1000.0, f32::NEG_INFINITY];
        softmax_in_place(&mut row);
        assert_eq!(row, [0.5, 0.5, 0.0]);
        let mut row = [0.0, 2.0f32.ln()];
        softmax_in_place(&mut row);
        assert!((row[0] - 1.0 / 3.0).abs() < 1e-7 && (row[1] - 2.0 / 3.0).abs() < 1e-7);
        let mut masked = [f32::NEG_INFINITY; 3];
        softmax_in_place(&mut masked);
        assert_eq!(masked, [0.0; 3], "nothing to attend to");
    }

    #[test]
    fn log_softmax_is_stable_and_normalised() {
        let (mut p, mut lp) = (Vec::new(), Vec::new());
        log_softmax(&[1000.0, 1000.0, 0.0, -5.0, 2.0, 1.0], 3, &mut p, &mut lp);
        assert!((p[0] - 0.5).abs() < 1e-6 && (p[1] - 0.5).abs() < 1e-6 && p[2] == 0.0);
        let s: f32 = p[3..].iter().sum();
        assert!((s - 1.0).abs() < 1e-6);
        // Row [−5, 2, 1]: log π(2) = −ln(e⁻⁷ + 1 + e⁻¹).
        let want = -(f32::exp(-7.0) + 1.0 + f32::exp(-1.0)).ln();
        assert!((lp[4] - want).abs() < 1e-6, "{} vs {want}", lp[4]);
    }
}
