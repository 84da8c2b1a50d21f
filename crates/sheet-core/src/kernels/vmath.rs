//! Branch-free scalar building blocks written so that the compiler can vectorise loops of
//! them lane by lane: exp on (-700, 0] and erfcx = exp(s^2) erfc(s) on [1, 6.5], both to
//! about 2 ulp (libm's are neither branch-free nor vectorisable). Every lane performs the
//! same IEEE operations, so a vectorised loop gives the same bits as a scalar one.

/// 1.5 * 2^52: adding it rounds a double of modest size to an integer.
const MAGIC: f64 = 6_755_399_441_055_744.0;
const LOG2E: f64 = std::f64::consts::LOG2_E;
/// ln 2 split so that k * LN2_HI is exact for |k| < 2^20 (fdlibm's split).
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);

/// exp(y) for y in [-700, 0] (callers clamp): range reduction y = k ln2 + r with
/// |r| <= ln2/2, a degree-13 Taylor polynomial for exp(r) (truncation < 5e-18), and 2^k
/// built from its bits.
#[inline(always)]
pub fn exp_neg(y: f64) -> f64 {
    let kb = y * LOG2E + MAGIC;
    let kf = kb - MAGIC;
    let k = (kb.to_bits() as i64).wrapping_sub(MAGIC.to_bits() as i64);
    let r = (-kf).mul_add(LN2_LO, (-kf).mul_add(LN2_HI, y));
    const TAYLOR: [f64; 14] = [
        1.0,
        1.0,
        0.5,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5_040.0,
        1.0 / 40_320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
        1.0 / 6_227_020_800.0,
    ];
    let mut p = TAYLOR[13];
    for c in TAYLOR[..13].iter().rev() {
        p = p.mul_add(r, *c);
    }
    let scale = f64::from_bits((k.wrapping_add(1023) as u64) << 52);
    p * scale
}

/// 1/sqrt(x) for x in [1e-300, 1e300] (garbage for x <= 0: callers mask): the classic
/// bit-level guess (relative error < 3.5e-2) and two fourth-order steps
/// y <- y (1 + e/2 + 3e^2/8 + 5e^3/16), e = 1 - x y^2 (-> 6.6e-6 -> rounding; 14
/// operations against 15 for four Newton steps), each in correction form. Written with
/// fused multiply-adds: an FMA is correctly rounded by definition, so a machine without
/// the instruction (which then takes libm's software fma) still gets the same bits; IEEE
/// sqrt and division would throttle a vector loop to a quarter of its multiply rate.
#[inline(always)]
pub fn rsqrt(x: f64) -> f64 {
    const C2: f64 = 3.0 / 8.0;
    const C3: f64 = 5.0 / 16.0;
    let mut y = f64::from_bits(0x5fe6_eb50_c7b5_37a9u64.wrapping_sub(x.to_bits() >> 1));
    for _ in 0..2 {
        let e = (-(x * y)).mul_add(y, 1.0);
        let p = C3.mul_add(e, C2).mul_add(e, 0.5);
        y = y.mul_add(e * p, y);
    }
    y
}

/// erfcx(s)/t as a degree-15 polynomial in x, where t = 2/(2+s) on s in [1, 6.5] is mapped
/// onto x in [-1, 1]; from `scripts/fit_erfcx.py 15` (mpmath, 50 digits, interpolation at
/// the Chebyshev points): worst relative error 4.3e-16 on a 4001-point grid. Constant first.
const ERFCX_POLY: [f64; 16] = [
    0.47843197148304084,
    0.13663530804921184,
    0.024895801514364876,
    0.0017739770866328532,
    -0.0003102689460808777,
    -6.044946803306821e-05,
    7.549061143428764e-06,
    1.8459576352471087e-06,
    -3.393959185439068e-07,
    -4.874807048064136e-08,
    1.8207123311247165e-08,
    1.6183571005879985e-10,
    -8.598541304787452e-10,
    1.1331774234666924e-10,
    2.5937371039113798e-11,
    -8.57565525662926e-12,
];
const T_LO: f64 = 0.23529411764705882;
const T_HI: f64 = 0.6666666666666666;

/// erfcx(s) = exp(s^2) erfc(s) for s in [1, 6.5] (garbage outside: callers mask).
#[inline(always)]
pub fn erfcx(s: f64) -> f64 {
    const SCALE: f64 = 1.0 / (T_HI - T_LO);
    let t = 2.0 / (2.0 + s);
    let x = (2.0 * t - (T_LO + T_HI)) * SCALE;
    let mut p = ERFCX_POLY[15];
    for c in ERFCX_POLY[..15].iter().rev() {
        p = p.mul_add(x, *c);
    }
    t * p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rsqrt_is_accurate_over_the_whole_range() {
        let mut worst = 0.0f64;
        let mut x: f64 = 1e-300;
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
