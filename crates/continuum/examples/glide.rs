//! The rigid plate's glide states beside a tilted wall: `cargo run --release -p continuum
//! --example glide -- ALPHA [PANELS]`.

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let alpha: f64 = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(30.0);
    let n: usize = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(8);
    let heights = [0.15, 0.3, 0.5, 0.8, 1.2, 2.0];
    let tilts = [-40.0, -20.0, -10.0, -5.0, 0.0, 5.0, 10.0, 20.0, 40.0];
    let t = std::time::Instant::now();
    let g = continuum::glide::glides(alpha, n, &heights, &tilts).unwrap();
    println!("alpha = {alpha}, {n} x {n} panels, {:.1} s", t.elapsed().as_secs_f64());
    if g.is_empty() {
        println!("no glide state from the {} starts", heights.len() * tilts.len());
    }
    for s in g {
        println!("{s:?}");
    }
    // the plate far from the wall, perpendicular to gravity (tilt alpha - 90), against
    // free space's broadside speed 4 / R_broadside
    let far = continuum::glide::settling(30.0, alpha - 90.0, alpha, n).unwrap();
    let r = continuum::resistance(&continuum::Plate::free(), continuum::Fluid::Free, n).unwrap();
    let speed = (far.u[0] * far.u[0] + far.u[1] * far.u[1] + far.u[2] * far.u[2]).sqrt();
    println!("far (d = 30): {far:?}, speed {speed:.5}; free broadside speed {:.5}", 4.0 / r.matrix[1][1]);
}
