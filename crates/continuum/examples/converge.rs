//! Convergence of the plate's resistance in the panel count: broadside and edgewise drag
//! in free space (the broadside one against 16 pi C = 18.4368, C = 0.3667874 the unit
//! square's capacitance), and the broadside drag beside the wall at a few gaps.
//!
//! `cargo run --release -p continuum --example converge`

use continuum::{resistance, Fluid, Plate};

fn main() {
    let exact = 16.0 * std::f64::consts::PI * 0.366_787_4;
    println!("free space (broadside exact {exact:.5})");
    println!("| panels per side | broadside | rel. error | edgewise | seconds |");
    println!("|---|---|---|---|---|");
    let mut last = None;
    for n in [4, 8, 12, 16, 24, 32] {
        let t = std::time::Instant::now();
        let r = resistance(&Plate::free(), Fluid::Free, n).unwrap();
        let (b, e) = (r.matrix[1][1], r.matrix[0][0]);
        println!(
            "| {n} | {b:.5} | {:.2e} | {e:.5} | {:.2} |",
            (b - exact) / exact,
            t.elapsed().as_secs_f64()
        );
        if let Some((n0, b0)) = last {
            // Richardson with order 2 in 1/n
            let q = (n as f64 / n0 as f64).powi(2);
            let x = (q * b - b0) / (q - 1.0);
            println!(
                "|   extrapolated from {n0}, {n} (order 2) | {x:.5} | {:.2e} | | |",
                (x - exact) / exact
            );
        }
        last = Some((n, b));
    }
    println!("\nbeside the wall, parallel to it (tilt 0): broadside drag");
    println!("| gap | n = 8 | n = 16 | n = 24 |");
    println!("|---|---|---|---|");
    for gap in [0.1, 0.3, 1.0, 3.0, 20.0] {
        let p = Plate::beside_wall(gap, 0.0).unwrap();
        let v: Vec<String> = [8, 16, 24]
            .iter()
            .map(|&n| format!("{:.4}", resistance(&p, Fluid::Wall, n).unwrap().matrix[1][1]))
            .collect();
        println!("| {gap} | {} |", v.join(" | "));
    }
}
