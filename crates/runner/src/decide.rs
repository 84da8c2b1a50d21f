//! Early ends (`run.stop_when = "decided"`): a wall run ends once the classifier's label
//! of its samples so far has held over a window as long as the classification window.
//!
//! The label is checked at fixed sample indices (every `every`-th sample, about 1 % of
//! the run's samples, from t = MIN_T_END on): the label at a check is the classifier's on
//! the samples up to it, as if the run had ended there. The run is decided at check T
//! when that label is not undetermined and the same label was found at every check since
//! one at or before T - t_end / 4 (the classification window of the whole run is its last
//! quarter: the label held for a whole window's length). A rule with the prefix's own
//! window (held since 3 T / 4) was tried first and decided 5 of the 120 runs of the
//! paper-resolution diagram wrongly (escaping at t = 66 where the full run slides, trapped
//! at t = 60 where it escapes), docs/BENCH.md. The checks depend on the samples alone, so a
//! resumed attempt, which replays them over the stored samples, decides at the same
//! sample as an uninterrupted one. Free-space runs are not ended early: their label needs
//! the final shape, which is not stored at every check.

use classify::{classify_wall, Phase, RunInfo, MIN_T_END};
use sheet_core::SceneSpec;

use crate::label::{run_info, series_of};
use crate::records::SampleRecord;

/// Checks per run (about).
const CHECKS: u64 = 100;
/// The span a label must hold, as a fraction of t_end (the classification window's).
pub const HOLD: f64 = 0.25;

/// The decision state of one run.
pub struct Decider {
    info: RunInfo,
    every: u64,
    /// How long a label must hold: the classification window of the whole run, a quarter
    /// of t_end.
    hold: f64,
    records: Vec<SampleRecord>,
    /// (t, label) at each check so far.
    history: Vec<(f64, Phase)>,
}

impl Decider {
    /// A decider for a wall run of `spec` with `total` samples, or None (free space).
    pub fn new(spec: &SceneSpec, total: u64) -> Option<Decider> {
        spec.wall.as_ref()?;
        let info = run_info(spec, None);
        Some(Decider {
            info,
            every: (total / CHECKS).max(1),
            hold: HOLD * spec.run.t_end,
            records: Vec::new(),
            history: Vec::new(),
        })
    }

    /// Takes the next sample (index = samples taken before it); returns why the run is
    /// decided, if it now is.
    pub fn push(&mut self, record: SampleRecord) -> Option<String> {
        let k = self.records.len() as u64;
        let t = record.t;
        self.records.push(record);
        if !k.is_multiple_of(self.every) || t < MIN_T_END {
            return None;
        }
        let series = series_of(&self.records, true, 0).ok()?;
        let label = classify_wall(&series, &self.info).label;
        self.history.push((t, label));
        if label == Phase::Undetermined {
            return None;
        }
        // the checks since the last one at least `hold` before this one all gave this label
        let from = self.history.iter().rposition(|&(tc, _)| tc <= t - self.hold)?;
        let held = self.history[from..].iter().all(|&(_, l)| l == label);
        held.then(|| {
            format!(
                "decided at t = {t}: the label {} held at every check from t = {} (every {} samples)",
                label.as_str(),
                self.history[from].0,
                self.every
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(t: f64, d: f64) -> SampleRecord {
        let mut r = SampleRecord::from_json(
            &serde_json::json!({"t": t, "com_x": 0.0, "com_y": d, "com_z": 0.0, "v_x": 0.0, "v_y": 0.0, "v_z": 0.1,
                "v_sed": 0.1, "drift": 0.0, "d": d, "min_wall_gap": d - 0.5, "b": 0.1, "n_x": 1.0, "n_y": 0.0,
                "n_z": 0.0, "phi_deg": 90.0, "max_strain": 0.01, "min_self_gap": 0.5})
            .to_string(),
            1,
            0,
        )
        .expect("a record");
        r.t = t;
        r
    }

    #[test]
    fn a_steady_distance_is_decided_once_it_held_a_quarter_of_the_run_and_not_before() {
        let mut spec = SceneSpec { wall: Some(Default::default()), ..SceneSpec::default() };
        spec.sheet.n = 25;
        spec.run.t_end = 300.0;
        spec.run.sample_dt = 0.5;
        let mut dec = Decider::new(&spec, 601).expect("a wall run");
        assert_eq!(dec.every, 6);
        // d relaxes to 2 by t = 40, then stays there (a trapped sheet beside the vertical wall)
        let mut decided = None;
        for k in 0..601 {
            let t = k as f64 * 0.5;
            let d = if t < 40.0 { 1.5 + 0.5 * t / 40.0 } else { 2.0 };
            if let Some(why) = dec.push(record(t, d)) {
                decided = Some((t, why));
                break;
            }
        }
        let (t, why) = decided.expect("decided");
        // the window of a prefix ending at T is [3T/4, T]: d steady from 40 on, the label
        // is trapped from the check at T = 45 (d within 5 % over [33.75, 45]) and must hold
        // for a quarter of t_end (75) more: decided at 120, not before
        assert_eq!(t, 120.0, "{why}");
        assert!(why.contains("from t = 45"), "{why}");
        assert!(why.contains("trapped"), "{why}");
        // free space is not ended early
        assert!(Decider::new(&SceneSpec::default(), 601).is_none());
    }

    /// The film under a sheet is measured in the spacing the fluid sees: the 0.109 film of
    /// the 45-degree, E_G = 1 run of campaigns/near-wall-quadrature.toml is 0.66 node
    /// spacings of the 13 x 13 mesh (under-resolved) but 2.6 spacings of its quadrature
    /// refined four times (resolved).
    #[test]
    fn the_resolution_near_the_wall_is_in_the_spacing_the_fluid_sees() {
        let mut spec = SceneSpec { wall: Some(Default::default()), ..Default::default() };
        spec.sheet.n = 13;
        let plain = run_info(&spec, None);
        spec.sheet.quadrature = 4;
        let refined = run_info(&spec, None);
        assert_eq!((plain.l_min, refined.l_min), (Some(2.0 / 12.0), Some(2.0 / 48.0)));
        assert!((refined.blob.unwrap() - plain.blob.unwrap() / 4.0).abs() < 1e-15);
        assert_eq!(classify::under_resolved(Some(0.109 / plain.l_min.unwrap())), Some(true));
        assert_eq!(classify::under_resolved(Some(0.109 / refined.l_min.unwrap())), Some(false));
    }
}
