//! The fast velocity engine of a scene: the far and near passes of `fast`, neighbour lists
//! of near pairs (and, beside the wall, of pairs whose image lies near), and the persistent
//! worker threads. Phase one computes the fixed shares of the symmetric far pass and of the
//! symmetric near pass of the direct terms; phase two adds each target's shares in a fixed
//! order and, beside the wall, the image corrections of its near images. Workers claim
//! tasks from a counter; who computes a task never changes its result, so results are
//! bit-identical whatever the thread count, and whenever the neighbour lists were built
//! (pairs beyond the cutoff contribute +0.0).

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, RwLock};

use super::fast::{
    far_slab_free, far_slab_listed_free, far_slab_listed_wall, far_slab_wall, far_slabs, near_image_rows,
    near_runs_free, near_share_len, slabs_by_work, BlockPairs, Flavour, Run, Soa, BLOCK, BLOCK_SLOTS, CUTOFF,
    LANES, RUN,
};
use super::patches::{PatchPlan, PatchScratch};
use super::pool::{Job, Pool};
use super::{Kernel, NodeForces};
use crate::error::RhsError;
use crate::vec3::{dot, moved_beyond, sub, V3};

/// The neighbour list holds pairs within (1 + SKIN) times the cutoff distance.
const SKIN: f64 = 0.1;
/// Shares of the symmetric far and near passes. Fixed (they set the summation order),
/// whatever the thread count; the workers claim them one at a time.
const SLABS: usize = 8;

/// Which part of an evaluation the workers run.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// The forces' shares (`FastVelocity::forces`).
    Forces,
    /// The far sums and the direct near corrections of each unordered pair, both
    /// directions at once.
    Pairs,
    /// The sums of each target: its far and near shares in order, and beside the wall the
    /// image corrections of its near images.
    Targets,
}

/// The neighbour lists of one set of positions (they set no bit of a result: pairs
/// beyond the cutoff contribute +0.0).
#[derive(Default)]
struct Lists {
    /// The positions they were built at (empty: never built).
    reference: Vec<V3>,
    /// CSR near list: entries offsets[i]..offsets[i+1] have target i, sources `cols`
    /// ascending; symmetric (j is listed for i exactly when i is listed for j).
    offsets: Vec<u32>,
    cols: Vec<u32>,
    /// Beside the wall, the same for the pairs whose image distance is near (usually
    /// none: only a sheet within half the cutoff distance of the wall has any).
    img_offsets: Vec<u32>,
    img_cols: Vec<u32>,
    /// The unordered pairs i <= j of the near list as runs along the diagonals, and each
    /// near share's runs.
    runs: Vec<Run>,
    share_runs: Vec<(usize, usize)>,
    /// The nodes each share's runs add to (outside them its sums are +0.0).
    share_span: Vec<(usize, usize)>,
}

impl Lists {
    /// Empty lists of `nodes` nodes.
    fn new(nodes: usize) -> Lists {
        Lists {
            offsets: vec![0; nodes + 1],
            img_offsets: vec![0; nodes + 1],
            share_runs: vec![(0, 0); SLABS],
            share_span: vec![(0, 0); SLABS],
            ..Lists::default()
        }
    }
}

struct Shared {
    flavour: Flavour,
    kappa: f64,
    eta: f64,
    soa: Soa,
    phase: Phase,
    /// The neighbour lists in use.
    lists: Lists,
    /// The near pass's shares: node ranges of i, fixed by the node count.
    near_shares: Vec<(usize, usize)>,
    near_outs: Vec<RwLock<Vec<f64>>>,
    /// The target-side tasks (phase two): target ranges, each with its output; and the
    /// next task to claim.
    chunks: Vec<(usize, usize)>,
    outs: Vec<Mutex<Vec<V3>>>,
    next: AtomicUsize,
    /// The forces computed on the threads.
    forces: Option<Box<dyn NodeForces>>,
    /// Free space: the shares of the symmetric far pass (block rows) and their sums.
    slabs: Vec<(usize, usize)>,
    slab_of_block: Vec<usize>,
    slab_outs: Vec<RwLock<SlabOut>>,
    /// With `far_field = "patches"`: the patch-interpolated far pass in place of the above.
    patches: Option<PatchFar>,
}

/// The state of the patch-interpolated far pass (see `patches`).
struct PatchFar {
    plan: PatchPlan,
    /// Positions and forces in patch order, and the proxies' positions and forces.
    psoa: Soa,
    qsoa: Soa,
    /// Whether this evaluation sums every pair directly (a far pair too close).
    fallback: bool,
    /// Shares of the direct pass (neighbouring patches; every pair) and of the proxy pass.
    slabs_near: Vec<(usize, usize)>,
    slabs_all: Vec<(usize, usize)>,
    slabs_far: Vec<(usize, usize)>,
    pouts: Vec<RwLock<SlabOut>>,
    qouts: Vec<RwLock<SlabOut>>,
    /// The proxies' forces (scratch) and velocities (the proxy pass's sums, reduced).
    proxy_f: Vec<V3>,
    proxy_u: Vec<V3>,
    scratch: PatchScratch,
    fallbacks: u64,
}

impl PatchFar {
    fn new(plan: PatchPlan) -> PatchFar {
        let work = |pairs: &BlockPairs, blocks: usize| (0..blocks).map(|b| pairs.work(b)).collect::<Vec<_>>();
        let blocks = plan.node_at.len() / BLOCK;
        let qblocks = plan.proxy_node.len() / BLOCK;
        let slabs_near = slabs_by_work(&work(&plan.near, blocks), SLABS);
        let slabs_all = slabs_by_work(&work(&plan.all, blocks), SLABS);
        let slabs_far = slabs_by_work(&work(&plan.far, qblocks), SLABS);
        // SLABS outputs each (a plan has at most SLABS shares), so that an evaluation reads
        // them as fixed-size arrays of guards; the direct pass's outputs serve both of its
        // plans, so their forward rows cover every block
        let outs = |fwd_blocks: usize, blocks: usize| -> Vec<RwLock<SlabOut>> {
            (0..SLABS)
                .map(|_| {
                    RwLock::new(SlabOut {
                        fwd: vec![0.0; fwd_blocks * BLOCK_SLOTS],
                        rev: vec![0.0; blocks * BLOCK_SLOTS],
                    })
                })
                .collect()
        };
        PatchFar {
            qouts: outs(qblocks, qblocks),
            pouts: outs(blocks, blocks),
            slabs_near,
            slabs_all,
            slabs_far,
            psoa: Soa::default(),
            qsoa: Soa::default(),
            fallback: false,
            proxy_f: Vec::new(),
            proxy_u: vec![[0.0; 3]; plan.proxy_node.len()],
            scratch: PatchScratch::default(),
            fallbacks: 0,
            plan,
        }
    }

    /// Loads an evaluation's positions and forces, deciding whether it falls back.
    fn load(&mut self, x: &[V3], f: &[V3]) {
        self.fallback = !self.plan.separated(x, &mut self.scratch);
        self.fallbacks += u64::from(self.fallback);
        let plan = &self.plan;
        self.psoa.load_slots(plan.node_at.len(), |s| {
            let i = plan.node_at[s];
            (i != u32::MAX).then(|| (x[i as usize], f[i as usize]))
        });
        if !self.fallback {
            plan.proxy_forces(f, &mut self.proxy_f, &mut self.scratch);
            let pf = &self.proxy_f;
            self.qsoa.load_slots(plan.proxy_node.len(), |s| {
                let i = plan.proxy_node[s];
                (i != u32::MAX).then(|| (x[i as usize], pf[s]))
            });
        }
    }

    fn direct_slabs(&self) -> &[(usize, usize)] {
        if self.fallback {
            &self.slabs_all
        } else {
            &self.slabs_near
        }
    }

    fn tasks(&self) -> usize {
        self.direct_slabs().len() + if self.fallback { 0 } else { self.slabs_far.len() }
    }

    /// Pair task t (t < tasks()).
    fn task(&self, flavour: Flavour, t: usize) {
        let direct = self.direct_slabs();
        let (soa, pairs, (b0, b1), out) = if t < direct.len() {
            let pairs = if self.fallback { &self.plan.all } else { &self.plan.near };
            (&self.psoa, pairs, direct[t], &self.pouts[t])
        } else {
            let t = t - direct.len();
            (&self.qsoa, &self.plan.far, self.slabs_far[t], &self.qouts[t])
        };
        let mut o = out.write().unwrap_or_else(|e| e.into_inner());
        let o = &mut *o;
        match flavour {
            Flavour::Free => far_slab_listed_free(soa, b0, b1, pairs, &mut o.fwd, &mut o.rev),
            Flavour::Wall => far_slab_listed_wall(soa, b0, b1, pairs, &mut o.fwd, &mut o.rev),
        }
    }

    /// The proxies' velocities from the proxy pass's shares (on the caller, between the
    /// phases).
    fn reduce_proxies(&mut self) {
        if self.fallback {
            return;
        }
        let outs = read_all(&self.qouts);
        for (s, u) in self.proxy_u.iter_mut().enumerate() {
            *u = slot_sum(&self.slabs_far, &outs, s);
        }
    }

    /// 8 pi eta times the far velocity of node i: its direct sums and, unless this
    /// evaluation falls back, the interpolated proxy sums.
    fn far_of(&self, outs: &[std::sync::RwLockReadGuard<'_, SlabOut>], i: usize) -> V3 {
        let direct = slot_sum(self.direct_slabs(), outs, self.plan.slot[i] as usize);
        if self.fallback {
            return direct;
        }
        let far = self.plan.interpolate(i, &self.proxy_u);
        [direct[0] + far[0], direct[1] + far[1], direct[2] + far[2]]
    }
}

/// Every share's output, read (`outs` holds SLABS).
fn read_all(outs: &[RwLock<SlabOut>]) -> [std::sync::RwLockReadGuard<'_, SlabOut>; SLABS] {
    std::array::from_fn(|s| outs[s].read().unwrap_or_else(|e| e.into_inner()))
}

/// The symmetric pass's sum at slot s: its block's own share's forward sums, then every
/// share up to that one's reverse sums, in order (as `Shared::compute` adds whole blocks).
fn slot_sum(slabs: &[(usize, usize)], outs: &[std::sync::RwLockReadGuard<'_, SlabOut>], s: usize) -> V3 {
    let (blk, lane) = (s / BLOCK, s % BLOCK);
    let own = slabs.iter().position(|&(b0, b1)| b0 <= blk && blk < b1).expect("a share of every block");
    let row = (blk - slabs[own].0) * BLOCK_SLOTS;
    std::array::from_fn(|d| {
        let mut u = outs[own].fwd[row + d * BLOCK + lane];
        for o in &outs[..=own] {
            u += o.rev[blk * BLOCK_SLOTS + d * BLOCK + lane];
        }
        u
    })
}

/// The sums of one share of the symmetric far pass (see `far_slab_free`).
#[derive(Default)]
struct SlabOut {
    fwd: Vec<f64>,
    rev: Vec<f64>,
}

impl Shared {
    fn compute(&self, a: usize, b: usize, out: &mut Vec<V3>) {
        out.clear();
        out.resize(b - a, [0.0; 3]);
        if a == b {
            return;
        }
        let k = 1.0 / (8.0 * std::f64::consts::PI * self.eta);
        if let Some(pf) = &self.patches {
            let outs = read_all(&pf.pouts);
            for (i, o) in (a..b).zip(out.iter_mut()) {
                *o = pf.far_of(&outs, i).map(|v| k * v);
            }
        } else {
            self.far_direct(a, b, k, out);
        }
        self.near_into(a, b, out);
    }

    /// The far pass of targets a..b over every pair, into `out`, scaled by k.
    fn far_direct(&self, a: usize, b: usize, k: f64, out: &mut [V3]) {
        // the far pass, both flavours: (fixed-size arrays of guards: no allocation per
        // evaluation; a sheet of fewer than SLABS blocks has fewer far shares)
        let slabs: [Option<_>; SLABS] = std::array::from_fn(|s| {
            self.slab_outs.get(s).map(|b| b.read().unwrap_or_else(|e| e.into_inner()))
        });
        // per block: its share's own sums, then every share up to that one in order
        for blk in a / BLOCK..b.div_ceil(BLOCK) {
            let own = self.slab_of_block[blk];
            let row = (blk - self.slabs[own].0) * BLOCK_SLOTS;
            let mut u = [0.0; BLOCK_SLOTS];
            u.copy_from_slice(&slabs[own].as_ref().expect("a block's own share").fwd[row..row + BLOCK_SLOTS]);
            for slab in slabs[..=own].iter().flatten() {
                for (x, r) in u.iter_mut().zip(&slab.rev[blk * BLOCK_SLOTS..(blk + 1) * BLOCK_SLOTS]) {
                    *x += r;
                }
            }
            for i in (blk * BLOCK).max(a)..((blk + 1) * BLOCK).min(b) {
                let lane = i % BLOCK;
                out[i - a] = [k * u[lane], k * u[BLOCK + lane], k * u[2 * BLOCK + lane]];
            }
        }
    }

    /// The near corrections of targets a..b, added to `out`.
    fn near_into(&self, a: usize, b: usize, out: &mut [V3]) {
        let near: [_; SLABS] =
            std::array::from_fn(|s| self.near_outs[s].read().unwrap_or_else(|e| e.into_inner()));
        let m = near_share_len(self.soa.len());
        // a share adds nothing (+0.0) outside the nodes its runs touch: skipped
        for (i, o) in (a..b).zip(out.iter_mut()) {
            for (d, od) in o.iter_mut().enumerate() {
                let mut u = 0.0;
                for (share, &(lo, hi)) in near.iter().zip(&self.lists.share_span) {
                    if lo <= i && i < hi {
                        u += share[d * m + i];
                    }
                }
                *od += u;
            }
        }
        if self.flavour == Flavour::Wall {
            near_image_rows(
                self.kappa,
                self.eta,
                &self.soa,
                &self.lists.img_offsets,
                &self.lists.img_cols,
                a,
                b,
                out,
            )
        }
    }

    /// Task t of phase one: far share t, or near share t - (far shares).
    fn pair_task(&self, t: usize) {
        let far_tasks = self.far_tasks();
        if let (Some(pf), true) = (&self.patches, t < far_tasks) {
            pf.task(self.flavour, t);
        } else if let (None, Some(&(b0, b1))) = (&self.patches, self.slabs.get(t)) {
            let mut o = self.slab_outs[t].write().unwrap_or_else(|e| e.into_inner());
            let o = &mut *o;
            match self.flavour {
                Flavour::Free => far_slab_free(&self.soa, b0, b1, &mut o.fwd, &mut o.rev),
                Flavour::Wall => far_slab_wall(&self.soa, b0, b1, &mut o.fwd, &mut o.rev),
            }
        } else if let Some(&(r0, r1)) = self.lists.share_runs.get(t - far_tasks) {
            let mut o = self.near_outs[t - far_tasks].write().unwrap_or_else(|e| e.into_inner());
            near_runs_free(self.kappa, self.eta, &self.soa, &self.lists.runs[r0..r1], &mut o);
        }
    }

    /// Tasks of the far pass in phase one.
    fn far_tasks(&self) -> usize {
        self.patches.as_ref().map_or(self.slabs.len(), PatchFar::tasks)
    }

    fn tasks(&self) -> usize {
        match self.phase {
            Phase::Forces => self.forces.as_ref().map_or(0, |f| f.shares()),
            Phase::Pairs => self.far_tasks() + self.lists.share_runs.len(),
            Phase::Targets => self.chunks.len(),
        }
    }

    fn task(&self, t: usize) {
        match self.phase {
            Phase::Forces => {
                if let Some(f) = &self.forces {
                    f.compute(t)
                }
            }
            Phase::Pairs => self.pair_task(t),
            Phase::Targets => {
                let (a, b) = self.chunks[t];
                let mut out = self.outs[t].lock().unwrap_or_else(|e| e.into_inner());
                self.compute(a, b, &mut out);
            }
        }
    }
}

impl Job for Shared {
    type Scratch = ();
    /// Every worker claims tasks until none is left: which worker computes a task never
    /// changes its result, and a slow worker (a busy core) holds up only its current task.
    fn run(&self, _: usize, _: &mut ()) {
        let tasks = self.tasks();
        loop {
            let t = self.next.fetch_add(1, Ordering::Relaxed);
            if t >= tasks {
                break;
            }
            self.task(t);
        }
    }
}

enum Exec {
    Inline(Box<Shared>),
    Threads(Pool<Shared>),
}

impl Exec {
    /// `f` on the shared state, through the pool's lock when there is one.
    fn with_shared<R>(&mut self, f: impl FnOnce(&mut Shared) -> R) -> R {
        match self {
            Exec::Inline(sh) => f(sh),
            Exec::Threads(pool) => f(&mut pool.job_mut()),
        }
    }
}

/// Fast velocities of a fixed set of nodes on themselves (sources = targets).
pub struct FastVelocity {
    exec: Exec,
    inline_out: Vec<V3>,
    /// The lists used before those in use: an implicit integrator's evaluations alternate
    /// between a step's start (its Jacobian-vector products) and its stages, far apart.
    kept: Option<Lists>,
    radius: f64,
    rebuilds: u64,
    flavour: Flavour,
}

impl FastVelocity {
    /// Engine for `nodes` nodes with `threads` threads (the caller counts as one).
    pub fn new(kernel: Kernel, nodes: usize, threads: usize) -> FastVelocity {
        let (flavour, kappa, eta) = match kernel {
            Kernel::Stokeslet { kappa, eta } => (Flavour::Free, kappa, eta),
            // the printed form: the engine sums the regularized Blakelet, the scene adds the
            // difference (kernels::add_printed_difference)
            Kernel::Blakelet { kappa, eta } | Kernel::BlakeletPrinted { kappa, eta } => {
                (Flavour::Wall, kappa, eta)
            }
        };
        let threads = threads.clamp(1, nodes.div_ceil(LANES).max(1));
        // phase two in a few tasks per thread, whole lane groups each
        let groups = nodes.div_ceil(LANES);
        let tasks = (4 * threads).min(groups).max(1);
        let chunks: Vec<(usize, usize)> = (0..tasks)
            .map(|t| {
                let (g0, g1) = (groups * t / tasks, groups * (t + 1) / tasks);
                ((g0 * LANES).min(nodes), (g1 * LANES).min(nodes))
            })
            .collect();
        let far_blocks = nodes.div_ceil(BLOCK);
        let slabs = far_slabs(far_blocks, SLABS);
        let shared = Shared {
            flavour,
            kappa,
            eta,
            soa: Soa::default(),
            phase: Phase::Targets,
            lists: Lists::new(nodes),
            near_shares: (0..SLABS).map(|s| (nodes * s / SLABS, nodes * (s + 1) / SLABS)).collect(),
            near_outs: (0..SLABS).map(|_| RwLock::new(vec![0.0; 3 * near_share_len(nodes)])).collect(),
            outs: chunks.iter().map(|_| Mutex::new(Vec::new())).collect(),
            next: AtomicUsize::new(0),
            slab_of_block: (0..far_blocks)
                .map(|b| slabs.iter().position(|&(b0, b1)| b0 <= b && b < b1).unwrap_or(0))
                .collect(),
            slab_outs: slabs
                .iter()
                .map(|&(b0, b1)| {
                    RwLock::new(SlabOut {
                        fwd: vec![0.0; (b1 - b0) * BLOCK_SLOTS],
                        rev: vec![0.0; far_blocks * BLOCK_SLOTS],
                    })
                })
                .collect(),
            slabs,
            chunks,
            forces: None,
            patches: None,
        };
        let exec = if threads == 1 {
            Exec::Inline(Box::new(shared))
        } else {
            Exec::Threads(Pool::new(shared, threads - 1))
        };
        FastVelocity {
            exec,
            inline_out: Vec::new(),
            radius: (1.0 + SKIN) * CUTOFF / kappa,
            rebuilds: 0,
            kept: None,
            flavour,
        }
    }

    /// Sums the far field by patch interpolation (see `patches`) for an n x n sheet at
    /// interpolation order `order`; false (and nothing changed) when the sheet is too small
    /// for it (fewer than 3 (order + 1) nodes a side) or `n` does not match the nodes.
    pub fn use_patches(&mut self, n: usize, order: usize) -> bool {
        let Some(plan) = PatchPlan::new(n, order) else { return false };
        self.exec.with_shared(|sh| {
            if sh.lists.offsets.len() != n * n + 1 {
                return false;
            }
            sh.patches = Some(PatchFar::new(plan));
            true
        })
    }

    /// With patches: how many evaluations summed every pair directly (a far pair of
    /// patches too close), and the patches per side.
    pub fn patch_stats(&self) -> Option<(u64, usize)> {
        let stats = |sh: &Shared| sh.patches.as_ref().map(|p| (p.fallbacks, p.plan.k));
        match &self.exec {
            Exec::Inline(sh) => stats(sh),
            Exec::Threads(pool) => stats(&pool.job()),
        }
    }

    /// How often the near list was rebuilt.
    pub fn rebuilds(&self) -> u64 {
        self.rebuilds
    }

    /// Whether `lists` may miss a pair of `x`.
    fn stale(flavour: Flavour, radius: f64, x: &[V3], lists: &Lists) -> bool {
        // pair distances cannot have fallen below the cutoff while every node moved less
        // than half the skin relative to the mean motion (a common translation changes no
        // distance)
        let half_skin = 0.5 * (radius - radius / (1.0 + SKIN));
        if moved_beyond(x, &lists.reference, half_skin, [true; 3]) {
            return true;
        }
        if flavour == Flavour::Free {
            return false;
        }
        // beside the wall y = 0, image distances |R| >= y_i + y_j: an empty image list
        // stays right while every node is at least half the cutoff distance from the
        // wall; otherwise they cannot have fallen below the cutoff while every node moved
        // less than half the skin relative to the mean motion along the wall (x and z)
        let cutoff = radius / (1.0 + SKIN);
        let far_from_wall = lists.img_cols.is_empty() && x.iter().all(|p| p[1] >= 0.5 * cutoff);
        !far_from_wall && moved_beyond(x, &lists.reference, half_skin, [true, false, true])
    }

    fn rebuild(sh: &mut Shared, x: &[V3], radius: f64) {
        let r2max = radius * radius;
        // decided on (min, max) so that the lists are symmetric by construction
        let near = |i: usize, j: usize| {
            let d = sub(x[i.min(j)], x[i.max(j)]);
            dot(d, d) < r2max
        };
        let image_near = |i: usize, j: usize| {
            let (p, q) = (x[i.min(j)], x[i.max(j)]);
            let (dx, by, dz) = (p[0] - q[0], p[1] + q[1], p[2] - q[2]);
            dx * dx + by * by + dz * dz < r2max
        };
        let wall = sh.flavour == Flavour::Wall;
        // beside the wall a pair's image distance is at least y_i + y_j: the rows of nodes
        // with y_i + min y beyond the cutoff stay empty (on a sheet away from the wall all)
        let y_min = x.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
        let low = |i: usize| wall && x[i][1] + y_min < radius;
        sh.lists.cols.clear();
        sh.lists.offsets.clear();
        sh.lists.offsets.push(0);
        sh.lists.img_cols.clear();
        sh.lists.img_offsets.clear();
        sh.lists.img_offsets.push(0);
        // the near pairs from a grid of cells of the list's radius: a node's lie in its cell
        // and the 26 around it (the ranges of the nodes sorted by cell, looked up once per
        // cell); each row sorted ascending
        let cell = |p: V3| p.map(|c| (c / radius).floor() as i64);
        let mut order: Vec<([i64; 3], u32)> =
            x.iter().enumerate().map(|(i, p)| (cell(*p), i as u32)).collect();
        order.sort_unstable();
        let mut rows: Vec<Vec<u32>> = vec![Vec::new(); x.len()];
        let mut a = 0;
        while a < order.len() {
            let key = order[a].0;
            let b = a + order[a..].iter().take_while(|e| e.0 == key).count();
            for d in 0..27i64 {
                let k = [0, 1, 2].map(|c| key[c].saturating_add(d / [9, 3, 1][c] % 3 - 1));
                let lo = order.partition_point(|e| e.0 < k);
                let hi = lo + order[lo..].iter().take_while(|e| e.0 == k).count();
                for &(_, i) in &order[a..b] {
                    let row = &mut rows[i as usize];
                    row.extend(order[lo..hi].iter().map(|e| e.1).filter(|&j| near(i as usize, j as usize)));
                }
            }
            a = b;
        }
        for (i, row) in rows.iter_mut().enumerate() {
            row.sort_unstable();
            sh.lists.cols.extend_from_slice(row);
            sh.lists.offsets.push(sh.lists.cols.len() as u32);
            if low(i) {
                sh.lists.img_cols.extend((0..x.len()).filter(|&j| image_near(i, j)).map(|j| j as u32));
            }
            sh.lists.img_offsets.push(sh.lists.img_cols.len() as u32);
        }
        sh.lists.runs.clear();
        Self::build_runs(sh);
        sh.lists.reference.clear();
        sh.lists.reference.extend_from_slice(x);
    }

    /// Splits the upper half (j >= i) of the symmetric list into runs along the diagonals
    /// j - i = k, within the near shares (so that a pair's share depends on i alone),
    /// sorted by (share, k, i0).
    fn build_runs(sh: &mut Shared) {
        let n = sh.lists.offsets.len() - 1;
        let share_of = |i: usize| sh.near_shares.iter().position(|&(a, b)| a <= i && i < b).unwrap_or(0);
        // the upper pairs as (share, k, i), in that order
        let mut upper: Vec<(u32, u32, u32)> = Vec::new();
        for i in 0..n {
            let row = &sh.lists.cols[sh.lists.offsets[i] as usize..sh.lists.offsets[i + 1] as usize];
            let share = share_of(i) as u32;
            upper.extend(row.iter().filter(|&&j| j as usize >= i).map(|&j| (share, j - i as u32, i as u32)));
        }
        upper.sort_unstable();
        sh.lists.share_runs.iter_mut().for_each(|r| *r = (0, 0));
        sh.lists.share_span.iter_mut().for_each(|r| *r = (0, 0));
        let mut q = 0;
        while q < upper.len() {
            let (share, k, i0) = upper[q];
            let mut len = 1;
            while q + len < upper.len() && len < RUN && upper[q + len] == (share, k, i0 + len as u32) {
                len += 1;
            }
            let (r, span) =
                (&mut sh.lists.share_runs[share as usize], &mut sh.lists.share_span[share as usize]);
            if r.1 == 0 {
                r.0 = sh.lists.runs.len();
                *span = (i0 as usize, i0 as usize);
            }
            sh.lists.runs.push(Run { i0, k, len: len as u32 });
            r.1 = sh.lists.runs.len();
            // the nodes this run adds to: i0.. and i0 + k.., len of each
            span.0 = span.0.min(i0 as usize);
            span.1 = span.1.max((i0 + k) as usize + len);
            q += len;
        }
    }

    /// Gives the engine forces to compute on its threads (`forces`).
    pub fn set_forces(&mut self, forces: Box<dyn NodeForces>) {
        match &mut self.exec {
            Exec::Inline(sh) => sh.forces = Some(forces),
            Exec::Threads(pool) => pool.job_mut().forces = Some(forces),
        }
    }

    /// Computes the forces given by `set_forces` at `x` into `out`, their shares spread
    /// over the engine's threads; `None` if none were given.
    pub fn forces(&mut self, x: &[V3], out: &mut [V3]) -> Option<Result<(), RhsError>> {
        match &mut self.exec {
            Exec::Inline(sh) => {
                let f = sh.forces.as_mut()?;
                f.load(x);
                (0..f.shares()).for_each(|s| f.compute(s));
                Some(f.gather(out))
            }
            Exec::Threads(pool) => {
                {
                    let mut sh = pool.job_mut();
                    sh.forces.as_mut()?.load(x);
                    sh.phase = Phase::Forces;
                    sh.next.store(0, Ordering::Relaxed);
                }
                pool.run(&mut ());
                let sh = pool.job();
                Some(sh.forces.as_ref()?.gather(out))
            }
        }
    }

    /// Velocities `out` of the nodes `x` under nodal forces `f`.
    pub fn velocities(&mut self, x: &[V3], f: &[V3], out: &mut [V3]) {
        // the lists: those in use, else the kept ones, else new ones (the ones in use kept)
        let (flavour, radius) = (self.flavour, self.radius);
        let (kept, rebuilds) = (&mut self.kept, &mut self.rebuilds);
        self.exec.with_shared(|sh| {
            sh.soa.load(x, f);
            if let Some(pf) = &mut sh.patches {
                pf.load(x, f);
            }
            if Self::stale(flavour, radius, x, &sh.lists) {
                let kept = kept.get_or_insert_with(|| Lists::new(x.len()));
                std::mem::swap(&mut sh.lists, kept);
                if Self::stale(flavour, radius, x, &sh.lists) {
                    Self::rebuild(sh, x, radius);
                    *rebuilds += 1;
                }
            }
        });
        match &mut self.exec {
            Exec::Inline(sh) => {
                sh.phase = Phase::Pairs;
                (0..sh.tasks()).for_each(|t| sh.task(t));
                if let Some(pf) = &mut sh.patches {
                    pf.reduce_proxies();
                }
                sh.phase = Phase::Targets;
                sh.compute(0, x.len(), &mut self.inline_out);
                out.copy_from_slice(&self.inline_out);
            }
            Exec::Threads(pool) => {
                for phase in [Phase::Pairs, Phase::Targets] {
                    {
                        let mut sh = pool.job_mut();
                        if let (Phase::Targets, Some(pf)) = (phase, &mut sh.patches) {
                            pf.reduce_proxies();
                        }
                        sh.phase = phase;
                        sh.next.store(0, Ordering::Relaxed);
                    }
                    pool.run(&mut ());
                }
                let sh = pool.job();
                for (c, &(a, b)) in sh.chunks.iter().enumerate() {
                    let o = sh.outs[c].lock().unwrap_or_else(|e| e.into_inner());
                    out[a..b].copy_from_slice(&o);
                }
            }
        }
    }
}
