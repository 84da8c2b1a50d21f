//! Scratch profiling of the fast kernel passes (not part of the API).
use sheet_core::kernels::fast::{far_range, near_vector, Flavour, Soa};
use sheet_core::mesh::Mesh;
use std::time::Instant;

fn main() {
    let n = 25;
    let mesh = Mesh::square(n).unwrap();
    let x: Vec<[f64; 3]> = mesh.rest.iter().map(|p| [p[0], 1.6 + 0.1 * p[0].sin(), p[1]]).collect();
    let f: Vec<[f64; 3]> = mesh.areas.iter().map(|a| [*a, 0.0, 0.0]).collect();
    let mut soa = Soa::default();
    soa.load(&x, &f);
    let nn = x.len();
    let kappa = 2.1842 * 12.0;
    let mut out = vec![[0.0; 3]; nn];
    for fl in [Flavour::Free, Flavour::Wall] {
        let t = Instant::now();
        for _ in 0..200 {
            far_range(fl, &soa, 0, nn, 1.0, &mut out);
        }
        println!("{fl:?} far 1 thread: {:.3} ms", t.elapsed().as_secs_f64() / 200.0 * 1e3);
        let rad = 1.1 * 6.5 / kappa;
        let (mut ti, mut sj) = (vec![], vec![]);
        for i in 0..nn {
            for j in 0..nn {
                let d = [x[i][0] - x[j][0], x[i][1] - x[j][1], x[i][2] - x[j][2]];
                if (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() < rad {
                    ti.push(i as u32);
                    sj.push(j as u32);
                }
            }
        }
        let mut du = vec![[0.0; 3]; ti.len()];
        let mut kind = vec![0u8; ti.len()];
        let t = Instant::now();
        for _ in 0..200 {
            near_vector(fl, kappa, 1.0, &soa, &ti, &sj, &mut du, &mut kind);
        }
        println!(
            "{fl:?} near 1 thread: {:.3} ms for {} pairs",
            t.elapsed().as_secs_f64() / 200.0 * 1e3,
            ti.len()
        );
    }
}
