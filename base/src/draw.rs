//! Uniform draws in [0, 1) from 64 random bits, the one conversion every sampler uses
//! (environment noise, replay sampling, exploration, initialisation, backoff jitter), and the
//! one normal draw built on it.

use rand_core::RngCore;

/// 2⁻⁵³: the spacing of the values [`unit`] returns.
const UNIT: f64 = 1.0 / (1u64 << 53) as f64;

/// The top 53 bits of `bits` as a float in [0, 1): every multiple of 2⁻⁵³ equally likely
/// (the conversion rand's `StandardUniform` uses for `f64`).
#[inline]
pub fn unit(bits: u64) -> f64 {
    (bits >> 11) as f64 * UNIT
}

/// A uniform draw in [0, 1) from `rng`'s next 64 bits. Cost: one `next_u64`.
#[inline]
pub fn uniform(rng: &mut impl RngCore) -> f64 {
    unit(rng.next_u64())
}

/// The midpoint of [`unit`]'s cell for `bits`: a draw in (0, 1] (the top cell rounds to 1),
/// never 0, which is what a logarithm needs.
#[inline]
pub fn open_unit(bits: u64) -> f64 {
    ((bits >> 11) as f64 + 0.5) * UNIT
}

/// A standard normal draw (Box–Muller, the cosine of the pair), the one every Gaussian uses
/// (the current's variation, sensor noise, the winch network's initial weights). Cost: two
/// `next_u64`, one logarithm, one square root, one cosine.
#[inline]
pub fn normal(rng: &mut impl RngCore) -> f64 {
    let (a, b) = (open_unit(rng.next_u64()), open_unit(rng.next_u64()));
    (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
}

/// A small seedable source for draws that need no statistical quality and no state beyond a
/// `u64` (backoff jitter, load spreading): SplitMix64, so every seed, 0 included, gives a
/// full-period sequence and nearby seeds give unrelated ones.
#[derive(Clone, Debug)]
pub struct SplitMix(u64);

impl SplitMix {
    /// A source seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The next uniform draw in [0, 1).
    pub fn next_unit(&mut self) -> f64 {
        unit(self.next_u64())
    }

    /// The next 64 bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_draws_are_standard_and_never_take_the_log_of_zero() {
        assert!(open_unit(0) > 0.0 && open_unit(u64::MAX) <= 1.0);
        let mut rng = SplitMix::new(7);
        struct Source<'a>(&'a mut SplitMix);
        impl RngCore for Source<'_> {
            fn next_u32(&mut self) -> u32 {
                (self.0.next_u64() >> 32) as u32
            }
            fn next_u64(&mut self) -> u64 {
                self.0.next_u64()
            }
            fn fill_bytes(&mut self, dst: &mut [u8]) {
                rand_core::impls::fill_bytes_via_next(self, dst)
            }
        }
        let mut src = Source(&mut rng);
        let xs: Vec<f64> = (0..100_000).map(|_| normal(&mut src)).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!(
            mean.abs() < 0.01 && (var - 1.0).abs() < 0.02,
            "{mean} {var}"
        );
        assert!(xs.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn unit_spans_zero_to_just_below_one() {
        assert_eq!(unit(0), 0.0);
        assert_eq!(unit(u64::MAX), 1.0 - UNIT);
        assert_eq!(unit(1 << 63), 0.5);
        // The low 11 bits never matter.
        assert_eq!(unit(0x7FF), 0.0);
    }

    #[test]
    fn splitmix_matches_its_reference_values() {
        // Reference: the first outputs of SplitMix64 seeded with 0 (Vigna's splitmix64.c).
        let mut s = SplitMix::new(0);
        assert_eq!(s.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(s.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        let mut a = SplitMix::new(1);
        let mut b = SplitMix::new(2);
        assert_ne!(a.next_u64(), b.next_u64());
    }

    #[test]
    fn draws_are_uniform_enough() {
        let mut s = SplitMix::new(7);
        let n = 100_000;
        let mean = (0..n).map(|_| s.next_unit()).sum::<f64>() / n as f64;
        assert!((mean - 0.5).abs() < 0.005, "{mean}");
    }
}
