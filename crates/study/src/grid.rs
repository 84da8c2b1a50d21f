//! Parameter values as grid coordinates, and the grids and lines of labels they give.
//!
//! One rounding rule for every reader: a value is a coordinate rounded to 12 significant
//! digits ([`GridKey::of`]), so that 0.1 + 0.2 and 0.3 are one column while any two values
//! a campaign file can tell apart stay two, at every magnitude (E_G = 1e-3 or 1e6 alike).

use std::collections::BTreeMap;
use std::fmt;

use classify::Phase;

use crate::labels::Labelled;

/// A parameter value as a grid coordinate: rounded to 12 significant digits; ordered by
/// value, equal when the rounded values are.
#[derive(Debug, Clone, Copy)]
pub struct GridKey(f64);

impl GridKey {
    /// The coordinate of `v`.
    pub fn of(v: f64) -> GridKey {
        if v == 0.0 || !v.is_finite() {
            // one zero (not -0 beside 0); a non-finite value is its own coordinate
            return GridKey(if v == 0.0 { 0.0 } else { v });
        }
        GridKey(format!("{v:.11e}").parse().unwrap_or(v))
    }

    /// The rounded value.
    pub fn value(self) -> f64 {
        self.0
    }
}

impl PartialEq for GridKey {
    fn eq(&self, other: &GridKey) -> bool {
        self.0.to_bits() == other.0.to_bits()
    }
}

impl Eq for GridKey {}

impl PartialOrd for GridKey {
    fn partial_cmp(&self, other: &GridKey) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for GridKey {
    fn cmp(&self, other: &GridKey) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

impl std::hash::Hash for GridKey {
    fn hash<H: std::hash::Hasher>(&self, h: &mut H) {
        self.0.to_bits().hash(h)
    }
}

impl fmt::Display for GridKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&crate::labels::fmt(self.0))
    }
}

/// A point of a grid's other axes: (parameter, coordinate) in the parameters' name order;
/// an axis a run does not have is absent.
pub type Coord = Vec<(String, GridKey)>;

/// `coord` as text, "alpha_deg = 30, d0 = 2" (the names as given).
pub fn coord_text(coord: &Coord) -> String {
    coord.iter().map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(", ")
}

/// The coordinate of `l` on the axes `names` (in `names`' order; absent ones skipped).
pub fn coord_of(l: &Labelled, names: &[&str]) -> Coord {
    names.iter().filter_map(|n| l.param(n).map(|v| (n.to_string(), GridKey::of(v)))).collect()
}

/// Which parameters make a grid's columns.
#[derive(Debug, Clone, Copy)]
pub enum Columns<'s> {
    /// These parameters.
    Axes(&'s [&'s str]),
    /// Every parameter a run has but the rows' one.
    Rest,
}

/// Labels on a grid: a row per value of one parameter, a column per point of the others.
#[derive(Debug, Clone)]
pub struct Grid<'a> {
    /// The rows' values, ascending.
    pub rows: Vec<GridKey>,
    /// The columns, in order.
    pub cols: Vec<Coord>,
    cells: BTreeMap<(GridKey, Coord), Vec<&'a Labelled>>,
}

impl<'a> Grid<'a> {
    /// The grid of `labels` by `row` and `columns`; a run without the row parameter is not
    /// on it. The runs of a cell keep their order in `labels`.
    pub fn new(labels: impl IntoIterator<Item = &'a Labelled>, row: &str, columns: Columns<'_>) -> Grid<'a> {
        let mut cells: BTreeMap<(GridKey, Coord), Vec<&'a Labelled>> = BTreeMap::new();
        for l in labels {
            let Some(r) = l.param(row) else { continue };
            let col: Coord = match columns {
                Columns::Axes(names) => coord_of(l, names),
                Columns::Rest => l
                    .params
                    .iter()
                    .filter(|(k, _)| k.as_str() != row)
                    .map(|(k, v)| (k.clone(), GridKey::of(*v)))
                    .collect(),
            };
            cells.entry((GridKey::of(r), col)).or_default().push(l);
        }
        let mut rows: Vec<GridKey> = cells.keys().map(|k| k.0).collect();
        rows.dedup();
        let mut cols: Vec<Coord> = cells.keys().map(|k| k.1.clone()).collect();
        cols.sort();
        cols.dedup();
        Grid { rows, cols, cells }
    }

    /// The runs of a cell (none: empty).
    pub fn cell(&self, row: GridKey, col: &Coord) -> &[&'a Labelled] {
        self.cells.get(&(row, col.clone())).map_or(&[], Vec::as_slice)
    }

    /// Whether the grid has no run.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// The column parameters that take more than one value (what a column's heading must
    /// name), in name order.
    pub fn varying(&self) -> Vec<String> {
        let mut names: Vec<String> = self.cols.iter().flatten().map(|(k, _)| k.clone()).collect();
        names.sort();
        names.dedup();
        names
            .into_iter()
            .filter(|n| {
                let mut seen: Vec<Option<GridKey>> =
                    self.cols.iter().map(|c| c.iter().find(|(k, _)| k == n).map(|x| x.1)).collect();
                seen.sort();
                seen.dedup();
                seen.len() > 1
            })
            .collect()
    }
}

/// The runs of each line along `along`: grouped by their coordinate on `others`, each
/// line's runs ordered by their value of `along` (as stored, not rounded).
pub fn lines<'a>(
    labels: impl IntoIterator<Item = &'a Labelled>,
    along: &str,
    others: &[&str],
) -> BTreeMap<Coord, Vec<(f64, &'a Labelled)>> {
    let others: Vec<&str> = others.iter().copied().filter(|n| *n != along).collect();
    let mut out: BTreeMap<Coord, Vec<(f64, &'a Labelled)>> = BTreeMap::new();
    for l in labels {
        let Some(x) = l.param(along) else { continue };
        out.entry(coord_of(l, &others)).or_default().push((x, l));
    }
    for v in out.values_mut() {
        v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.job.cmp(&b.1.job)));
    }
    out
}

/// Where the label changes between two neighbours of a line.
#[derive(Debug, Clone, PartialEq)]
pub struct Boundary {
    /// The line (its coordinate on the other axes).
    pub line: Coord,
    /// The lower neighbour's value and label.
    pub from: (f64, Phase),
    /// The upper neighbour's value and label.
    pub to: (f64, Phase),
    /// How many runs the line has.
    pub points: usize,
}

/// The boundaries along `along` of every line of `others`, line by line in order.
pub fn boundaries<'a>(
    labels: impl IntoIterator<Item = &'a Labelled>,
    along: &str,
    others: &[&str],
) -> Vec<Boundary> {
    let mut out = Vec::new();
    for (line, pts) in lines(labels, along, others) {
        for w in pts.windows(2) {
            if w[0].1.phase != w[1].1.phase {
                out.push(Boundary {
                    line: line.clone(),
                    from: (w[0].0, w[0].1.phase),
                    to: (w[1].0, w[1].1.phase),
                    points: pts.len(),
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(job: i64, eg: f64, alpha: f64, phase: Phase) -> Labelled {
        let params =
            [("e_g", eg), ("alpha_deg", alpha)].into_iter().map(|(k, v)| (k.to_string(), v)).collect();
        Labelled { job, params, phase, metrics: serde_json::json!({}).into() }
    }

    #[test]
    fn one_rounding_rule_at_every_magnitude() {
        assert_eq!(GridKey::of(0.1 + 0.2), GridKey::of(0.3));
        assert_eq!(GridKey::of(0.3).value(), 0.3);
        assert_eq!(GridKey::of(-0.0), GridKey::of(0.0));
        // values a campaign file tells apart stay apart, small or large
        assert_ne!(GridKey::of(1e-7), GridKey::of(1.1e-7));
        assert_ne!(GridKey::of(1e-7), GridKey::of(0.0));
        assert_ne!(GridKey::of(123456.7), GridKey::of(123456.8));
        assert_ne!(GridKey::of(1e15), GridKey::of(1.000000001e15));
        // never a truncation: 0.3 * 1e6 is 299999.99999999994
        assert_eq!(GridKey::of(0.3).to_string(), "0.3");
        assert_eq!(GridKey::of(29.999999999999996).to_string(), "30");
        assert!(GridKey::of(2.0) < GridKey::of(10.0));
        assert!(GridKey::of(-5.0) < GridKey::of(-1.0));
    }

    #[test]
    fn grids_and_boundaries_come_from_the_data() {
        let ls = vec![
            run(1, 1.0, 0.0, Phase::Escaping),
            run(2, 8.0, 0.0, Phase::Trapped),
            run(3, 28.0, 0.0, Phase::Trapped),
            run(4, 1.0, 30.0, Phase::Sliding),
            run(5, 8.0, 30.0, Phase::Sliding),
            run(6, 28.0, 0.1 + 0.2 - 0.3 + 30.0, Phase::Depositing),
        ];
        let g = Grid::new(&ls, "e_g", Columns::Axes(&["alpha_deg"]));
        assert_eq!(g.rows.iter().map(|r| r.value()).collect::<Vec<_>>(), vec![1.0, 8.0, 28.0]);
        assert_eq!(g.cols.len(), 2, "{:?}", g.cols);
        assert_eq!(g.varying(), vec!["alpha_deg".to_string()]);
        let col30 = &g.cols[1];
        assert_eq!(g.cell(GridKey::of(28.0), col30).iter().map(|l| l.job).collect::<Vec<_>>(), vec![6]);
        assert!(g.cell(GridKey::of(2.0), col30).is_empty());
        let b = boundaries(&ls, "e_g", &["alpha_deg"]);
        assert_eq!(b.len(), 2, "{b:?}");
        assert_eq!((b[0].from, b[0].to), ((1.0, Phase::Escaping), (8.0, Phase::Trapped)));
        assert_eq!(coord_text(&b[1].line), "alpha_deg = 30");
        assert_eq!((b[1].from.0, b[1].to.1, b[1].points), (8.0, Phase::Depositing, 3));
        // columns of every other parameter
        let rest = Grid::new(&ls, "e_g", Columns::Rest);
        assert_eq!(rest.cols, g.cols);
    }
}
