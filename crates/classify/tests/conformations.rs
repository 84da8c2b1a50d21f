//! The free-space conformations of classifier version 4 (issue 24 section 4) on the final
//! shapes of real runs (campaigns/free-space-terminal.toml: n = 25, broadside start, rkc,
//! t = 400; the positions as the store holds them). Version 3, which judged the heights
//! alone, called all three convex tacos, as it did every E_G from 8 to 198.

use classify::{conformation, FinalShape, Phase};

/// A fixture's final positions, with the rest coordinates of settle's n = 25 mesh.
fn shape(csv: &str) -> (Vec<[f64; 2]>, Vec<[f64; 3]>) {
    let x: Vec<[f64; 3]> = csv
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with('x'))
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|s| s.parse().expect("a number")).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    let rest = (0..x.len()).map(|k| [-1.0 + (k % 25) as f64 / 12.0, -1.0 + (k / 25) as f64 / 12.0]).collect();
    (rest, x)
}

fn judge(csv: &str, b: f64) -> (Phase, std::collections::BTreeMap<String, f64>) {
    let (rest, x) = shape(csv);
    assert_eq!(x.len(), 625);
    conformation(&rest, &FinalShape { positions: &x, gravity: [1.0, 0.0, 0.0] }, b)
}

#[test]
fn an_open_u_is_a_convex_taco() {
    let (p, m) = judge(include_str!("fixtures/free-n25-eg13-t400-final.csv"), 4.5008);
    assert_eq!(p, Phase::ConvexTaco, "{m:?}");
    assert!(m["tip_ratio"] > 0.99 && m["ruling_dev"] < 0.005, "{m:?}");
}

#[test]
fn wings_curled_in_are_a_concave_taco() {
    let (p, m) = judge(include_str!("fixtures/free-n25-eg40-t400-final.csv"), 8.7421);
    assert_eq!(p, Phase::ConcaveTaco, "{m:?}");
    // the wing tips of the middle cross-section a third of its widest extent apart
    assert!((0.3..0.4).contains(&m["tip_ratio"]) && m["ruling_dev"] < 0.005, "{m:?}");
}

#[test]
fn a_sheet_folded_twice_is_complex() {
    let (p, m) = judge(include_str!("fixtures/free-n25-eg150-t400-final.csv"), 81.0783);
    assert_eq!(p, Phase::Complex, "{m:?}");
    // the quadratic fit of the heights alone sees a taco (what version 3 said)
    assert!(m["fit_residual"] < 0.2 && m["k2"].abs() < 0.5 * m["k1"].abs(), "{m:?}");
    assert!(m["ruling_dev"] > 0.04, "{m:?}");
}

/// The same shape 5000 further down and moved sideways: the same label and metrics (the
/// heights are taken about their mean, each strip about its own).
#[test]
fn a_shape_that_has_fallen_far_is_judged_the_same() {
    let (rest, x) = shape(include_str!("fixtures/free-n25-eg40-t400-final.csv"));
    let far: Vec<[f64; 3]> = x.iter().map(|p| [p[0] + 5000.0, p[1] - 300.0, p[2] + 70.0]).collect();
    let g = [1.0, 0.0, 0.0];
    let (p, m) = conformation(&rest, &FinalShape { positions: &x, gravity: g }, 8.7421);
    let (q, n) = conformation(&rest, &FinalShape { positions: &far, gravity: g }, 8.7421);
    assert_eq!(p, q);
    for k in ["tip_ratio", "ruling_dev", "k1", "k2", "fit_residual"] {
        assert!((m[k] - n[k]).abs() < 1e-6 * m[k].abs().max(1e-3), "{k}: {} against {}", m[k], n[k]);
    }
}
