//! The local forces (membrane, then bending, then gravity) in shares of the nodes, for the
//! fast engine's threads (`kernels::NodeForces`). Share s owns the nodes lo..hi: it computes
//! the contributions of every triangle and hinge around them (a row of triangles beyond
//! its nodes is computed by both neighbouring shares) and keeps only its own nodes' sums.
//! Each node's contributions are added in the order of the whole-sheet sum
//! (`Terms::add_forces`), so the forces are the same bits whatever the shares and whoever
//! computes them.
//!
//! Each share works on its own copies of the positions and of the terms' rest data:
//! measured at n = 25 on the 2-core machine, two threads reading the same arrays made each
//! share a third slower than alone (0.033 ms for both shares against 0.034 ms serial; with
//! the copies 0.027 ms).

use std::sync::Mutex;

use super::{Bending, Gravity, Membrane};
use crate::error::RhsError;
use crate::kernels::NodeForces;
use crate::vec3::V3;

/// What one share computes: its nodes, and the triangles and hinges around them.
struct Share {
    nodes: (usize, usize),
    /// The triangles with a node in the share (ascending): membrane and bending forces.
    tris: Vec<usize>,
    /// The hinges with a triangle among `tris` (ascending): bending's gradients.
    hinges: Vec<usize>,
    /// `tris` and both triangles of every hinge (ascending): bending's normals.
    near: Vec<usize>,
    /// The nodes of `near`'s triangles, ascending (`f` is zeroed there).
    touched: Vec<usize>,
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
    normals: Vec<(V3, f64)>,
    grads: Vec<V3>,
    result: Option<Result<(), RhsError>>,
}

impl Work {
    fn compute(&mut self) -> Result<(), RhsError> {
        let sh = &self.share;
        for &i in &sh.touched {
            self.f[i] = [0.0; 3];
        }
        let x = &self.x;
        self.membrane.add_forces_of(x, sh.tris.iter().copied(), &mut self.f)?;
        self.bending.add_forces_of(
            x,
            sh.near.iter().copied(),
            sh.hinges.iter().copied(),
            sh.tris.iter().copied(),
            &mut self.normals,
            &mut self.grads,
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
                let tris: Vec<usize> = (0..triangles.len())
                    .filter(|&k| triangles[k].iter().any(|&i| lo <= i && i < hi))
                    .collect();
                let mut listed = vec![false; triangles.len()];
                tris.iter().for_each(|&k| listed[k] = true);
                let share_hinges: Vec<usize> =
                    (0..hinges.len()).filter(|&h| listed[hinges[h].t1] || listed[hinges[h].t2]).collect();
                let mut near = listed;
                for &h in &share_hinges {
                    near[hinges[h].t1] = true;
                    near[hinges[h].t2] = true;
                }
                let near: Vec<usize> = (0..triangles.len()).filter(|&k| near[k]).collect();
                let mut touched: Vec<usize> = near.iter().flat_map(|&k| triangles[k]).chain(lo..hi).collect();
                touched.sort_unstable();
                touched.dedup();
                Mutex::new(Work {
                    share: Share { nodes: (lo, hi), tris, hinges: share_hinges, near, touched },
                    membrane: membrane.clone(),
                    bending: bending.clone(),
                    gravity: gravity.clone(),
                    x: Vec::with_capacity(nodes),
                    f: vec![[0.0; 3]; nodes],
                    normals: vec![([0.0; 3], 0.0); triangles.len()],
                    grads: vec![[0.0; 3]; triangles.len()],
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

    fn compute(&self, s: usize, x: &[V3]) {
        let mut w = self.work[s].lock().unwrap_or_else(|e| e.into_inner());
        w.x.clear();
        w.x.extend_from_slice(x);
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
            match w.result.clone().expect("every share computed before the gather") {
                Ok(()) => out[lo..hi].copy_from_slice(&w.f[lo..hi]),
                Err(e) if first.as_ref().is_none_or(|f| rank(&e) < rank(f)) => first = Some(e),
                Err(_) => {}
            }
        }
        first.map_or(Ok(()), Err)
    }
}
