//! The artefacts of classifier version 2 (issue 24 section 4), each on the stored series of
//! a real run (campaigns/classifier-artefacts.toml: n = 13, rosw at tol 1e-5, t = 300; the
//! samples as the store holds them). Version 2 gave the first three a wrong label (an
//! escape of a sheet lying on the wall, an escape while the shape oscillates beside a
//! tilted wall, trapped from the spread of a tiny B) and the fourth no label at all.
//! Checked against version 2's code (commit 2fd9cdc) on the same fixtures: it labels the
//! E_G = 1, d0 = 3 run and the E_G = 40 run at t = 300 trapped, and the E_G = 40 run at
//! t = 600 undetermined.

use classify::{classify_wall, metric, Phase, RunInfo, Series};

/// Reads a fixture: `t,d,min_wall_gap,b,v_sed,drift,n_x,n_y,n_z` per sample.
fn series(csv: &str) -> Series {
    let mut s = Series::default();
    for line in csv.lines().filter(|l| !l.starts_with('#') && !l.starts_with('t')) {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().expect("a number")).collect();
        s.t.push(v[0]);
        s.d.push(v[1]);
        s.min_wall_gap.push(v[2]);
        s.b.push(v[3]);
        s.v_sed.push(v[4]);
        s.drift.push(v[5]);
        s.normal.push([v[6], v[7], v[8]]);
    }
    s
}

/// The run's info: d_lim 0.1, n = 13 (l_min 1/6), kappa l_min 2.1842.
fn info(alpha: f64) -> RunInfo {
    let l_min = 2.0 / 12.0;
    RunInfo {
        d_lim: Some(0.1),
        alpha_deg: Some(alpha),
        numerical: None,
        l_min: Some(l_min),
        blob: Some(l_min / 2.1842),
    }
}

#[test]
fn a_sheet_lying_on_the_wall_deposits_and_is_under_resolved_not_escaping() {
    // E_G = 100, alpha = 30, d0 = 1.5: the gap 0.083 within d_lim, d about 0.13
    let l = classify_wall(&series(include_str!("fixtures/wall-n13-eg100-a30-d1.5.csv")), &info(30.0));
    assert_eq!(l.label, Phase::Depositing, "{l:?}");
    assert!((l.metrics[metric::GAP_MIN] - 0.083).abs() < 1e-3, "{:?}", l.metrics);
    // half a node spacing: below what the discrete model resolves
    assert!((l.metrics[metric::GAP_MIN_LMIN] - 0.498).abs() < 1e-3, "{:?}", l.metrics);
    assert!(classify::under_resolved(Some(l.metrics[metric::GAP_MIN_LMIN])).unwrap());
    assert!(l.reason.contains("under-resolved"), "{}", l.reason);
}

#[test]
fn an_oscillating_shape_beside_a_tilted_wall_is_no_escape() {
    // E_G = 100, alpha = 15: B oscillates by 3.8 %, d near 0.73
    let l = classify_wall(&series(include_str!("fixtures/wall-n13-eg100-a15-d1.5.csv")), &info(15.0));
    assert_ne!(l.label, Phase::Escaping, "{l:?}");
    assert!(!l.metrics.contains_key(metric::K), "no dipole law beside a tilted wall: {:?}", l.metrics);
}

#[test]
fn the_spread_of_a_tiny_b_is_no_oscillating_shape() {
    // E_G = 1, alpha = 30, d0 = 3: B = 0.004 with a relative spread of 2.6 % (std 1.1e-4),
    // d still falling by 2.5 % over the window
    let l = classify_wall(&series(include_str!("fixtures/wall-n13-eg1-a30-d3.csv")), &info(30.0));
    assert_ne!(l.label, Phase::Trapped, "{l:?}");
    assert!(l.metrics[metric::B_STD] < classify::threshold::TRAP_B_STD_MIN, "{:?}", l.metrics);
    assert!(l.metrics[metric::B_MEAN] < 0.005, "{:?}", l.metrics);
}

#[test]
fn a_distance_still_falling_is_still_approaching_not_trapped() {
    // E_G = 40, alpha = 30 to t = 300: d falls by 3.5 % over the window while B oscillates
    let l = classify_wall(&series(include_str!("fixtures/wall-n13-eg40-a30-d1.5.csv")), &info(30.0));
    assert_eq!(l.label, Phase::Undetermined, "{l:?}");
    assert!(l.reason.starts_with("APPROACH"), "{}", l.reason);
    // the limit it approaches, within 1.5 % of the steady slide of the same run at t = 600
    // (0.4751, below)
    assert!((l.metrics[metric::D_LIMIT] - 0.469).abs() < 2e-3, "{:?}", l.metrics);
    assert!((l.metrics[metric::RELAX_TIME] - 41.0).abs() < 1.0, "{:?}", l.metrics);
}

#[test]
fn a_clean_slide_off_the_repulsion_but_within_two_d_lim_is_sliding() {
    // the same run to t = 600: d = 0.4751, changing by 3e-4 over the window, B steady
    // (relative std 0.04 %), the gap 0.199: version 2 wanted the gap above 2 d_lim = 0.2
    // and left it undetermined
    let l = classify_wall(&series(include_str!("fixtures/wall-n13-eg40-a30-d1.5-t600.csv")), &info(30.0));
    assert_eq!(l.label, Phase::Sliding, "{l:?}");
    assert!((l.metrics[metric::D_S] - 0.4751).abs() < 1e-4, "{:?}", l.metrics);
    assert!((l.metrics[metric::GAP_MIN] - 0.199).abs() < 2e-3, "{:?}", l.metrics);
}

// The three escape artefacts as version 2 gave them, on the series of the runs that showed
// them: campaigns/paper-claims.toml (n = 13, rkc, t = 400) and its `wall.phi_w = 4e-5`
// variant. Version 2's code (commit 2fd9cdc, built on its own) labels all three ESCAPING:
// "d grew by 0.045 over the window, k = 0.0002" (alpha = 15, B oscillating by 5 %), "d grew
// by 0.022, k = 0.0000" (k = 4.2e-6, the sheet on the wall at gap 0.083), "d grew by 0.030,
// k = 0.0000" (k = 9.4e-6, phi_w = 4e-5). Version 3 gives none of them an escape.

#[test]
fn failing_before_an_oscillating_sheet_beside_a_15_degree_wall_does_not_escape() {
    let l = classify_wall(&series(include_str!("fixtures/wall-n13-rkc-eg100-a15-d1.5.csv")), &info(15.0));
    assert_ne!(l.label, Phase::Escaping, "{l:?}");
    assert!(!l.metrics.contains_key(metric::K), "no dipole law beside a tilted wall: {:?}", l.metrics);
}

#[test]
fn failing_before_a_sheet_on_the_wall_whose_tiny_d_rises_does_not_escape() {
    let l = classify_wall(&series(include_str!("fixtures/wall-n13-rkc-eg100-a30-d1.5.csv")), &info(30.0));
    assert_ne!(l.label, Phase::Escaping, "{l:?}");
    assert!(!l.metrics.contains_key(metric::K), "{:?}", l.metrics);
    // it lies within d_lim of the wall, half a node spacing: under-resolved
    assert!(l.metrics[metric::GAP_MIN] < 0.1, "{:?}", l.metrics);
    assert!(classify::under_resolved(Some(l.metrics[metric::GAP_MIN_LMIN])).unwrap());
}

#[test]
fn failing_before_an_escape_rate_of_1e_5_is_no_escape() {
    let l =
        classify_wall(&series(include_str!("fixtures/wall-n13-rkc-eg100-a30-d3-phiw4e-5.csv")), &info(30.0));
    assert_ne!(l.label, Phase::Escaping, "{l:?}");
    assert!(!l.metrics.contains_key(metric::K), "{:?}", l.metrics);
}

/// The run's info with the fluid's quadrature refined r times (`sheet.quadrature`): the
/// points the fluid sees l_min / r apart, its blobs r times smaller.
fn refined(alpha: f64, r: f64) -> RunInfo {
    let l_min = 2.0 / 12.0 / r;
    RunInfo { l_min: Some(l_min), blob: Some(l_min / 2.1842), ..info(alpha) }
}

#[test]
fn a_sheet_on_a_fluid_film_above_the_repulsion_is_no_deposit() {
    // campaigns/near-wall-quadrature.toml (quadrature 4, E_G = 28, t = 400) and -8.toml
    // (quadrature 8, E_G = 8, t = 800) at 45 degrees: flat (|n_y| 0.986 and 0.995), d
    // steady to 2 % and the gap ending at 0.122 and 0.138, inside version 4's 1.5 d_lim
    // band, which called both deposits; but above d_lim = 0.1, the repulsion's range (the
    // store's repulsion energy is zero over both windows): the fluid carries them, and d
    // still falls, by 2.2 and 2.9 % over the window, toward a film the runs have not reached
    for (csv, r, gap, limit) in [
        (include_str!("fixtures/wall-n13-q4-eg28-a45-d1.5.csv"), 4.0, 0.1224, 0.271),
        (include_str!("fixtures/wall-n13-q8-eg8-a45-d1.5.csv"), 8.0, 0.1383, 0.255),
    ] {
        let l = classify_wall(&series(csv), &refined(45.0, r));
        let m = &l.metrics;
        // what version 4 weighed: within 1.5 d_lim, flat to 15 degrees, d changing < 0.02
        assert!(m[metric::GAP_END] < 0.15 && m[metric::NORMAL_Y] > 15f64.to_radians().cos(), "{m:?}");
        assert!(m[metric::D_CHANGE].abs() < 0.02, "{m:?}");
        assert!((m[metric::GAP_MIN] - gap).abs() < 1e-4, "{m:?}");
        assert_eq!(l.label, Phase::Undetermined, "{l:?}");
        assert!(l.reason.starts_with("APPROACH"), "{}", l.reason);
        assert!((m[metric::D_LIMIT] - limit).abs() < 0.01, "{m:?}");
        // resolved in the points the fluid sees (more than 2 of their spacings)
        assert!(!classify::under_resolved(Some(m[metric::GAP_MIN_LMIN])).unwrap(), "{m:?}");
    }
}
