//! The free-space runs as their figure draws them (a part of [`super::Digest`]): at most
//! [`FREE_PER_E_G`] runs an E_G kept to draw, every run counted.

use super::digest::{Distinct, Extent};
use super::*;

/// The most free-space runs drawn at one E_G (all are counted in the legend and the axes).
pub const FREE_PER_E_G: usize = 64;

/// A free-space run as the figure draws it: E_G, terminal velocity, final B, label.
pub(super) type FreePoint = (f64, f64, f64, Phase);

/// The free-space runs' part: settling velocity and wrinkling against E_G.
#[derive(Default)]
pub struct FreeRuns {
    /// Up to [`FREE_PER_E_G`] runs an E_G, in job order, with their parameters (for the
    /// order of tables).
    kept: BTreeMap<GridKey, Vec<(queue::Params, i64, FreePoint)>>,
    counts: BTreeMap<Phase, usize>,
    e_g: Extent,
    v: Extent,
    b: Extent,
    e_g_values: Distinct,
}

impl FreeRuns {
    /// Adds a free-space run's label (one without the three values is not drawn).
    pub fn add(&mut self, l: &Labelled) {
        let (Some(e_g), Some(v), Some(b)) = (
            l.param(sweep::axis::E_G),
            l.metric(classify::metric::V_TERMINAL),
            l.metric(classify::metric::B_FINAL),
        ) else {
            return;
        };
        *self.counts.entry(l.phase).or_default() += 1;
        if e_g.is_finite() && e_g > 0.0 {
            self.e_g.add(e_g);
        }
        for (ext, x) in [(&mut self.v, v), (&mut self.b, b)] {
            if x.is_finite() {
                ext.add(x);
            }
        }
        self.e_g_values.add(e_g);
        let kept = self.kept.entry(GridKey::of(e_g)).or_default();
        if kept.len() < FREE_PER_E_G {
            kept.push((l.params.clone(), l.job, (e_g, v, b, l.phase)));
        }
    }

    /// The runs drawn, in the order of tables.
    pub(super) fn points(&self) -> Vec<FreePoint> {
        let mut all: Vec<&(queue::Params, i64, FreePoint)> = self.kept.values().flatten().collect();
        all.sort_by(|a, b| study::by_params(&a.0, &b.0).then(a.1.cmp(&b.1)));
        all.into_iter().map(|k| k.2).collect()
    }

    /// Runs by label (all of them, drawn or not).
    pub(super) fn counts(&self) -> &BTreeMap<Phase, usize> {
        &self.counts
    }

    /// The axes' ranges: E_G (log), velocity, B.
    pub(super) fn spans(&self) -> [Option<(f64, f64)>; 3] {
        [self.e_g.span(true), self.v.span(false), self.b.span(false)]
    }

    /// The E_G values when few enough to label each.
    pub(super) fn e_g_values(&self) -> Option<Vec<f64>> {
        self.e_g_values.few()
    }

    /// How many runs were kept to draw (at most [`FREE_PER_E_G`] an E_G).
    pub(super) fn drawn(&self) -> usize {
        self.kept.values().map(Vec::len).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn label(job: i64, (e_g, phi): (f64, f64), phase: Phase, metrics: &str) -> Labelled {
        crate::plot::test_label(job, &[(sweep::axis::E_G, e_g), (sweep::axis::PHI_DEG, phi)], phase, metrics)
    }

    /// Past FREE_PER_E_G runs at an E_G the first in job order are drawn; the legend's
    /// counts and the axes' ranges are those of every run.
    #[test]
    fn free_space_runs_are_drawn_up_to_a_number_an_e_g_and_counted_all() {
        let mut f = FreeRuns::default();
        for k in 0..100 {
            let m = format!(
                "{{\"{}\": {k}, \"{}\": {}}}",
                classify::metric::V_TERMINAL,
                classify::metric::B_FINAL,
                2 * k
            );
            f.add(&label(k, (8.0, 90.0 - k as f64 * 0.1), Phase::ConvexTaco, &m));
        }
        // a run without its metrics is not drawn nor counted
        f.add(&label(500, (8.0, 90.0), Phase::Flat, "{}"));
        assert_eq!(f.drawn(), FREE_PER_E_G);
        assert_eq!(f.counts().get(&Phase::ConvexTaco), Some(&100));
        assert_eq!(f.counts().get(&Phase::Flat), None);
        let [e_g, v, b] = f.spans();
        assert_eq!(e_g, Some((8.0 / 1.5, 12.0)));
        let near = |a: Option<(f64, f64)>, b: (f64, f64)| {
            a.is_some_and(|a| (a.0 - b.0).abs() < 1e-12 && (a.1 - b.1).abs() < 1e-12)
        };
        assert!(near(v, (-9.9, 108.9)), "{v:?}");
        assert!(near(b, (-19.8, 217.8)), "{b:?}");
        // drawn in the order of tables: phi ascending, so the 64th run first
        let pts = f.points();
        assert_eq!(pts.len(), 64);
        assert_eq!((pts[0].1, pts[63].1), (63.0, 0.0));
    }
}
