//! The discrete rigid sheet's glide state beside a tilted wall, from the continuum plate's:
//! `cargo run --release -p study --example rigid_glide -- ALPHA D0 TILT0 N KAPPA_LMIN...`

fn main() {
    let a: Vec<f64> = std::env::args().skip(1).filter_map(|x| x.parse().ok()).collect();
    let (alpha, d0, t0, n) = (a[0], a[1], a[2], a[3] as usize);
    for &k in &a[4..] {
        let t = std::time::Instant::now();
        let sheet = study::rigid_limit::RigidSheet::new(n, k).unwrap();
        match sheet.glide(alpha, d0, t0) {
            Some(g) => println!(
                "| {n} | {k} | {:.4} | {:.4} | {:.2} | {:.4} | {:.4}, {:.4} | {} | {:.0} s |",
                g.d,
                g.gap,
                g.tilt_deg,
                g.u_along,
                g.eigenvalues[0].0,
                g.eigenvalues[1].0,
                g.stable,
                t.elapsed().as_secs_f64()
            ),
            None => println!(
                "| {n} | {k} | none near (d {d0}, tilt {t0}) | | | | | | {:.0} s |",
                t.elapsed().as_secs_f64()
            ),
        }
    }
}
