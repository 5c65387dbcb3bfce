//! Flush-to-zero for the calling thread's float arithmetic.
//!
//! Training drives many values toward zero geometrically: Adam's first moment of a weight
//! whose gradient is zero (a dead ReLU) shrinks by β₁ per step, the softmax probabilities of
//! actions the policy has ruled out underflow. On their way to zero they pass through the
//! subnormal range, where x86 arithmetic takes a microcode assist per operation; a SAC
//! update was measured to slow from ≈ 280 to ≈ 190 per second once that set in. Treating
//! subnormals as zero (FTZ and DAZ) changes results only below 1.2e-38.

/// Sets FTZ and DAZ in this thread's MXCSR (x86-64; a no-op elsewhere). Call it at the start
/// of every thread that runs tensor arithmetic.
pub fn flush_denormals_to_zero() {
    #[cfg(target_arch = "x86_64")]
    {
        const FTZ: u32 = 1 << 15;
        const DAZ: u32 = 1 << 6;
        let mut csr: u32 = 0;
        #[allow(unsafe_code)]
        // SAFETY: reads and writes this thread's MXCSR only; FTZ and DAZ exist on every
        // x86-64 CPU (SSE2 and later) and change nothing but the handling of subnormals.
        unsafe {
            std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack));
            csr |= FTZ | DAZ;
            std::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack, readonly));
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn subnormal_results_become_zero_on_this_thread() {
        let handle = std::thread::spawn(|| {
            let tiny = std::hint::black_box(f32::MIN_POSITIVE);
            let before = tiny / std::hint::black_box(4.0f32);
            super::flush_denormals_to_zero();
            let after = tiny / std::hint::black_box(4.0f32);
            (before, after)
        });
        let (before, after) = handle.join().expect("thread");
        assert!(before > 0.0 && before.is_subnormal());
        #[cfg(target_arch = "x86_64")]
        assert_eq!(after, 0.0);
        #[cfg(not(target_arch = "x86_64"))]
        let _ = after;
    }
}
