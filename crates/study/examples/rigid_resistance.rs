//! The discrete rigid sheet's resistance beside the wall against the continuum plate's:
//! the drag normal to the wall (R_yy) and along it (R_xx), for the plate at height d
//! (centre) and tilt T (degrees) from the wall plane.
//! `cargo run --release -p study --example rigid_resistance -- PANELS N KAPPA_LMIN...`

fn main() {
    let a: Vec<f64> = std::env::args().skip(1).filter_map(|x| x.parse().ok()).collect();
    let (panels, n) = (a[0] as usize, a[1] as usize);
    println!("| gap | tilt | continuum R_yy | continuum R_xx | kappa l_min | discrete R_yy (rel.) | discrete R_xx (rel.) |");
    println!("|---|---|---|---|---|---|---|");
    for tilt in [0.0f64, 30.0, 60.0] {
        for gap in [0.1, 0.3, 0.6, 1.0, 1.5] {
            let d = gap + tilt.to_radians().sin();
            let plate = continuum::Plate::beside_wall(d, tilt).unwrap();
            let c = continuum::resistance(&plate, continuum::Fluid::Wall, panels).unwrap().matrix;
            for &k in &a[2..] {
                let sheet = study::rigid_limit::RigidSheet::new(n, k).unwrap();
                let r = sheet.resistance(d, tilt).unwrap();
                println!(
                    "| {gap} | {tilt} | {:.3} | {:.3} | {k} | {:.3} ({:+.1} %) | {:.3} ({:+.1} %) |",
                    c[1][1],
                    c[0][0],
                    r[1][1],
                    100.0 * (r[1][1] / c[1][1] - 1.0),
                    r[0][0],
                    100.0 * (r[0][0] / c[0][0] - 1.0)
                );
            }
        }
    }
}
