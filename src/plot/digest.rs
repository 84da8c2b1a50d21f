//! What the figures draw of a campaign's labels, folded a page of labels at a time
//! (`study::LabelPages`; the free-space part in `free.rs`): memory bounded by the places
//! of the sweep (its E_G x tilt x d0 values) and a fixed number of runs, never by the
//! number of jobs. A campaign of 10^5 jobs held every label for its figures (about 1.1 KB
//! a label: 157 MB for `settle plot`).

use super::*;

/// A place of the phase diagram: E_G, the wall tilt and d0 (unset: `None`), as grid keys.
type Place = (GridKey, GridKey, Option<GridKey>);

/// What the labels at one place hold.
#[derive(Default)]
struct AtPlace {
    /// Runs by label.
    phases: BTreeMap<Phase, usize>,
    /// Runs by ring.
    rings: BTreeMap<Ring, usize>,
    /// The place's first run in job order: its job and label (a d(t) curve of a large
    /// campaign).
    first: Option<(i64, Phase)>,
}

/// The wall runs' part: the phase diagram and the choice of d(t) curves.
#[derive(Default)]
pub struct Diagram {
    places: BTreeMap<Place, AtPlace>,
    alphas: BTreeSet<GridKey>,
    d0s: BTreeSet<GridKey>,
    /// The smallest and largest positive E_G.
    e_g: Extent,
    /// The distinct E_G values.
    e_g_values: Distinct,
    runs: usize,
    /// Every wall run while there are at most [`D_OF_T_RUNS`].
    every: Vec<Labelled>,
}

/// The smallest and largest of some values.
#[derive(Clone, Copy)]
pub(super) struct Extent(f64, f64);

impl Default for Extent {
    fn default() -> Extent {
        Extent(f64::INFINITY, f64::NEG_INFINITY)
    }
}

impl Extent {
    pub(super) fn add(&mut self, v: f64) {
        self.0 = self.0.min(v);
        self.1 = self.1.max(v);
    }

    /// The axis range of the values (as `span` of all of them gives).
    pub(super) fn span(self, log: bool) -> Option<(f64, f64)> {
        span([self.0, self.1], log)
    }
}

/// The distinct values of an axis, as many as it labels one by one ([`FEW_VALUES`]) and
/// one more (which says there are too many).
#[derive(Default)]
pub(super) struct Distinct(BTreeSet<GridKey>);

impl Distinct {
    pub(super) fn add(&mut self, v: f64) {
        if v.is_finite() && (self.0.len() <= FEW_VALUES || self.0.contains(&GridKey::of(v))) {
            self.0.insert(GridKey::of(v));
        }
    }

    /// The values in order when few enough to label each.
    pub(super) fn few(&self) -> Option<Vec<f64>> {
        (self.0.len() <= FEW_VALUES).then(|| self.0.iter().map(|k| k.value()).collect())
    }
}

impl Diagram {
    /// Adds a wall run's label with its ring, if any.
    pub fn add(&mut self, l: &Labelled, ring: Option<Ring>) {
        let alpha = l.param(sweep::axis::ALPHA_DEG);
        let d0 = l.param(sweep::axis::D0);
        self.alphas.extend(alpha.map(GridKey::of));
        self.d0s.extend(d0.map(GridKey::of));
        self.runs += 1;
        if self.runs <= D_OF_T_RUNS {
            self.every.push(l.clone());
        } else if !self.every.is_empty() {
            self.every = Vec::new();
        }
        let Some(e_g) = l.param(sweep::axis::E_G) else { return };
        if e_g.is_finite() && e_g > 0.0 {
            self.e_g.add(e_g);
        }
        self.e_g_values.add(e_g);
        let Some(alpha) = alpha else { return };
        let at = self.places.entry((GridKey::of(e_g), GridKey::of(alpha), d0.map(GridKey::of))).or_default();
        *at.phases.entry(l.phase).or_default() += 1;
        if let Some(r) = ring {
            *at.rings.entry(r).or_default() += 1;
        }
        at.first.get_or_insert((l.job, l.phase));
    }

    /// The E_G axis's range.
    pub(super) fn e_g_span(&self) -> Option<(f64, f64)> {
        self.e_g.span(true)
    }

    /// The swept E_G values when few enough to label each.
    pub(super) fn e_g_values(&self) -> Option<Vec<f64>> {
        self.e_g_values.few()
    }

    /// The distinct tilts and d0 values, in order.
    pub(super) fn axes(&self) -> (Vec<f64>, Vec<f64>) {
        (self.alphas.iter().map(|k| k.value()).collect(), self.d0s.iter().map(|k| k.value()).collect())
    }

    /// The places (E_G, tilt, d0) of the runs of label `phase`, in order, and how many runs.
    pub(super) fn places_of(&self, phase: Phase) -> (Vec<(f64, f64, Option<f64>)>, usize) {
        self.places_where(|at| at.phases.get(&phase).copied().unwrap_or(0))
    }

    /// The places of the runs with ring `ring`, in order, and how many runs.
    pub(super) fn ringed(&self, ring: Ring) -> (Vec<(f64, f64, Option<f64>)>, usize) {
        self.places_where(|at| at.rings.get(&ring).copied().unwrap_or(0))
    }

    /// The places where `runs` counts some, in order, and the sum of the counts.
    fn places_where(&self, runs: impl Fn(&AtPlace) -> usize) -> (Vec<(f64, f64, Option<f64>)>, usize) {
        let mut sum = 0;
        let places = self
            .places
            .iter()
            .filter_map(|(k, at)| {
                let n = runs(at);
                sum += n;
                (n > 0).then(|| (k.0.value(), k.1.value(), k.2.map(GridKey::value)))
            })
            .collect();
        (places, sum)
    }

    /// The runs whose d(t) is drawn (job, label, E_G): every wall run up to
    /// [`D_OF_T_RUNS`], in the order of tables; beyond, the first run of each place, as many
    /// as that evenly through the places' order.
    pub(super) fn curve_runs(&self) -> Vec<(i64, Phase, f64)> {
        if self.runs <= D_OF_T_RUNS {
            let mut every = self.every.clone();
            study::labels::sort_by_params(&mut every);
            return every
                .iter()
                .map(|l| (l.job, l.phase, l.param(sweep::axis::E_G).unwrap_or(f64::NAN)))
                .collect();
        }
        let step = self.places.len().div_ceil(D_OF_T_RUNS).max(1);
        self.places
            .iter()
            .filter_map(|(k, at)| at.first.map(|(job, phase)| (job, phase, k.0.value())))
            .step_by(step)
            .collect()
    }

    /// Whether no wall run was added.
    pub(super) fn is_empty(&self) -> bool {
        self.runs == 0
    }
}

/// A campaign's labels as its figures need them.
#[derive(Default)]
pub struct Digest {
    /// The wall runs.
    pub wall: Diagram,
    /// The free-space runs.
    pub free: FreeRuns,
}

impl Digest {
    /// Reads the labels of a campaign (or of the whole store) a page at a time; a wall
    /// run's ring is its resolution near the wall.
    pub async fn read(store: &Store, campaign: Option<&str>) -> Result<Digest> {
        let mut d = Digest::default();
        let mut pages = study::LabelPages::open(store, campaign).await?;
        while let Some(page) = pages.next().await? {
            d.add_all(&page);
        }
        Ok(d)
    }

    /// The digest of labels already read (a view's, which `settle run` reads once).
    pub fn of(labels: &[Labelled]) -> Digest {
        let mut d = Digest::default();
        d.add_all(labels);
        d
    }

    fn add_all(&mut self, labels: &[Labelled]) {
        for l in labels {
            if l.is_wall() {
                self.wall.add(l, l.under_resolved().then_some(Ring::UnderResolved));
            } else {
                self.free.add(l);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn label(job: i64, (e_g, alpha, d0, phi): (f64, f64, f64, f64), phase: Phase, metrics: &str) -> Labelled {
        let params = [
            (sweep::axis::E_G, e_g),
            (sweep::axis::ALPHA_DEG, alpha),
            (sweep::axis::D0, d0),
            (sweep::axis::PHI_DEG, phi),
        ];
        crate::plot::test_label(job, &params, phase, metrics)
    }

    /// Replicates at a place count as runs of their labels at one place; the rings count
    /// runs; d(t) draws every run of a small campaign in the order of tables, and one run a
    /// place (its first job) past D_OF_T_RUNS runs, thinned evenly past D_OF_T_RUNS places.
    #[test]
    fn a_diagram_folded_run_by_run_keeps_places_not_runs() {
        let mut d = Diagram::default();
        let mut job = 100;
        // added in job order, as the pages come; phi descending so job order is not table order
        for phi in [90.0, 85.0, 80.0] {
            for (e_g, alpha) in [(10.0, 60.0), (10.0, 30.0), (1.0, 60.0), (1.0, 30.0)] {
                job += 1;
                let phase =
                    if (e_g, alpha, phi) == (1.0, 30.0, 85.0) { Phase::Trapped } else { Phase::Sliding };
                d.add(
                    &label(job, (e_g, alpha, 1.5, phi), phase, "{}"),
                    (job == 104).then_some(Ring::UnderResolved),
                );
            }
        }
        let (sliding, runs) = d.places_of(Phase::Sliding);
        assert_eq!(runs, 11);
        assert_eq!(
            sliding,
            [
                (1.0, 30.0, Some(1.5)),
                (1.0, 60.0, Some(1.5)),
                (10.0, 30.0, Some(1.5)),
                (10.0, 60.0, Some(1.5))
            ]
        );
        assert_eq!(d.places_of(Phase::Trapped), (vec![(1.0, 30.0, Some(1.5))], 1));
        assert_eq!(d.places_of(Phase::Depositing), (vec![], 0));
        assert_eq!(d.ringed(Ring::UnderResolved), (vec![(1.0, 30.0, Some(1.5))], 1));
        assert_eq!(d.ringed(Ring::Fragile).1, 0);
        assert_eq!(d.e_g_values(), Some(vec![1.0, 10.0]));
        assert_eq!(d.e_g_span(), Some((1.0 / 1.5, 15.0)));
        assert_eq!(d.axes(), (vec![30.0, 60.0], vec![1.5]));
        // every run, by E_G, alpha, d0, phi: (1, 30) at phi 80, 85, 90 are jobs 112, 108, 104
        let curves = d.curve_runs();
        assert_eq!(curves.len(), 12);
        assert_eq!(
            &curves[..3],
            &[(112, Phase::Sliding, 1.0), (108, Phase::Trapped, 1.0), (104, Phase::Sliding, 1.0)]
        );

        // 400 runs at the same four places: one curve a place, its first job
        for k in 0..388 {
            job += 1;
            let (e_g, alpha) = [(10.0, 60.0), (10.0, 30.0), (1.0, 60.0), (1.0, 30.0)][k % 4];
            d.add(&label(job, (e_g, alpha, 1.5, 70.0), Phase::Sliding, "{}"), None);
        }
        assert_eq!(d.places_of(Phase::Sliding).1, 399);
        assert_eq!(
            d.curve_runs(),
            [
                (104, Phase::Sliding, 1.0),
                (103, Phase::Sliding, 1.0),
                (102, Phase::Sliding, 10.0),
                (101, Phase::Sliding, 10.0)
            ]
        );

        // 700 places of one run each: every third place, 234 curves, and too many E_G to label
        let mut wide = Diagram::default();
        for k in 0..700 {
            wide.add(&label(k, (1.0 + k as f64, 30.0, 1.5, 90.0), Phase::Sliding, "{}"), None);
        }
        let curves = wide.curve_runs();
        assert_eq!(curves.len(), 234);
        assert!(curves.iter().enumerate().all(|(i, c)| c.0 == 3 * i as i64), "{:?}", &curves[..4]);
        assert_eq!(wide.e_g_values(), None);
        assert_eq!(wide.e_g_span(), Some((1.0 / 1.5, 700.0 * 1.5)));
    }
}
