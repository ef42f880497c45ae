//! Subnormal ("denormal") floats flushed to zero on the calling thread.
//!
//! Arithmetic on subnormal f32 values (below 1.18e-38) runs through a microcode assist on x86
//! and is tens of times slower than on normal numbers. The softmax over a categorical value or
//! reward support (121 bins for Pendulum's value) produces them as soon as the head is
//! confident, and the gradients through it carry them into the matrix products of the backward
//! pass: measured on this project's Pendulum training, the gemm microkernel went from 27% of the
//! profile at 5k env steps to 76% at 15k, with the same work per log interval (BENCHMARKS.md). Flushing them is what XLA does on CPU by default and
//! what `torch.set_flush_denormal(True)` does.
//!
//! The mode is per thread; threads created afterwards start with their creator's mode (C11
//! 7.6, and Linux copies the FP state on `clone`), so set it before a backend spawns workers.
//! It changes results: a value that would be subnormal becomes 0 (FTZ), and a subnormal input
//! reads as 0 (DAZ), so a run with the flag need not be bit-identical to one without (of the
//! seven pairs measured in BENCHMARKS.md, six were; CartPole seed 1's losses drifted in the
//! 5th significant digit after 40k steps, with the same evaluations).

/// Turns on flush-to-zero (and on x86, denormals-are-zero) for this thread. Returns `false`
/// where the architecture has no such mode here (nothing changes then).
pub fn flush_denormals() -> bool {
    mode::set(mode::get() | mode::FLUSH);
    mode::SUPPORTED
}

/// Whether this thread currently flushes subnormal results to zero.
pub fn flushing_denormals() -> bool {
    mode::SUPPORTED && mode::get() & mode::FLUSH == mode::FLUSH
}

#[cfg(target_arch = "x86_64")]
mod mode {
    use std::arch::asm;

    /// MXCSR bit 15 (flush to zero) and bit 6 (denormals are zero).
    pub const FLUSH: u32 = 0x8040;
    pub const SUPPORTED: bool = true;

    pub fn get() -> u32 {
        let mut mxcsr: u32 = 0;
        // SAFETY: `stmxcsr` stores the 4-byte MXCSR into `mxcsr`, a live, aligned u32.
        #[allow(unsafe_code)]
        unsafe {
            asm!("stmxcsr [{}]", in(reg) &mut mxcsr, options(nostack, preserves_flags));
        }
        mxcsr
    }

    pub fn set(mxcsr: u32) {
        // SAFETY: loads a value read by `get` with only the FTZ/DAZ bits added; no exception is
        // unmasked, so no floating-point operation can trap afterwards.
        #[allow(unsafe_code)]
        unsafe {
            asm!("ldmxcsr [{}]", in(reg) &mxcsr, options(nostack, preserves_flags, readonly));
        }
    }
}

#[cfg(target_arch = "aarch64")]
mod mode {
    use std::arch::asm;

    /// FPCR bit 24 (flush to zero).
    pub const FLUSH: u64 = 1 << 24;
    pub const SUPPORTED: bool = true;

    pub fn get() -> u64 {
        let fpcr: u64;
        // SAFETY: reading FPCR has no side effect.
        #[allow(unsafe_code)]
        unsafe {
            asm!("mrs {}, fpcr", out(reg) fpcr, options(nomem, nostack, preserves_flags));
        }
        fpcr
    }

    pub fn set(fpcr: u64) {
        // SAFETY: writes back a value read by `get` with only the FZ bit added.
        #[allow(unsafe_code)]
        unsafe {
            asm!("msr fpcr, {}", in(reg) fpcr, options(nomem, nostack, preserves_flags));
        }
    }
}

#[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
mod mode {
    pub const FLUSH: u32 = 0;
    pub const SUPPORTED: bool = false;
    pub fn get() -> u32 {
        0
    }
    pub fn set(_: u32) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::hint::black_box;

    #[test]
    fn subnormal_products_become_zero_on_this_thread_and_its_children() {
        // A fresh thread, so the test harness's own thread keeps its mode.
        std::thread::spawn(|| {
            let tiny = || black_box(1e-30f32) * black_box(1e-10f32);
            assert!(!flushing_denormals());
            assert!(
                tiny() > 0.0 && !tiny().is_normal(),
                "1e-40 is subnormal by default"
            );
            assert!(flush_denormals());
            assert!(flushing_denormals());
            assert_eq!(tiny(), 0.0);
            assert_eq!(
                black_box(1e-20f32) * black_box(1e-10f32),
                1e-30,
                "normal values unchanged"
            );
            let child = std::thread::spawn(move || (tiny(), flushing_denormals()));
            assert_eq!(child.join().expect("child thread"), (0.0, true));
        })
        .join()
        .expect("test thread");
    }
}
