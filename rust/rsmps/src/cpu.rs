//! What this CPU can run: the AVX2 loops of the row products and the neighbour search are
//! chosen at run time, so that the wheels stay baseline x86-64 and every CPU gets bitwise the
//! same results (the AVX2 loops repeat the scalar arithmetic lane by lane, without fused
//! multiply-adds; `tests/determinism.rs` runs a simulation both ways).

use std::sync::atomic::{AtomicBool, Ordering};

static SCALAR_ONLY: AtomicBool = AtomicBool::new(false);

/// Whether the AVX2 loops run: the CPU has AVX2 (detected once), the environment variable
/// `RSMPS_NO_AVX2` was not set at the first call, and [`set_scalar_only`] has not turned them
/// off.
#[inline(always)]
pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::sync::OnceLock;
        static AVX2: OnceLock<bool> = OnceLock::new();
        *AVX2.get_or_init(|| {
            std::is_x86_feature_detected!("avx2") && std::env::var_os("RSMPS_NO_AVX2").is_none()
        }) && !SCALAR_ONLY.load(Ordering::Relaxed)
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// Runs only the scalar loops from now on (`true`), or the AVX2 ones again where the CPU has
/// them (`false`), in the whole process. Results are bitwise the same either way: for
/// comparisons of speed and for the tests that check it.
pub fn set_scalar_only(on: bool) {
    SCALAR_ONLY.store(on, Ordering::Relaxed);
}
