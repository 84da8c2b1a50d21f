//! Branch-free scalar building blocks written so that the compiler can vectorise loops of
//! them lane by lane: exp on (-700, 0] and erfcx = exp(s^2) erfc(s) on [1, 6.5], both to
//! about 2 ulp (libm's are neither branch-free nor vectorisable). Every lane performs the
//! same IEEE operations, so a vectorised loop gives the same bits as a scalar one.

/// 1.5 * 2^52: adding it rounds a double of modest size to an integer.
const MAGIC: f64 = 6_755_399_441_055_744.0;
const LOG2E: f64 = std::f64::consts::LOG2_E;
/// ln 2 split so that k * LN2_HI is exact for |k| < 2^20 (fdlibm's split).
const LN2_HI: f64 = 6.931_471_803_691_238_164_9e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_700_02e-10;

/// exp(y) for y in [-700, 0] (callers clamp): range reduction y = k ln2 + r with
/// |r| <= ln2/2, a degree-13 Taylor polynomial for exp(r) (truncation < 5e-18), and 2^k
/// built from its bits.
#[inline(always)]
pub fn exp_neg(y: f64) -> f64 {
    let kb = y * LOG2E + MAGIC;
    let kf = kb - MAGIC;
    let k = (kb.to_bits() as i64).wrapping_sub(MAGIC.to_bits() as i64);
    let r = (y - kf * LN2_HI) - kf * LN2_LO;
    let mut p = 1.0 / 6_227_020_800.0; // 1/13!
    p = p * r + 1.0 / 479_001_600.0;
    p = p * r + 1.0 / 39_916_800.0;
    p = p * r + 1.0 / 3_628_800.0;
    p = p * r + 1.0 / 362_880.0;
    p = p * r + 1.0 / 40_320.0;
    p = p * r + 1.0 / 5_040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    let scale = f64::from_bits((k.wrapping_add(1023) as u64) << 52);
    p * scale
}

/// 1/sqrt(x) for x > 0 (garbage for x <= 0: callers mask), from the classic bit-level
/// initial guess (relative error < 3.5e-2) and four Newton steps (error 3.5e-2 -> 1.8e-3
/// -> 4.9e-6 -> 3.6e-11 -> rounding), with additions and multiplications only, so every
/// instruction set gives the same bits; IEEE sqrt and division throttle a vector loop to
/// a quarter of its multiply rate.
#[inline(always)]
pub fn rsqrt(x: f64) -> f64 {
    let i = 0x5fe6_eb50_c7b5_37a9u64.wrapping_sub(x.to_bits() >> 1);
    let mut y = f64::from_bits(i);
    let hx = 0.5 * x;
    y = y * (1.5 - hx * y * y);
    y = y * (1.5 - hx * y * y);
    y = y * (1.5 - hx * y * y);
    // last step in correction form, which rounds better
    let h = 0.5 - hx * y * y;
    y + y * h
}

/// Chebyshev coefficients of erfcx(s)/t, t = 2/(2+s), on s in [1, 6.5] (t in
/// [4/17, 2/3] mapped onto [-1, 1]); from `scripts/fit_erfcx.py 17` (mpmath, 40 digits):
/// worst relative error of the evaluation 4.3e-16 on a 4001-point grid.
const ERFCX_COEF: [f64; 17] = [
    0.9815315839112004,
    0.13792899557867813,
    0.012296163565590374,
    0.0004251936074261582,
    -3.743834634574547e-05,
    -3.5830010470923773e-06,
    2.1620695347668107e-07,
    2.7145178904973243e-08,
    -2.3224803887205417e-09,
    -1.8676392903563545e-10,
    3.0810702573377276e-11,
    4.627349938748872e-13,
    -3.7552407435674603e-13,
    1.9814199250295806e-14,
    3.165426151115316e-15,
    -5.166176855555798e-16,
    4.53748759853531e-18,
];
const T_LO: f64 = 0.23529411764705882;
const T_HI: f64 = 0.6666666666666666;

/// erfcx(s) = exp(s^2) erfc(s) for s in [1, 6.5] (garbage outside: callers mask).
#[inline(always)]
pub fn erfcx(s: f64) -> f64 {
    let t = 2.0 / (2.0 + s);
    let x = (2.0 * t - (T_LO + T_HI)) / (T_HI - T_LO);
    let x2 = 2.0 * x;
    let mut b1 = 0.0;
    let mut b2 = 0.0;
    for c in ERFCX_COEF[1..].iter().rev() {
        let b0 = x2 * b1 - b2 + c;
        b2 = b1;
        b1 = b0;
    }
    t * (x * b1 - b2 + ERFCX_COEF[0] / 2.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rsqrt_is_accurate_over_the_whole_range() {
        let mut worst = 0.0f64;
        let mut x = 1e-300;
        while x < 1e300 {
            for m in [1.0, 1.37, 2.0, 3.99, 7.3] {
                let v = x * m;
                let want = 1.0 / v.sqrt();
                worst = worst.max(((rsqrt(v) - want) / want).abs());
            }
            x *= 10.0;
        }
        assert!(worst < 3e-16, "worst relative error {worst:e}");
    }

    #[test]
    fn exp_matches_libm() {
        let mut worst = 0.0f64;
        for k in 0..=100_000 {
            let y = -45.0 * k as f64 / 100_000.0;
            let (a, b) = (exp_neg(y), y.exp());
            worst = worst.max(((a - b) / b).abs());
        }
        assert!(worst < 4e-16, "worst relative error {worst:e}");
        assert_eq!(exp_neg(0.0), 1.0);
        assert!(exp_neg(-700.0) > 0.0 && exp_neg(-700.0) < 1e-303);
    }

    #[test]
    fn erfcx_matches_high_precision_values() {
        // mpmath, 40 digits, rounded to double
        for (s, want) in [
            (1.0, 0.427583576155807),
            (1.5, 0.3215854164543175),
            (2.25, 0.23108725873039188),
            (3.0, 0.17900115118138996),
            (4.125, 0.13306497124120825),
            (5.5, 0.10096221839949909),
            (6.5, 0.08580567010489461),
        ] {
            let got = erfcx(s);
            assert!(((got - want) / want).abs() < 6e-16, "erfcx({s}) = {got:e}, want {want:e}");
        }
    }

    #[test]
    fn erfcx_matches_libm_erfc_everywhere() {
        // libm's erfc(s) exp(s^2) is itself off by up to ~s^2 ulp (the rounding of s^2)
        let mut worst = 0.0f64;
        for k in 0..=20_000 {
            let s = 1.0 + 5.5 * k as f64 / 20_000.0;
            let want = libm::erfc(s) * (s * s).exp();
            worst = worst.max(((erfcx(s) - want) / want).abs() / (s * s));
        }
        assert!(worst < 1e-15, "worst relative error per s^2 {worst:e}");
    }
}
