//! `settle render JOB`: pictures of the sheet in 3D from its stored frames: shaded
//! triangles coloured by height (along gravity, within the sheet) or by bending energy,
//! with a colour bar, the wall as a translucent plane at its tilt, an arrow for gravity and
//! a caption. Drawn as SVG (triangles back to front) and rendered to PNG with resvg, so no
//! system library is needed. Every frame of a job uses one camera: a fixed view direction
//! and scale, following the sheet along the wall (the wall stays where it is in the
//! picture), so numbered frames make a movie. `settle atlas` uses the same drawing for its
//! thumbnails.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Result};
use queue::{FrameRow, Store};
use sheet_core::vec3::{cross, dot, norm};
use sheet_core::{Scene, SceneSpec};

use crate::db::{centre_of, one_job, open_read_only, out_dir, runtime};
use study::fmt;

/// What colours the triangles.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Colour {
    /// Height along gravity relative to the sheet's centre.
    Height,
    /// Bending energy density (per unit rest area).
    Bending,
}

/// `settle render`.
#[derive(clap::Args)]
pub struct RenderArgs {
    /// The job: its id or a hash prefix (6 characters or more).
    pub job: String,
    /// The frame nearest this simulated time (default: the last).
    #[arg(long, conflicts_with = "all")]
    pub t: Option<f64>,
    /// Every frame, as numbered PNGs (frames of a movie).
    #[arg(long)]
    pub all: bool,
    /// What colours the triangles.
    #[arg(long, value_enum, default_value = "height")]
    pub colour: Colour,
    #[command(flatten)]
    pub db: crate::db::DbArg,
    /// Output folder.
    #[arg(long, default_value = "render")]
    pub out: PathBuf,
}

/// The camera: a view from the fluid side of the wall, above and ahead of the sheet.
pub struct Camera {
    right: [f64; 3],
    up: [f64; 3],
    toward: [f64; 3],
    /// Pixels per unit length.
    pub scale: f64,
}

fn unit(a: [f64; 3]) -> [f64; 3] {
    let n = norm(a);
    [a[0] / n, a[1] / n, a[2] / n]
}

impl Camera {
    /// Looks along `toward` with "up" against gravity `g_hat`.
    pub fn new(g_hat: [f64; 3], scale: f64) -> Camera {
        // along the wall (+z), from a little above (against gravity) and from the fluid
        // side (+y): the wall recedes as a plane and the gap to it shows
        let eye = unit([-0.25 * g_hat[0], 0.3 - 0.25 * g_hat[1], 1.0]);
        let toward = [-eye[0], -eye[1], -eye[2]];
        let minus_g = [-g_hat[0], -g_hat[1], -g_hat[2]];
        let right = unit(cross(toward, minus_g));
        let up = cross(right, toward);
        Camera { right, up, toward, scale }
    }

    /// Screen coordinates (x right, y down) and depth of `p`, about `centre`.
    fn project(&self, p: [f64; 3], centre: [f64; 3]) -> (f64, f64, f64) {
        let d = [p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]];
        (self.scale * dot(d, self.right), -self.scale * dot(d, self.up), dot(d, self.toward))
    }
}

/// A colour map from 0 to 1: dark blue, teal, yellow (perceptually ordered, viridis-like).
fn ramp(v: f64) -> [f64; 3] {
    let stops =
        [[0.27, 0.00, 0.33], [0.23, 0.32, 0.55], [0.13, 0.57, 0.55], [0.37, 0.79, 0.38], [0.99, 0.91, 0.14]];
    let v = v.clamp(0.0, 1.0) * (stops.len() - 1) as f64;
    let (k, f) = ((v.floor() as usize).min(stops.len() - 2), v - v.floor().min((stops.len() - 2) as f64));
    std::array::from_fn(|c| stops[k][c] + f * (stops[k + 1][c] - stops[k][c]))
}

fn rgb(c: [f64; 3]) -> String {
    let b = |x: f64| (255.0 * x.clamp(0.0, 1.0)).round() as u8;
    format!("#{:02x}{:02x}{:02x}", b(c[0]), b(c[1]), b(c[2]))
}

/// The values the colour shows, per triangle.
fn values(scene: &Scene, x: &[[f64; 3]], colour: Colour) -> Vec<f64> {
    let tri = &scene.mesh().triangles;
    match colour {
        Colour::Height => {
            let g = scene.g_hat();
            let h: Vec<f64> = x.iter().map(|p| -dot(*p, g)).collect();
            let mean = h.iter().sum::<f64>() / h.len() as f64;
            tri.iter().map(|t| (h[t[0]] + h[t[1]] + h[t[2]]) / 3.0 - mean).collect()
        }
        Colour::Bending => scene.terms().energy_densities(x).1,
    }
}

/// The sheet (and the wall) as SVG elements in a box of `w` x `h` pixels at (`ox`, `oy`),
/// the sheet's centre of mass `centre` at the box's middle; colours scaled to `range`.
#[allow(clippy::too_many_arguments)]
pub fn draw_sheet(
    svg: &mut String,
    scene: &Scene,
    x: &[[f64; 3]],
    cam: &Camera,
    centre: [f64; 3],
    (ox, oy, w, h): (f64, f64, f64, f64),
    colour: Colour,
    range: (f64, f64),
) {
    let (cx, cy) = (ox + w / 2.0, oy + h / 2.0);
    let at = |p: [f64; 3]| {
        let (sx, sy, depth) = cam.project(p, centre);
        (cx + sx, cy + sy, depth)
    };
    let _ = write!(svg, "<g><clipPath id=\"c{ox}_{oy}\"><rect x=\"{ox}\" y=\"{oy}\" width=\"{w}\" height=\"{h}\"/></clipPath><g clip-path=\"url(#c{ox}_{oy})\">");
    if scene.has_wall() {
        // the plane y = 0 around the sheet, translucent, behind it (the camera is on the
        // fluid side)
        let r = 4.0;
        let corners = [[-r, 0.0, -r], [r, 0.0, -r], [r, 0.0, r], [-r, 0.0, r]]
            .map(|c| at([centre[0] + c[0], 0.0, centre[2] + c[2]]));
        let pts: Vec<String> = corners.iter().map(|(a, b, _)| format!("{a:.1},{b:.1}")).collect();
        let _ = write!(svg, "<polygon points=\"{}\" fill=\"#8899aa\" fill-opacity=\"0.3\" stroke=\"#667788\" stroke-width=\"1\"/>", pts.join(" "));
        // grid lines on the wall, one unit apart, for depth
        let base = [centre[0].round(), centre[2].round()];
        for k in -4..=4 {
            let k = k as f64;
            for (a, b) in [
                ([base[0] + k, 0.0, centre[2] - r], [base[0] + k, 0.0, centre[2] + r]),
                ([centre[0] - r, 0.0, base[1] + k], [centre[0] + r, 0.0, base[1] + k]),
            ] {
                let (p, q) = (at(a), at(b));
                let _ = write!(svg, "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#667788\" stroke-opacity=\"0.35\" stroke-width=\"1\"/>", p.0, p.1, q.0, q.1);
            }
        }
    }
    let vals = values(scene, x, colour);
    let light = unit([0.3, 0.8, 0.5]);
    let mut order: Vec<(f64, usize)> = scene
        .mesh()
        .triangles
        .iter()
        .enumerate()
        .map(|(k, t)| ((at(x[t[0]]).2 + at(x[t[1]]).2 + at(x[t[2]]).2) / 3.0, k))
        .collect();
    // farthest first
    order.sort_by(|a, b| b.0.total_cmp(&a.0));
    for (_, k) in order {
        let t = scene.mesh().triangles[k];
        let n = unit(cross(
            [x[t[1]][0] - x[t[0]][0], x[t[1]][1] - x[t[0]][1], x[t[1]][2] - x[t[0]][2]],
            [x[t[2]][0] - x[t[0]][0], x[t[2]][1] - x[t[0]][1], x[t[2]][2] - x[t[0]][2]],
        ));
        let shade = 0.45 + 0.55 * dot(n, light).abs();
        let v = if range.1 > range.0 { (vals[k] - range.0) / (range.1 - range.0) } else { 0.5 };
        let c = ramp(v).map(|c| c * shade);
        let p: Vec<String> = t.iter().map(|&i| at(x[i])).map(|(a, b, _)| format!("{a:.2},{b:.2}")).collect();
        let col = rgb(c);
        let _ = write!(
            svg,
            "<polygon points=\"{}\" fill=\"{col}\" stroke=\"{col}\" stroke-width=\"0.4\"/>",
            p.join(" ")
        );
    }
    svg.push_str("</g></g>");
}

/// One picture of `x`: the sheet, its colour bar, the gravity arrow and the caption.
fn picture(
    scene: &Scene,
    x: &[[f64; 3]],
    cam: &Camera,
    caption: &str,
    colour: Colour,
    range: (f64, f64),
    centre_y: Option<f64>,
) -> String {
    let (w, h) = (800.0, 600.0);
    let mut s = format!("<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\"><rect width=\"100%\" height=\"100%\" fill=\"white\"/>");
    // the camera follows the sheet along the wall; its distance from the wall stays true
    let mut centre = centre_of(x);
    if let Some(y) = centre_y {
        centre[1] = y;
    }
    draw_sheet(&mut s, scene, x, cam, centre, (0.0, 40.0, 680.0, 540.0), colour, range);
    let _ = write!(s, "<text x=\"20\" y=\"28\" font-family=\"sans-serif\" font-size=\"18\">{caption}</text>");
    // gravity arrow, bottom left
    let (gx, gy, _) = cam.project(scene.g_hat(), [0.0; 3]);
    let len = (gx * gx + gy * gy).sqrt().max(1e-9);
    let (ux, uy) = (gx / len, gy / len);
    let (x0, y0) = (60.0, 520.0);
    let (x1, y1) = (x0 + 50.0 * ux, y0 + 50.0 * uy);
    let _ = write!(
        s,
        "<line x1=\"{x0:.1}\" y1=\"{y0:.1}\" x2=\"{x1:.1}\" y2=\"{y1:.1}\" stroke=\"black\" stroke-width=\"3\"/><polygon points=\"{:.1},{:.1} {:.1},{:.1} {:.1},{:.1}\" fill=\"black\"/><text x=\"{:.1}\" y=\"{:.1}\" font-family=\"sans-serif\" font-size=\"14\">g</text>",
        x1 + 10.0 * ux,
        y1 + 10.0 * uy,
        x1 - 6.0 * uy,
        y1 + 6.0 * ux,
        x1 + 6.0 * uy,
        y1 - 6.0 * ux,
        x0 + 12.0,
        y0 - 8.0
    );
    // colour bar
    let (bx, by, bh) = (700.0, 80.0, 360.0);
    for k in 0..60 {
        let v = 1.0 - k as f64 / 59.0;
        let _ = write!(
            s,
            "<rect x=\"{bx}\" y=\"{:.1}\" width=\"24\" height=\"{:.1}\" fill=\"{}\"/>",
            by + bh * k as f64 / 60.0,
            bh / 60.0 + 0.5,
            rgb(ramp(v))
        );
    }
    let what = match colour {
        Colour::Height => "height",
        Colour::Bending => "bending energy",
    };
    let _ = write!(
        s,
        "<text x=\"790\" y=\"{:.1}\" font-family=\"sans-serif\" font-size=\"14\" text-anchor=\"end\">{what}</text><text x=\"{:.1}\" y=\"{:.1}\" font-family=\"sans-serif\" font-size=\"13\">{}</text><text x=\"{:.1}\" y=\"{:.1}\" font-family=\"sans-serif\" font-size=\"13\">{}</text>",
        by - 12.0,
        bx + 30.0,
        by + 10.0,
        sci(range.1),
        bx + 30.0,
        by + bh,
        sci(range.0)
    );
    s.push_str("</svg>");
    s
}

fn sci(v: f64) -> String {
    if v == 0.0 || (1e-2..1e3).contains(&v.abs()) {
        format!("{v:.3}")
    } else {
        format!("{v:.2e}")
    }
}

/// The caption of a frame.
pub fn caption(job: i64, spec: &SceneSpec, t: f64) -> String {
    let mut c = format!("job {job}: E_G = {}", fmt(spec.sheet.e_g));
    if let Some(w) = &spec.wall {
        let _ = write!(c, ", alpha = {}, d0 = {}", fmt(w.alpha_deg), fmt(w.d0));
    } else {
        c.push_str(", free space");
    }
    let _ = write!(c, ", t = {t:.1}");
    c
}

/// The camera's scale for a job: the sheet's size at rest fills about half the picture.
pub fn camera_for(scene: &Scene, pixels: f64) -> Camera {
    Camera::new(scene.g_hat(), pixels / 4.0)
}

/// Renders frames of `job`; returns each PNG's path with its frame's sample index and
/// simulated time.
pub async fn render(
    store: &Store,
    job: i64,
    which: Option<Option<f64>>,
    colour: Colour,
    out: &Path,
) -> Result<Vec<(PathBuf, i64, f64)>> {
    let spec = runner::records::spec_of(&store.job_spec(job).await?)?;
    let frames = store.frames(job).await?;
    if frames.is_empty() {
        bail!("job {job} has no frames (its campaign had snapshot_dt = 0, or it has not run yet)");
    }
    out_dir(out)?;
    let scene = Scene::new(spec.clone(), sheet_core::Exec::serial())?;
    let chosen: Vec<&FrameRow> = match which {
        None => frames.iter().collect(),
        Some(None) => vec![frames.last().expect("not empty")],
        Some(Some(t)) => vec![frame_near(&frames, t, spec.run.t_end, job)?],
    };
    // one colour scale for every frame of the job, so a movie's colours mean one thing
    let range = frames
        .iter()
        .flat_map(|f| values(&scene, &f.positions, colour))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |a, v| (a.0.min(v), a.1.max(v)));
    let cam = camera_for(&scene, 680.0);
    // beside a wall the camera keeps the wall in place while the sheet stays near it, and
    // follows the sheet away from it when it escapes
    let far = frames.iter().map(|f| centre_of(&f.positions)[1]).fold(0.0, f64::max);
    let centre_y = (scene.has_wall() && far < 2.5).then_some(1.0);
    let mut written = Vec::new();
    for f in chosen {
        let svg = picture(&scene, &f.positions, &cam, &caption(job, &spec, f.t), colour, range, centre_y);
        let png = crate::plot::write_png(&svg, &out.join(format!("job-{job}-{:06}.png", f.idx)))?;
        written.push((png, f.idx, f.t));
    }
    Ok(written)
}

/// The stored frame nearest `t`, refusing a `t` that is not a number, negative, beyond
/// the run's t_end, or beyond the frames stored so far by more than half their spacing.
fn frame_near(frames: &[FrameRow], t: f64, t_end: f64, job: i64) -> Result<&FrameRow> {
    let (first, last) = (frames[0].t, frames[frames.len() - 1].t);
    if !t.is_finite() {
        bail!("--t {t}: not a time; job {job}'s frames run from t = {} to {}", fmt(first), fmt(last));
    }
    if t < 0.0 || t > t_end {
        bail!("--t {t}: outside the run (t = 0 to its t_end {})", fmt(t_end));
    }
    let spacing = if frames.len() > 1 { (last - first) / (frames.len() - 1) as f64 } else { 0.0 };
    if t > last + 0.5 * spacing {
        bail!("--t {t}: job {job} has frames up to t = {} so far", fmt(last));
    }
    Ok(frames.iter().min_by(|a, b| (a.t - t).abs().total_cmp(&(b.t - t).abs())).expect("not empty"))
}

pub fn run(args: RenderArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_read_only(&args.db).await?;
        let job = one_job(&store, &args.job).await?;
        let which = if args.all { None } else { Some(args.t) };
        let files = render(&store, job, which, args.colour, &args.out).await?;
        if let (Some(t), [(_, idx, at)]) = (args.t, &files[..]) {
            eprintln!("the frame at t = {} (sample {idx}), the nearest to --t {t}", fmt(*at));
        }
        for (f, _, _) in &files {
            println!("{}", f.display());
        }
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

/// A small picture of the sheet at `x` in the box (`ox`, `oy`, `w`, `h`), coloured by
/// height: the atlas's cells and the report's shapes over time. Near a wall the wall and
/// the sheet are both in view; farther away, the sheet alone.
pub fn thumbnail(svg: &mut String, scene: &Scene, x: &[[f64; 3]], area: (f64, f64, f64, f64)) {
    let cam = camera_for(scene, 120.0 * area.2 / 166.0);
    let mut centre = centre_of(x);
    if scene.has_wall() && centre[1] < 2.0 {
        centre[1] = 1.0;
    }
    let vals = values(scene, x, Colour::Height);
    let (lo, hi) = vals.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, v| (a.0.min(*v), a.1.max(*v)));
    // a flat sheet is one colour, not its rounding noise stretched over the whole ramp
    let half = (0.5 * (hi - lo)).max(0.01);
    let mid = 0.5 * (hi + lo);
    draw_sheet(svg, scene, x, &cam, centre, area, Colour::Height, (mid - half, mid + half));
}
