//! Scratch profiling of the fast kernel passes (single-threaded) and of the whole engine
//! on 1 and 2 threads (not part of the API):
//! `cargo run --release -p sheet-core --example prof`. Each figure is the best of 15
//! batches of 40 evaluations, in ms per evaluation (this machine's timings are noisy).
use sheet_core::kernels::fast::{
    far_range, far_slab_free, far_slab_wall, far_slabs, near_image_rows, near_runs_free, near_share_len,
    Flavour, Run, Soa, BLOCK, BLOCK_SLOTS, RUN,
};
use sheet_core::kernels::{FastVelocity, Kernel};
use sheet_core::mesh::Mesh;
use std::time::Instant;

fn best(mut f: impl FnMut()) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..15 {
        let t = Instant::now();
        for _ in 0..40 {
            f();
        }
        best = best.min(t.elapsed().as_secs_f64() / 40.0 * 1e3);
    }
    best
}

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
    let rad = 1.1 * 6.5 / kappa;
    let mut offsets = vec![0u32; nn + 1];
    let mut cols = vec![];
    for i in 0..nn {
        for j in 0..nn {
            let d = [x[i][0] - x[j][0], x[i][1] - x[j][1], x[i][2] - x[j][2]];
            if (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() < rad {
                cols.push(j as u32);
            }
        }
        offsets[i + 1] = cols.len() as u32;
    }
    for fl in [Flavour::Free, Flavour::Wall] {
        let far = best(|| far_range(fl, &soa, 0, nn, 1.0, &mut out));
        println!("{fl:?}: one-sided far {far:.3} ms");
    }
    {
        // the image corrections of every near pair (as if the sheet lay on the wall)
        let near = best(|| near_image_rows(kappa, 1.0, &soa, &offsets, &cols, 0, nn, &mut out));
        println!("Wall: image rows {near:.3} ms for {} pairs", cols.len());
    }
    let mut upper = vec![];
    for i in 0..nn {
        for &j in &cols[offsets[i] as usize..offsets[i + 1] as usize] {
            if j as usize >= i {
                upper.push((j - i as u32, i as u32));
            }
        }
    }
    upper.sort_unstable();
    let mut runs = vec![];
    let mut q = 0;
    while q < upper.len() {
        let (k, i0) = upper[q];
        let mut len = 1;
        while q + len < upper.len() && len < RUN && upper[q + len] == (k, i0 + len as u32) {
            len += 1;
        }
        runs.push(Run { i0, k, len: len as u32 });
        q += len;
    }
    let mut buf = vec![0.0; 3 * near_share_len(nn)];
    let t = best(|| near_runs_free(kappa, 1.0, &soa, &runs, &mut buf));
    let pairs: u32 = runs.iter().map(|r| r.len).sum();
    println!("Free: near runs {t:.3} ms for {} runs, {pairs} pairs", runs.len());
    let nb = soa.blocks();
    for (fl, slabs) in [(Flavour::Free, 1), (Flavour::Free, 8), (Flavour::Wall, 1), (Flavour::Wall, 8)] {
        let plan = far_slabs(nb, slabs);
        let mut fwd: Vec<Vec<f64>> = plan.iter().map(|(a, b)| vec![0.0; (b - a) * BLOCK_SLOTS]).collect();
        let mut rev: Vec<Vec<f64>> = plan.iter().map(|_| vec![0.0; nb * BLOCK_SLOTS]).collect();
        let t = best(|| {
            for (p, &(a, b)) in plan.iter().enumerate() {
                match fl {
                    Flavour::Free => far_slab_free(&soa, a, b, &mut fwd[p], &mut rev[p]),
                    Flavour::Wall => far_slab_wall(&soa, a, b, &mut fwd[p], &mut rev[p]),
                }
            }
        });
        far_range(fl, &soa, 0, nn, 1.0, &mut out);
        let mut worst = 0.0f64;
        for i in 0..nn {
            let (blk, lane) = (i / BLOCK, i % BLOCK);
            let p = plan.iter().position(|&(a, b)| a <= blk && blk < b).unwrap();
            for d in 0..3 {
                let mut u = fwd[p][(blk - plan[p].0) * BLOCK_SLOTS + d * BLOCK + lane];
                for r in &rev {
                    u += r[blk * BLOCK_SLOTS + d * BLOCK + lane];
                }
                worst = worst.max((u - out[i][d]).abs());
            }
        }
        let scale = out.iter().flat_map(|v| v.iter()).fold(0.0f64, |m, x| m.max(x.abs()));
        println!(
            "{fl:?}: symmetric far {t:.3} ms with {} slabs, max diff {:.1e} rel",
            plan.len(),
            worst / scale
        );
    }
    for threads in [1, 2] {
        for kernel in [Kernel::Stokeslet { kappa, eta: 1.0 }, Kernel::Blakelet { kappa, eta: 1.0 }] {
            let mut engine = FastVelocity::new(kernel, nn, threads);
            let whole = best(|| engine.velocities(&x, &f, &mut out));
            println!("{kernel:?}, {threads} threads: whole evaluation {whole:.3} ms");
        }
    }
}
