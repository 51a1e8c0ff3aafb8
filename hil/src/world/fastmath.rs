//! Cheap, exact-enough trigonometry for the hot path (each physics step needs the sines and
//! cosines of roll and pitch, which the tilt limit keeps small).

/// `(sin x, cos x)`. For |x| <= 1 rad by the Taylor series to degree 17/18 (error below 1e-17,
/// so the same as `f64::sin_cos` to rounding) at a fraction of the cost; otherwise
/// `f64::sin_cos`.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.abs() > 1.0 {
        return x.sin_cos();
    }
    let x2 = x * x;
    // sin x = x (1 - x²/3! + x⁴/5! - ...), cos x = 1 - x²/2! + x⁴/4! - ...
    let s = x
        * (1.0
            + x2 * (-1.0 / 6.0
                + x2 * (1.0 / 120.0
                    + x2 * (-1.0 / 5040.0
                        + x2 * (1.0 / 362_880.0
                            + x2 * (-1.0 / 39_916_800.0
                                + x2 * (1.0 / 6_227_020_800.0 + x2 * (-1.0 / 1_307_674_368_000.0 + x2 * (1.0 / 355_687_428_096_000.0)))))))));
    let c = 1.0
        + x2 * (-0.5
            + x2 * (1.0 / 24.0
                + x2 * (-1.0 / 720.0
                    + x2 * (1.0 / 40_320.0
                        + x2 * (-1.0 / 3_628_800.0
                            + x2 * (1.0 / 479_001_600.0
                                + x2 * (-1.0 / 87_178_291_200.0 + x2 * (1.0 / 20_922_789_888_000.0 + x2 * (-1.0 / 6_402_373_705_728_000.0)))))))));
    (s, c)
}

#[cfg(test)]
mod tests {
    #[test]
    fn matches_std() {
        for k in -2000..=2000 {
            let x = k as f64 * 0.0013;
            let (s, c) = super::sin_cos(x);
            assert!((s - x.sin()).abs() < 4e-16 && (c - x.cos()).abs() < 4e-16, "{x}");
        }
    }
}
