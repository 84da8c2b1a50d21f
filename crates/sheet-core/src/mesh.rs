//! The rest mesh of the square sheet: n x n nodes on [-1, 1]^2 (lengths in units of the
//! half-edge a), alternating ("checkerboard", union-jack) diagonals or another pattern
//! (`Diagonals`), Voronoi nodal areas, interior
//! edges (hinges) with their two triangles, and the 3-ring neighbourhoods of every node.

use std::collections::VecDeque;

use crate::error::SceneError;
use crate::spec::Diagonals;

/// An interior edge shared by two triangles; both triangles keep the counter-clockwise
/// vertex order of the rest mesh, so their normals are consistently oriented.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Hinge {
    /// Index of the first triangle.
    pub t1: usize,
    /// Index of the second triangle.
    pub t2: usize,
    /// The two nodes of the shared edge (lower index first).
    pub edge: [usize; 2],
}

/// The rest (reference) mesh. Node `j * n + i` sits at `(-1 + i l, -1 + j l)`.
#[derive(Debug, Clone)]
pub struct Mesh {
    /// Nodes per side.
    pub n: usize,
    /// Rest coordinates in the sheet's own plane.
    pub rest: Vec<[f64; 2]>,
    /// Triangles, counter-clockwise in the rest plane (normal +Z of the rest frame).
    pub triangles: Vec<[usize; 3]>,
    /// Voronoi (circumcentric) area of each node: l^2 inside, l^2/2 on an edge, l^2/4 at a
    /// corner; they sum to 4.
    pub areas: Vec<f64>,
    /// Interior edges with their two triangles.
    pub hinges: Vec<Hinge>,
    /// For each node, the sorted list of nodes within 3 rings (graph distance <= 3 along
    /// mesh edges) of it on the rest mesh, itself included.
    pub ring3: Vec<Vec<usize>>,
    /// Smallest rest node-to-node distance, `2 / (n - 1)`.
    pub l_min: f64,
}

impl Mesh {
    /// The mesh of a sheet spec (its size and diagonals).
    pub fn of(sheet: &crate::spec::SheetSpec) -> Result<Mesh, SceneError> {
        Self::with_diagonals(sheet.n, sheet.diagonals)
    }

    /// Builds the n x n mesh with alternating diagonals. `n` must be at least 3.
    pub fn square(n: usize) -> Result<Mesh, SceneError> {
        Self::with_diagonals(n, Diagonals::Alternating)
    }

    /// Builds the n x n mesh with the given diagonals. `n` must be at least 3.
    pub fn with_diagonals(n: usize, diagonals: Diagonals) -> Result<Mesh, SceneError> {
        if n < 3 {
            return Err(SceneError::invalid("sheet.n", n as f64, "must be at least 3"));
        }
        if n > 1001 {
            return Err(SceneError::invalid("sheet.n", n as f64, "must be at most 1001"));
        }
        let l = 2.0 / (n - 1) as f64;
        let id = |i: usize, j: usize| j * n + i;
        let mut rest = Vec::with_capacity(n * n);
        for j in 0..n {
            for i in 0..n {
                rest.push([-1.0 + i as f64 * l, -1.0 + j as f64 * l]);
            }
        }
        let mut triangles = Vec::with_capacity(2 * (n - 1) * (n - 1));
        for j in 0..n - 1 {
            for i in 0..n - 1 {
                let (p00, p10, p01, p11) = (id(i, j), id(i + 1, j), id(i, j + 1), id(i + 1, j + 1));
                let from_lower_left = match diagonals {
                    Diagonals::Alternating => (i + j) % 2 == 0,
                    Diagonals::Uniform => true,
                    Diagonals::Rows => j % 2 == 0,
                    Diagonals::Columns => i % 2 == 0,
                };
                if from_lower_left {
                    triangles.push([p00, p10, p11]);
                    triangles.push([p00, p11, p01]);
                } else {
                    triangles.push([p00, p10, p01]);
                    triangles.push([p10, p11, p01]);
                }
            }
        }
        let areas = voronoi_areas(&rest, &triangles);
        let hinges = hinges(&triangles);
        let ring3 = rings(n * n, &triangles, 3);
        Ok(Mesh { n, rest, triangles, areas, hinges, ring3, l_min: l })
    }

    /// Number of nodes.
    pub fn nodes(&self) -> usize {
        self.rest.len()
    }

    /// True when nodes `i` and `j` are within 3 rings of each other on the rest mesh.
    pub fn within_3_rings(&self, i: usize, j: usize) -> bool {
        self.ring3[i].binary_search(&j).is_ok()
    }
}

/// Circumcentric (Voronoi) areas by the cotangent formula, exact for non-obtuse triangles
/// (all triangles here are right triangles).
fn voronoi_areas(rest: &[[f64; 2]], triangles: &[[usize; 3]]) -> Vec<f64> {
    let mut areas = vec![0.0; rest.len()];
    for t in triangles {
        for k in 0..3 {
            let (a, b, c) = (t[k], t[(k + 1) % 3], t[(k + 2) % 3]);
            // Angle at c, opposite edge a-b: contributes |ab|^2 cot(c) / 8 to a and to b.
            let u = [rest[a][0] - rest[c][0], rest[a][1] - rest[c][1]];
            let v = [rest[b][0] - rest[c][0], rest[b][1] - rest[c][1]];
            let cot = (u[0] * v[0] + u[1] * v[1]) / (u[0] * v[1] - u[1] * v[0]).abs();
            let ab2 = (rest[a][0] - rest[b][0]).powi(2) + (rest[a][1] - rest[b][1]).powi(2);
            areas[a] += ab2 * cot / 8.0;
            areas[b] += ab2 * cot / 8.0;
        }
    }
    areas
}

fn hinges(triangles: &[[usize; 3]]) -> Vec<Hinge> {
    let mut edges: Vec<([usize; 2], usize)> = Vec::with_capacity(3 * triangles.len());
    for (ti, t) in triangles.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            edges.push(([a.min(b), a.max(b)], ti));
        }
    }
    edges.sort_unstable();
    edges
        .windows(2)
        .filter(|w| w[0].0 == w[1].0)
        .map(|w| Hinge { t1: w[0].1, t2: w[1].1, edge: w[0].0 })
        .collect()
}

fn rings(nodes: usize, triangles: &[[usize; 3]], depth: usize) -> Vec<Vec<usize>> {
    let mut adj = vec![Vec::new(); nodes];
    for t in triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            adj[a].push(b);
            adj[b].push(a);
        }
    }
    for a in &mut adj {
        a.sort_unstable();
        a.dedup();
    }
    let mut dist = vec![usize::MAX; nodes];
    let mut out = Vec::with_capacity(nodes);
    let mut queue = VecDeque::new();
    for start in 0..nodes {
        let mut seen = vec![start];
        dist[start] = 0;
        queue.push_back(start);
        while let Some(v) = queue.pop_front() {
            if dist[v] == depth {
                continue;
            }
            for &w in &adj[v] {
                if dist[w] == usize::MAX {
                    dist[w] = dist[v] + 1;
                    seen.push(w);
                    queue.push_back(w);
                }
            }
        }
        for &v in &seen {
            dist[v] = usize::MAX;
        }
        seen.sort_unstable();
        out.push(seen);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_mesh_counts() {
        let m = Mesh::square(25).unwrap();
        assert_eq!(m.nodes(), 625);
        assert_eq!(m.triangles.len(), 1152);
        // interior edges of an n x n grid with one diagonal per cell
        let n = 25;
        let edges = 2 * n * (n - 1) + (n - 1) * (n - 1);
        let boundary = 4 * (n - 1);
        assert_eq!(m.hinges.len(), edges - boundary);
        assert!((m.l_min - 2.0 / 24.0).abs() < 1e-15);
    }

    #[test]
    fn voronoi_areas_are_the_true_cells() {
        let m = Mesh::square(9).unwrap();
        let l2 = m.l_min * m.l_min;
        let total: f64 = m.areas.iter().sum();
        assert!((total - 4.0).abs() < 1e-13, "areas sum to {total}");
        for j in 0..9 {
            for i in 0..9 {
                let edge_i = i == 0 || i == 8;
                let edge_j = j == 0 || j == 8;
                let want = match (edge_i, edge_j) {
                    (true, true) => l2 / 4.0,
                    (true, false) | (false, true) => l2 / 2.0,
                    _ => l2,
                };
                let got = m.areas[j * 9 + i];
                assert!((got - want).abs() < 1e-14, "node ({i},{j}): {got} vs {want}");
            }
        }
    }

    #[test]
    fn diagonals_alternate() {
        let m = Mesh::square(3).unwrap();
        // cell (0,0) has diagonal 0-4, cell (1,0) has diagonal 2-4
        let has_edge = |a: usize, b: usize| m.triangles.iter().any(|t| t.contains(&a) && t.contains(&b));
        assert!(has_edge(0, 4));
        assert!(!has_edge(1, 3));
        assert!(has_edge(2, 4));
        assert!(!has_edge(1, 5));
    }

    /// Each pattern's diagonal per cell, read back from the triangles, and what every
    /// pattern shares: the same areas (all right triangles), the same hinge count; and which
    /// node degrees each pattern gives (union-jack: 8 and 4 alternating inside).
    #[test]
    fn every_pattern_puts_its_diagonals_where_it_says() {
        let n = 7;
        let diagonal_from_lower_left = |m: &Mesh, i: usize, j: usize| {
            let (a, b) = (j * n + i, (j + 1) * n + i + 1);
            m.triangles.iter().any(|t| t.contains(&a) && t.contains(&b))
        };
        let plain = Mesh::square(n).unwrap();
        for (pattern, rule) in [
            (Diagonals::Alternating, (|i, j| (i + j) % 2 == 0) as fn(usize, usize) -> bool),
            (Diagonals::Uniform, |_, _| true),
            (Diagonals::Rows, |_, j| j % 2 == 0),
            (Diagonals::Columns, |i, _| i % 2 == 0),
        ] {
            let m = Mesh::with_diagonals(n, pattern).unwrap();
            for j in 0..n - 1 {
                for i in 0..n - 1 {
                    assert_eq!(diagonal_from_lower_left(&m, i, j), rule(i, j), "{pattern:?} cell ({i}, {j})");
                }
            }
            assert_eq!(m.triangles.len(), plain.triangles.len());
            assert_eq!(m.hinges.len(), plain.hinges.len(), "{pattern:?}");
            for (a, b) in m.areas.iter().zip(&plain.areas) {
                assert!((a - b).abs() < 1e-15, "{pattern:?}: {a} vs {b}");
            }
        }
        // the union-jack structure: interior nodes of even i + j have eight edges, odd four
        let degree = |m: &Mesh, v: usize| {
            let mut nb: Vec<usize> =
                m.triangles.iter().filter(|t| t.contains(&v)).flatten().copied().collect();
            nb.sort_unstable();
            nb.dedup();
            nb.len() - 1
        };
        assert_eq!((degree(&plain, 2 * n + 2), degree(&plain, 2 * n + 3)), (8, 4));
        // row stripes: every interior node has six edges
        let rows = Mesh::with_diagonals(n, Diagonals::Rows).unwrap();
        assert_eq!((degree(&rows, 2 * n + 2), degree(&rows, 2 * n + 3), degree(&rows, 3 * n + 3)), (6, 6, 6));
        // the serde names, the union-jack alias included
        let parse = |s: &str| serde_json::from_str::<Diagonals>(&format!("\"{s}\"")).unwrap();
        assert_eq!(parse("union-jack"), Diagonals::Alternating);
        assert_eq!((parse("rows"), parse("columns")), (Diagonals::Rows, Diagonals::Columns));
    }

    #[test]
    fn three_rings() {
        let m = Mesh::square(25).unwrap();
        let c = 12 * 25 + 12;
        assert!(m.within_3_rings(c, c + 3));
        assert!(!m.within_3_rings(c, c + 4));
        assert!(m.within_3_rings(c, c + 3 * 25));
        assert!(!m.within_3_rings(c, c + 4 * 25));
        // symmetric relation
        for i in (0..625).step_by(37) {
            for &j in &m.ring3[i] {
                assert!(m.within_3_rings(j, i));
            }
        }
    }

    #[test]
    fn rejects_tiny_mesh() {
        assert!(Mesh::square(2).is_err());
    }
}
