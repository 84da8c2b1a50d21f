//! `settle refine`: bisection of the label boundaries along one axis. Each round adds the
//! midpoint of every interval of a line whose ends differ in label, as `[[points]]` of a
//! derived campaign; the binary works each round's campaign.

use std::fmt::Write as _;

use queue::Store;
use sweep::Campaign;

use crate::error::StudyError;
use crate::grid::{boundaries, coord_text, lines, Boundary, Coord, GridKey};
use crate::labels::{fmt, Labelled};
pub use crate::rounds::Round;

/// The midpoint of `a < b`: geometric for E_G (swept on a log scale, as in the paper),
/// arithmetic otherwise; rounded to 4 significant digits, `None` when that meets an end.
pub fn midpoint(axis: &str, a: f64, b: f64) -> Option<f64> {
    let m = round4(if axis == sweep::axis::E_G && a > 0.0 { (a * b).sqrt() } else { 0.5 * (a + b) });
    (m > a && m < b).then_some(m)
}

/// `m` rounded to 4 significant digits: the values the studies add are short enough to
/// read in a campaign file and a table (0 stays 0).
pub fn round4(m: f64) -> f64 {
    if m == 0.0 || !m.is_finite() {
        return m;
    }
    let scale = 10f64.powf(m.abs().log10().floor() - 3.0);
    (m / scale).round() * scale
}

/// A refinement of one campaign along one of its axes.
#[derive(Debug, Clone)]
pub struct Refine {
    /// The campaign's axes as written: (key, parameter name), the seed axis of
    /// `replicates` included.
    pub axes: Vec<(String, String)>,
    /// The parameter refined.
    pub along: String,
    /// Its key as the campaign writes it.
    pub axis_key: String,
    /// The derived campaign's name.
    pub name: String,
}

/// What a refinement found.
#[derive(Debug, Clone)]
pub struct Refined {
    /// The last round's campaign text.
    pub text: String,
    /// The last round's labels.
    pub labels: Vec<Labelled>,
    /// Bisection rounds done.
    pub rounds: usize,
    /// Points added beyond the grid.
    pub points: usize,
}

impl Refine {
    /// A refinement of `base` along `axis` (a key as a campaign writes it).
    pub fn new(base: &Campaign, axis: &str) -> Result<Refine, StudyError> {
        let axes = campaign_axes(base)?;
        let path = sweep::resolve(axis).map_err(|e| StudyError::Study(format!("--axis {axis}: {e}")))?;
        let along = path.rsplit('.').next().unwrap_or(path).to_string();
        let Some((axis_key, _)) = axes.iter().find(|(_, n)| *n == along) else {
            return Err(StudyError::Study(format!(
                "--axis {axis}: the campaign {} does not sweep it (its axes: {})",
                base.path,
                axes.iter().map(|(k, _)| k.as_str()).collect::<Vec<_>>().join(", ")
            )));
        };
        let axis_key = axis_key.clone();
        if base.extra_axes.iter().any(|a| a.name == along && a.values.iter().any(|v| !v.is_number())) {
            return Err(StudyError::Study(format!("--axis {axis}: only a numeric axis can be bisected")));
        }
        let name = format!("{}.refine-{along}", base.file.name);
        Ok(Refine { axes, along, axis_key, name })
    }

    fn others(&self) -> Vec<&str> {
        self.axes.iter().map(|(_, n)| n.as_str()).filter(|n| *n != self.along).collect()
    }

    /// The boundaries along the axis, line by line.
    pub fn boundaries(&self, ls: &[Labelled]) -> Vec<Boundary> {
        boundaries(ls, &self.along, &self.others())
    }

    /// The next round's points: the midpoint of every boundary interval that has one.
    pub fn next_points(&self, c: &Campaign, ls: &[Labelled]) -> Vec<toml::Table> {
        let mut new = Vec::new();
        for (line, pts) in lines(ls, &self.along, &self.others()) {
            for w in pts.windows(2) {
                if w[0].1.phase == w[1].1.phase {
                    continue;
                }
                let Some(m) = midpoint(&self.along, w[0].0, w[1].0) else { continue };
                new.push(self.point(c, &line, m));
            }
        }
        new
    }

    fn point(&self, c: &Campaign, line: &Coord, m: f64) -> toml::Table {
        point_at(&self.axes, c, line, &[(self.along.as_str(), toml::Value::Float(m))])
    }

    /// Runs the refinement: `depth` rounds at most, each round's campaign given to `work`
    /// (which submits and works it, and may stop the refinement with an error); `say` is
    /// told each round's number and its new points. A campaign of this name from an
    /// earlier call is replayed from the store ([`crate::rounds::run`]).
    pub async fn run<E: From<StudyError>>(
        &self,
        store: &Store,
        base_text: &str,
        file: &str,
        depth: usize,
        work: impl AsyncFnMut(Round<'_>) -> Result<(), E>,
        say: impl FnMut(usize, usize),
    ) -> Result<Refined, E> {
        let next = |round: usize, c: &Campaign, ls: &[Labelled]| {
            Ok(if round == depth { Vec::new() } else { self.next_points(c, ls) })
        };
        let r = crate::rounds::run(
            store,
            &self.name,
            base_text,
            file,
            crate::rounds::Resume::Rounds,
            next,
            work,
            say,
        )
        .await?;
        Ok(Refined { text: r.text, labels: r.labels, rounds: r.rounds, points: r.points })
    }

    /// The boundaries as a Markdown report; `command` is the command line that made it.
    pub fn markdown(&self, base: &Campaign, r: &Refined, command: &str, wall_s: f64, file: &str) -> String {
        let mut md = String::new();
        let _ = writeln!(md, "# Boundaries of `{}` along `{}`\n", base.file.name, self.axis_key);
        let _ = writeln!(
            md,
            "Generated by `{command}`: {} bisection rounds, {} points beyond the grid, {wall_s:.0} s of wall time for this call (jobs already in the store are not rerun). Campaign file: `{file}`.\n",
            r.rounds, r.points,
        );
        let _ = writeln!(md, "| line | from | to | boundary in | midpoint | points on the line |");
        let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- |");
        let bs = self.boundaries(&r.labels);
        for b in &bs {
            let line = if b.line.is_empty() { "the whole grid".to_string() } else { coord_text(&b.line) };
            let mid = midpoint(&self.along, b.from.0, b.to.0).map_or("-".into(), fmt);
            let _ = writeln!(
                md,
                "| {line} | {} | {} | ({}, {}) | {mid} | {} |",
                b.from.1,
                b.to.1,
                fmt(b.from.0),
                fmt(b.to.0),
                b.points
            );
        }
        if bs.is_empty() {
            let _ =
                writeln!(md, "| every line | - | - | no label changes along `{}` | - | - |", self.axis_key);
        }
        md
    }
}

/// A campaign's axes as written: (key, parameter name), the seed axis of `replicates`
/// included.
pub(crate) fn campaign_axes(base: &Campaign) -> Result<Vec<(String, String)>, StudyError> {
    let mut axes = Vec::new();
    for key in base.file.axes.keys() {
        let path = sweep::resolve(key).map_err(StudyError::Study)?;
        axes.push((key.clone(), path.rsplit('.').next().unwrap_or(path).to_string()));
    }
    if base.file.replicates.is_some() {
        axes.push(("seed".into(), "seed".into()));
    }
    Ok(axes)
}

/// A `[[points]]` entry: for each axis as written, the value `set` gives its parameter,
/// or else its coordinate on `line` (the other axes), as the axis writes it.
pub(crate) fn point_at(
    axes: &[(String, String)],
    c: &Campaign,
    line: &Coord,
    set: &[(&str, toml::Value)],
) -> toml::Table {
    let mut point = toml::Table::new();
    for (key, pname) in axes {
        let v = match set.iter().find(|(n, _)| n == pname) {
            Some((_, v)) => v.clone(),
            None => {
                let Some(stored) = line.iter().find(|(k, _)| k == pname).map(|(_, v)| v.value()) else {
                    continue;
                };
                point_value(c, pname, stored)
            }
        };
        point.insert(key.clone(), v);
    }
    point
}

/// The value of a point's key: the axis's own value (strings and booleans are stored as
/// their position or 0/1) from its stored number.
fn point_value(c: &Campaign, name: &str, stored: f64) -> toml::Value {
    if let Some(a) = c.extra_axes.iter().find(|a| a.name == name) {
        if let Some(i) = (0..a.values.len()).find(|&i| GridKey::of(a.stored(i)) == GridKey::of(stored)) {
            match &a.values[i] {
                serde_json::Value::Bool(b) => return toml::Value::Boolean(*b),
                serde_json::Value::String(s) => return toml::Value::String(s.clone()),
                _ => {}
            }
        }
    }
    if stored.fract() == 0.0 && name == "seed" {
        toml::Value::Integer(stored as i64)
    } else {
        toml::Value::Float(stored)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn midpoints_are_geometric_for_e_g_and_rounded() {
        assert_eq!(midpoint("e_g", 1.0, 100.0), Some(10.0));
        assert_eq!(midpoint("alpha_deg", 30.0, 60.0), Some(45.0));
        assert_eq!(midpoint("d0", 1.0, 2.0 / 3.0 + 1.0), Some(1.333));
        // no midpoint left between two values 4 digits apart
        assert_eq!(midpoint("d0", 1.0, 1.0001), None);
    }
}
