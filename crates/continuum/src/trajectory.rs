//! The rigid plate's motion in time beside a tilted wall, from the paper's start: the
//! plate perpendicular to the tilted gravity (tilt alpha - 90 degrees from the wall plane,
//! the edge ahead raised) with its centre at d0. The state (d, theta) follows
//! (d', theta') of `glide::settling` by the classical fourth-order Runge-Kutta method at a
//! fixed step; each sample reports d, the lowest point's gap, the tilt and the speed down
//! the wall.

use crate::glide::settling;
use crate::plate::ContinuumError;

/// One sample of a trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time.
    pub t: f64,
    /// The centre's height.
    pub d: f64,
    /// The lowest point's height.
    pub gap: f64,
    /// Tilt from the wall plane, degrees.
    pub tilt_deg: f64,
    /// Speed down the wall (along +x).
    pub u_along: f64,
}

/// How a trajectory ended.
#[derive(Debug, Clone, PartialEq)]
pub enum End {
    /// It reached t_end.
    Reached,
    /// The plate's lowest point came within `MIN_GAP` of the wall at this time: the model
    /// (a rigid plate, no repulsion) ends there.
    Wall(f64),
}

/// The gap below which a trajectory stops (the panels cannot resolve the film further).
pub const MIN_GAP: f64 = 0.01;

/// The tilt of the paper's start beside a wall tilted by `alpha_deg`: the plate
/// perpendicular to gravity, the edge ahead raised.
pub fn paper_start_tilt(alpha_deg: f64) -> f64 {
    alpha_deg - 90.0
}

/// The rates (d', theta' in degrees) and the speed along the wall at a state.
fn rates(d: f64, th: f64, alpha_deg: f64, n: usize) -> Result<([f64; 2], f64), ContinuumError> {
    let m = settling(d, th, alpha_deg, n)?;
    Ok(([m.u[1], -m.omega[2].to_degrees()], m.u[0]))
}

fn gap_of(d: f64, th: f64) -> f64 {
    d - th.to_radians().sin().abs()
}

/// Integrates from (d0, tilt0) to `t_end` with step `dt`, a sample every `sample_dt` (a
/// multiple of `dt`), with `n` panels per side. Stops early when the gap falls below
/// `MIN_GAP`.
pub fn integrate(
    alpha_deg: f64,
    d0: f64,
    tilt0_deg: f64,
    (t_end, dt, sample_dt): (f64, f64, f64),
    n: usize,
) -> Result<(Vec<Sample>, End), ContinuumError> {
    for (what, value) in [("t_end", t_end), ("dt", dt), ("sample_dt", sample_dt)] {
        if !(value.is_finite() && value > 0.0) {
            return Err(ContinuumError::NotFinite { what, value });
        }
    }
    let every = (sample_dt / dt).round().max(1.0) as usize;
    let steps = (t_end / dt).round() as usize;
    let (mut d, mut th) = (d0, tilt0_deg);
    let mut out = Vec::new();
    for k in 0..=steps {
        let t = k as f64 * dt;
        let (f1, u) = rates(d, th, alpha_deg, n)?;
        if k % every == 0 || k == steps {
            out.push(Sample { t, d, gap: gap_of(d, th), tilt_deg: th, u_along: u });
        }
        if k == steps {
            break;
        }
        let stage = |a: f64, f: [f64; 2]| (d + a * dt * f[0], th + a * dt * f[1]);
        let at = |(x, y): (f64, f64)| -> Result<[f64; 2], ContinuumError> {
            if gap_of(x, y) <= MIN_GAP {
                return Err(ContinuumError::NotAboveTheWall { gap: gap_of(x, y) });
            }
            Ok(rates(x, y, alpha_deg, n)?.0)
        };
        let step = (|| -> Result<(f64, f64), ContinuumError> {
            let f2 = at(stage(0.5, f1))?;
            let f3 = at(stage(0.5, f2))?;
            let f4 = at(stage(1.0, f3))?;
            Ok((
                d + dt / 6.0 * (f1[0] + 2.0 * f2[0] + 2.0 * f3[0] + f4[0]),
                th + dt / 6.0 * (f1[1] + 2.0 * f2[1] + 2.0 * f3[1] + f4[1]),
            ))
        })();
        match step {
            Ok((nd, nt)) if gap_of(nd, nt) > MIN_GAP => (d, th) = (nd, nt),
            Ok(_) | Err(ContinuumError::NotAboveTheWall { .. }) => return Ok((out, End::Wall(t + dt))),
            Err(e) => return Err(e),
        }
    }
    Ok((out, End::Reached))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_the_papers_start_at_30_degrees_the_plate_turns_toward_its_glide() {
        // 4 x 4 panels, dt = 2, to t = 60: the plate turns from -60 degrees toward the
        // glide's -18.65 and settles toward the wall
        let (s, end) = integrate(30.0, 1.5, paper_start_tilt(30.0), (60.0, 2.0, 10.0), 4).unwrap();
        assert_eq!(end, End::Reached);
        assert_eq!(s.len(), 7);
        assert_eq!((s[0].d, s[0].tilt_deg), (1.5, -60.0));
        assert!((s[0].gap - (1.5 - 60f64.to_radians().sin())).abs() < 1e-12);
        let last = s[6];
        assert!(last.tilt_deg > -60.0 && last.tilt_deg < 0.0, "{last:?}");
        assert!(s.iter().all(|x| x.u_along > 0.0), "it moves down the wall: {s:?}");
        // halving the step changes the state by little (fourth order)
        let (h, _) = integrate(30.0, 1.5, -60.0, (60.0, 1.0, 10.0), 4).unwrap();
        assert!(
            (h[6].d - last.d).abs() < 1e-4 && (h[6].tilt_deg - last.tilt_deg).abs() < 1e-2,
            "{:?} {last:?}",
            h[6]
        );
    }

    #[test]
    fn bad_steps_are_refused() {
        assert!(integrate(30.0, 1.5, -60.0, (60.0, 0.0, 10.0), 4).is_err());
        assert!(integrate(30.0, 1.5, -60.0, (f64::NAN, 1.0, 10.0), 4).is_err());
    }
}
