//! Summaries of samples, one definition each: the arithmetic mean and the percentile by
//! linear interpolation between order statistics (Hyndman & Fan type 7, numpy's default), so
//! the median of an even count is the mean of the two middle values.

/// The arithmetic mean; NaN for an empty slice. Cost: one pass.
pub fn mean(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        f64::NAN
    } else {
        xs.iter().sum::<f64>() / xs.len() as f64
    }
}

/// The `q`-quantile (`q` in [0, 1]) of `sorted` (ascending, no NaN): with h = (n − 1)·q, the
/// value at ⌊h⌋ plus the fraction h − ⌊h⌋ of the step to the next. NaN for an empty slice.
/// Cost: O(1).
pub fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let h = (n - 1) as f64 * q.clamp(0.0, 1.0);
            let lo = h.floor() as usize;
            let hi = (lo + 1).min(n - 1);
            sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
        }
    }
}

/// The `q`-quantile of `xs` in any order (NaNs are left out). Cost: a copy and a sort.
pub fn quantile(xs: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = xs.iter().copied().filter(|x| !x.is_nan()).collect();
    v.sort_by(f64::total_cmp);
    quantile_sorted(&v, q)
}

/// The median ([`quantile`] at 0.5).
pub fn median(xs: &[f64]) -> f64 {
    quantile(xs, 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_of_nothing_is_nan() {
        assert!(mean(&[]).is_nan());
        assert_eq!(mean(&[1.0, 2.0, 6.0]), 3.0);
    }

    #[test]
    fn quantiles_interpolate_between_order_statistics() {
        let xs = [4.0, 1.0, 3.0, 2.0];
        assert_eq!(median(&xs), 2.5);
        assert_eq!(quantile(&xs, 0.0), 1.0);
        assert_eq!(quantile(&xs, 1.0), 4.0);
        // h = 3 · 0.25 = 0.75: 1 + 0.75 · (2 − 1).
        assert_eq!(quantile(&xs, 0.25), 1.75);
        // numpy.percentile([1, 2, 3, 4], 99) = 3.97.
        assert!((quantile(&xs, 0.99) - 3.97).abs() < 1e-12);
        assert_eq!(median(&[5.0]), 5.0);
        assert!(median(&[]).is_nan());
        assert_eq!(median(&[f64::NAN, 1.0, 3.0]), 2.0);
    }
}
