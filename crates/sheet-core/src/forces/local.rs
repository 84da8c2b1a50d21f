//! The local forces (membrane, then bending, then gravity) in shares of the nodes, for the
//! fast engine's threads (`kernels::NodeForces`). Share s owns the nodes lo..hi: it computes
//! the contributions of every triangle and hinge around them (a row of triangles beyond
//! its nodes is computed by both neighbouring shares) and keeps only its own nodes' sums.
//! Each node's contributions are added in the order of the whole-sheet sum
//! (`Terms::add_forces`), so the forces are the same bits whatever the shares and whoever
//! computes them.
//!
//! Each share works on its own copy of the positions it reads and of the terms' rest data:
//! measured at n = 25 on the 2-core machine (commit 37e1cb6), two threads reading the same
//! arrays made each share a third slower than alone (0.033 ms for both shares against
//! 0.034 ms serial; with the copies 0.025 ms).

use std::ops::Range;
use std::sync::Mutex;

use super::bending::BendingScratch;
use super::membrane::MembraneScratch;
use super::{Bending, Edges, Gravity, Membrane};
use crate::error::RhsError;
use crate::kernels::NodeForces;
use crate::vec3::V3;

/// What one share computes: its nodes, and ranges of the triangles and hinges around
/// them (a triangle or hinge in a range that does not touch the share's nodes adds only to
/// other nodes, whose sums are dropped).
struct Share {
    nodes: (usize, usize),
    /// The triangles from the first to the last with a node in the share: membrane and
    /// bending forces.
    tris: Range<usize>,
    /// The hinges from the first to the last with a triangle in `tris`: bending's
    /// gradients.
    hinges: Range<usize>,
    /// `tris` and both triangles of every hinge in `hinges`: edges and normals.
    near: Range<usize>,
    /// The nodes of `near`'s triangles, ascending (`f` is zeroed there).
    touched: Vec<usize>,
    /// The nodes from the first to the last of `touched`: the positions the share reads.
    reads: Range<usize>,
}

/// A share's terms, positions, scratch and result.
struct Work {
    share: Share,
    membrane: Membrane,
    bending: Bending,
    gravity: Gravity,
    x: Vec<V3>,
    /// Forces on every node (only the share's own are complete).
    f: Vec<V3>,
    edges: Edges,
    membrane_scratch: MembraneScratch,
    bending_scratch: BendingScratch,
    result: Option<Result<(), RhsError>>,
}

impl Work {
    fn compute(&mut self) -> Result<(), RhsError> {
        let sh = &self.share;
        for &i in &sh.touched {
            self.f[i] = [0.0; 3];
        }
        let x = &self.x;
        // the edges once for both terms (the same subtractions either would make)
        self.edges.gather(self.membrane.triangles(), x, sh.near.clone());
        self.membrane.add_forces_of(&self.edges, sh.tris.clone(), &mut self.membrane_scratch, &mut self.f)?;
        self.bending.add_forces_of(
            x,
            &self.edges,
            sh.near.clone(),
            sh.hinges.clone(),
            sh.tris.clone(),
            &mut self.bending_scratch,
            &mut self.f,
        );
        self.gravity.add_forces_of(sh.nodes.0..sh.nodes.1, &mut self.f);
        Ok(())
    }
}

/// Membrane, bending and gravity forces in node shares.
pub struct LocalForces {
    work: Vec<Mutex<Work>>,
}

impl LocalForces {
    /// The three terms' forces on `nodes` nodes in `shares` equal ranges of nodes.
    pub fn new(
        membrane: &Membrane,
        bending: &Bending,
        gravity: &Gravity,
        nodes: usize,
        shares: usize,
    ) -> LocalForces {
        let (triangles, hinges) = (bending.triangles(), bending.hinges());
        let shares = shares.clamp(1, nodes.max(1));
        let work = (0..shares)
            .map(|s| {
                let (lo, hi) = (nodes * s / shares, nodes * (s + 1) / shares);
                let touches = |k: usize| triangles[k].iter().any(|&i| lo <= i && i < hi);
                let (t0, t1) =
                    ((0..triangles.len()).find(|&k| touches(k)), (0..triangles.len()).rfind(|&k| touches(k)));
                let tris = t0.zip(t1).map_or(0..0, |(a, b)| a..b + 1);
                let in_tris = |k: usize| tris.contains(&k);
                let listed = |h: usize| in_tris(hinges[h].t1) || in_tris(hinges[h].t2);
                let (h0, h1) =
                    ((0..hinges.len()).find(|&h| listed(h)), (0..hinges.len()).rfind(|&h| listed(h)));
                let share_hinges = h0.zip(h1).map_or(0..0, |(a, b)| a..b + 1);
                let ends =
                    share_hinges.clone().flat_map(|h| [hinges[h].t1, hinges[h].t2]).chain(tris.clone());
                let near = ends.clone().min().zip(ends.max()).map_or(0..0, |(a, b)| a..b + 1);
                let mut touched: Vec<usize> = near.clone().flat_map(|k| triangles[k]).chain(lo..hi).collect();
                touched.sort_unstable();
                touched.dedup();
                let reads = touched.first().zip(touched.last()).map_or(0..0, |(&a, &b)| a..b + 1);
                Mutex::new(Work {
                    share: Share { nodes: (lo, hi), tris, hinges: share_hinges, near, touched, reads },
                    membrane: membrane.clone(),
                    bending: bending.clone(),
                    gravity: gravity.clone(),
                    x: Vec::with_capacity(nodes),
                    f: vec![[0.0; 3]; nodes],
                    edges: Edges::default(),
                    membrane_scratch: MembraneScratch::default(),
                    bending_scratch: BendingScratch::default(),
                    result: None,
                })
            })
            .collect();
        LocalForces { work }
    }
}

impl NodeForces for LocalForces {
    fn shares(&self) -> usize {
        self.work.len()
    }

    fn load(&mut self, x: &[V3]) {
        for w in &mut self.work {
            let w = w.get_mut().unwrap_or_else(|e| e.into_inner());
            let r = w.share.reads.clone();
            w.x.resize(x.len(), [0.0; 3]);
            w.x[r.clone()].copy_from_slice(&x[r]);
        }
    }

    fn compute(&self, s: usize) {
        let mut w = self.work[s].lock().unwrap_or_else(|e| e.into_inner());
        w.result = Some(w.compute());
    }

    fn gather(&self, out: &mut [V3]) -> Result<(), RhsError> {
        // the error the whole-sheet sum meets first: the membrane's lowest degenerate
        // triangle (each share reports the lowest of its own)
        let mut first: Option<RhsError> = None;
        let rank = |e: &RhsError| match e {
            RhsError::DegenerateTriangle { triangle, .. } => *triangle,
            _ => usize::MAX,
        };
        for w in &self.work {
            let w = w.lock().unwrap_or_else(|e| e.into_inner());
            let (lo, hi) = w.share.nodes;
            match w.result.as_ref().expect("every share computed before the gather") {
                Ok(()) => out[lo..hi].copy_from_slice(&w.f[lo..hi]),
                Err(e) if first.as_ref().is_none_or(|f| rank(e) < rank(f)) => first = Some(e.clone()),
                Err(_) => {}
            }
        }
        first.map_or(Ok(()), Err)
    }
}
