//! What this CPU can run: the AVX2 loops of the row products and the neighbour search are
//! chosen at run time, so that the wheels stay baseline x86-64 and every CPU gets bitwise the
//! same results (the AVX2 loops repeat the scalar arithmetic lane by lane, without fused
//! multiply-adds).

/// Whether the AVX2 loops run (detected once; the environment variable `RSMPS_NO_AVX2` set turns
/// them off, to compare).
#[inline(always)]
pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::sync::OnceLock;
        static AVX2: OnceLock<bool> = OnceLock::new();
        *AVX2.get_or_init(|| {
            std::is_x86_feature_detected!("avx2") && std::env::var_os("RSMPS_NO_AVX2").is_none()
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}
