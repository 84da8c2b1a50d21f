//! The fast velocity engine of a scene: the far and near passes of `fast`, a neighbour list
//! of near pairs, and the persistent worker threads. Results are bit-identical whatever the
//! thread count (each target is computed whole by one thread, in a fixed order) and
//! whenever the neighbour list was built (pairs beyond the cutoff contribute nothing).

use std::sync::Mutex;

use super::fast::{far_range, near_scalar, near_vector, Flavour, Soa, CUTOFF, LANES, PAIR_SCALAR, PAIR_ZERO};
use super::pool::{Job, Pool};
use super::Kernel;
use crate::vec3::{add_to, dot, scale, sub, V3};

/// The neighbour list holds pairs within (1 + SKIN) times the cutoff distance.
const SKIN: f64 = 0.1;

struct Shared {
    flavour: Flavour,
    kappa: f64,
    eta: f64,
    soa: Soa,
    /// CSR near list: pairs offsets[i]..offsets[i+1] have target i; rows/cols per pair.
    offsets: Vec<u32>,
    rows: Vec<u32>,
    cols: Vec<u32>,
    ranges: Vec<(usize, usize)>,
    outs: Vec<Mutex<Vec<V3>>>,
}

#[derive(Default)]
struct Scratch {
    du: Vec<V3>,
    kind: Vec<u8>,
}

impl Shared {
    fn compute(&self, a: usize, b: usize, scratch: &mut Scratch, out: &mut Vec<V3>) {
        out.clear();
        out.resize(b - a, [0.0; 3]);
        if a == b {
            return;
        }
        let k = 1.0 / (8.0 * std::f64::consts::PI * self.eta);
        far_range(self.flavour, &self.soa, a, b, k, out);
        let (p0, p1) = (self.offsets[a] as usize, self.offsets[b] as usize);
        // near_vector overwrites every entry it is given: grow, never clear
        if scratch.du.len() < p1 - p0 {
            scratch.du.resize(p1 - p0, [0.0; 3]);
            scratch.kind.resize(p1 - p0, PAIR_ZERO);
        }
        near_vector(
            self.flavour,
            self.kappa,
            self.eta,
            &self.soa,
            &self.rows[p0..p1],
            &self.cols[p0..p1],
            &mut scratch.du[..p1 - p0],
            &mut scratch.kind[..p1 - p0],
        );
        for p in 0..p1 - p0 {
            if scratch.kind[p] == PAIR_SCALAR {
                let (i, j) = (self.rows[p0 + p] as usize, self.cols[p0 + p] as usize);
                scratch.du[p] = near_scalar(self.flavour, self.kappa, self.eta, &self.soa, i, j);
            }
        }
        // Pairs beyond the cutoff hold +0.0, and adding +0.0 to a sum that starts at +0.0
        // is exact (such a sum is never -0.0), so they need no test here.
        for i in a..b {
            let mut acc = [0.0; 3];
            for d in &scratch.du[self.offsets[i] as usize - p0..self.offsets[i + 1] as usize - p0] {
                add_to(&mut acc, *d);
            }
            add_to(&mut out[i - a], acc);
        }
    }
}

impl Job for Shared {
    type Scratch = Scratch;
    fn run(&self, w: usize, scratch: &mut Scratch) {
        let (a, b) = self.ranges[w];
        let mut out = self.outs[w].lock().unwrap_or_else(|e| e.into_inner());
        self.compute(a, b, scratch, &mut out);
    }
}

enum Exec {
    Inline(Box<Shared>),
    Threads(Pool<Shared>),
}

/// Fast velocities of a fixed set of nodes on themselves (sources = targets).
pub struct FastVelocity {
    exec: Exec,
    scratch: Scratch,
    inline_out: Vec<V3>,
    reference: Vec<V3>,
    radius: f64,
    rebuilds: u64,
    flavour: Flavour,
}

impl FastVelocity {
    /// Engine for `nodes` nodes with `threads` threads (the caller counts as one).
    pub fn new(kernel: Kernel, nodes: usize, threads: usize) -> FastVelocity {
        let (flavour, kappa, eta) = match kernel {
            Kernel::Stokeslet { kappa, eta } => (Flavour::Free, kappa, eta),
            Kernel::Blakelet { kappa, eta } => (Flavour::Wall, kappa, eta),
        };
        let threads = threads.clamp(1, nodes.div_ceil(LANES).max(1));
        let blocks = nodes.div_ceil(LANES);
        let ranges: Vec<(usize, usize)> = (0..threads)
            .map(|t| {
                let (b0, b1) = (blocks * t / threads, blocks * (t + 1) / threads);
                ((b0 * LANES).min(nodes), (b1 * LANES).min(nodes))
            })
            .collect();
        let shared = Shared {
            flavour,
            kappa,
            eta,
            soa: Soa::default(),
            offsets: vec![0; nodes + 1],
            rows: Vec::new(),
            cols: Vec::new(),
            outs: ranges.iter().map(|_| Mutex::new(Vec::new())).collect(),
            ranges,
        };
        let exec = if threads == 1 {
            Exec::Inline(Box::new(shared))
        } else {
            Exec::Threads(Pool::new(shared, threads - 1))
        };
        FastVelocity {
            exec,
            scratch: Scratch::default(),
            inline_out: Vec::new(),
            reference: Vec::new(),
            radius: (1.0 + SKIN) * CUTOFF / kappa,
            rebuilds: 0,
            flavour,
        }
    }

    /// How often the near list was rebuilt.
    pub fn rebuilds(&self) -> u64 {
        self.rebuilds
    }

    fn needs_rebuild(&self, flavour: Flavour, x: &[V3]) -> bool {
        if self.reference.len() != x.len() {
            return true;
        }
        // pair distances (and, beside the wall, image distances) cannot have fallen below
        // the cutoff while every node moved less than half the skin (relative to the mean
        // motion in free space, where a common translation changes no distance)
        let mut mean = [0.0; 3];
        if flavour == Flavour::Free {
            for (p, q) in x.iter().zip(&self.reference) {
                add_to(&mut mean, sub(*p, *q));
            }
            mean = scale(1.0 / x.len() as f64, mean);
        }
        let half_skin = 0.5 * (self.radius - self.radius / (1.0 + SKIN));
        x.iter().zip(&self.reference).any(|(p, q)| {
            let u = sub(sub(*p, *q), mean);
            !(dot(u, u) <= half_skin * half_skin)
        })
    }

    fn rebuild(sh: &mut Shared, x: &[V3], radius: f64) {
        let r2max = radius * radius;
        sh.rows.clear();
        sh.cols.clear();
        sh.offsets.clear();
        sh.offsets.push(0);
        for (i, p) in x.iter().enumerate() {
            for (j, q) in x.iter().enumerate() {
                let d = sub(*p, *q);
                let near = dot(d, d) < r2max
                    || (sh.flavour == Flavour::Wall && {
                        let by = p[1] + q[1];
                        d[0] * d[0] + by * by + d[2] * d[2] < r2max
                    });
                if near {
                    sh.rows.push(i as u32);
                    sh.cols.push(j as u32);
                }
            }
            sh.offsets.push(sh.rows.len() as u32);
        }
    }

    /// Velocities `out` of the nodes `x` under nodal forces `f`.
    pub fn velocities(&mut self, x: &[V3], f: &[V3], out: &mut [V3]) {
        let rebuild = self.needs_rebuild(self.flavour, x);
        let radius = self.radius;
        let load = |sh: &mut Shared| {
            sh.soa.load(x, f);
            if rebuild {
                Self::rebuild(sh, x, radius);
            }
        };
        match &mut self.exec {
            Exec::Inline(sh) => {
                load(sh);
                sh.compute(0, x.len(), &mut self.scratch, &mut self.inline_out);
                out.copy_from_slice(&self.inline_out);
            }
            Exec::Threads(pool) => {
                load(&mut pool.job_mut());
                pool.run(&mut self.scratch);
                let sh = pool.job();
                for (w, &(a, b)) in sh.ranges.iter().enumerate() {
                    let o = sh.outs[w].lock().unwrap_or_else(|e| e.into_inner());
                    out[a..b].copy_from_slice(&o);
                }
            }
        }
        if rebuild {
            self.reference.clear();
            self.reference.extend_from_slice(x);
            self.rebuilds += 1;
        }
    }
}
