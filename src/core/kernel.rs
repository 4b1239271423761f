//! Gaussian kernel weights with a fast, branch-free exp (relative error below 1e-5).

const LOG2E: f32 = std::f32::consts::LOG2_E;

/// e^x for x ≤ 0 (inputs below -87 give about 0): 2^round(x·log2 e) by exponent bits times
/// a degree-5 polynomial of 2^f on f ∈ [-0.5, 0.5].
#[inline(always)]
pub fn exp_neg(x: f32) -> f32 {
    let t = x.max(-87.0) * LOG2E;
    // Adding 1.5·2^23 rounds to the nearest integer without a libm call, so loops vectorise.
    const MAGIC: f32 = 12_582_912.0;
    let shifted = t + MAGIC;
    let k = shifted - MAGIC;
    let f = t - k;
    let p = 1.0
        + f * (std::f32::consts::LN_2
            + f * (0.240_226_5 + f * (0.055_504_11 + f * (0.009_618_129 + f * 0.001_333_355))));
    // The low bits of `shifted` hold k + 2^22: integer arithmetic on them vectorises, where
    // `k as i32` (a saturating cast) did not.
    let biased = shifted
        .to_bits()
        .wrapping_sub(MAGIC.to_bits())
        .wrapping_add(127);
    p * f32::from_bits(biased << 23)
}

#[cfg(test)]
mod tests {
    #[test]
    fn exp_neg_matches_std_exp() {
        let mut worst = 0f32;
        for i in 0..=200_000 {
            let x = -(i as f32) * 4e-4;
            let rel = (super::exp_neg(x) - x.exp()).abs() / x.exp();
            worst = worst.max(rel);
        }
        assert!(worst < 1e-5, "{worst}");
        assert!(super::exp_neg(-1000.0) < 1e-37);
        assert_eq!(super::exp_neg(0.0), 1.0);
    }
}
