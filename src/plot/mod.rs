//! `settle plot`: SVG figures regenerated from the database: the phase diagram (one symbol
//! per label), d(t) for the wall runs, and settling velocity and B against E_G for the
//! free-space runs.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{anyhow, Context, Result};
use classify::Phase;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use queue::Store;
use study::{GridKey, Labelled};

use crate::db::{open_read_only, runtime};
use study::fmt;

mod digest;
mod figures;
mod free;
mod map;
use digest::Diagram;
pub use digest::Digest;
use figures::{d_of_t, free_space, phase_diagram};
use free::{FreeRuns, FREE_PER_E_G};
pub use map::map_svg;

/// `settle plot`.
#[derive(clap::Args)]
pub struct PlotArgs {
    #[command(flatten)]
    pub db: crate::db::DbArg,
    /// Only this campaign's jobs.
    #[arg(long)]
    pub campaign: Option<String>,
    /// Output directory.
    #[arg(long, default_value = "figures")]
    pub out: PathBuf,
}

/// The colour of a label in every figure.
/// The one phase palette (figures, atlas, report): a wall phase and the free-space
/// conformation drawn beside it share a colour.
pub fn phase_rgb(p: Phase) -> (u8, u8, u8) {
    match p {
        Phase::Depositing | Phase::ConcaveTaco => (200, 30, 30),
        Phase::Sliding | Phase::ConvexTaco => (30, 90, 200),
        Phase::Rolling | Phase::Complex => (150, 80, 200),
        Phase::Trapped | Phase::Bowl => (240, 140, 20),
        Phase::Escaping => (30, 150, 60),
        Phase::Flat => (120, 120, 120),
        Phase::Undetermined => (0, 0, 0),
    }
}

/// A phase's colour as HTML writes it (`#c81e1e`).
pub fn phase_hex(p: Phase) -> String {
    let (r, g, b) = phase_rgb(p);
    format!("#{r:02x}{g:02x}{b:02x}")
}

fn color(p: Phase) -> RGBColor {
    let (r, g, b) = phase_rgb(p);
    RGBColor(r, g, b)
}

fn e(err: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("plot: {err}")
}

/// A range that contains every finite value of `v`, padded; `None` when there is none.
/// A single value gets a range around it (a log axis needs positive ends).
fn span(v: impl IntoIterator<Item = f64>, log: bool) -> Option<(f64, f64)> {
    let (lo, hi) = v
        .into_iter()
        .filter(|x| x.is_finite() && (!log || *x > 0.0))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |a, x| (a.0.min(x), a.1.max(x)));
    if lo > hi {
        return None;
    }
    Some(if log {
        (lo / 1.5, hi * 1.5)
    } else {
        let pad = 0.1 * (hi - lo).max(1e-3 * hi.abs().max(1.0));
        (lo - pad, hi + pad)
    })
}

/// The SVG renderer's options, with the system's fonts loaded once.
fn svg_options() -> &'static resvg::usvg::Options<'static> {
    static OPTIONS: std::sync::OnceLock<resvg::usvg::Options<'static>> = std::sync::OnceLock::new();
    OPTIONS.get_or_init(|| {
        let mut opt = resvg::usvg::Options::default();
        let db = opt.fontdb_mut();
        db.load_system_fonts();
        // plotters writes the generic "sans-serif"; map it to a font that is there
        let family = db
            .faces()
            .find(|f| f.families.iter().any(|(name, _)| name.contains("Sans")))
            .map(|face| face.families[0].0.clone());
        if let Some(family) = family {
            db.set_sans_serif_family(family);
        }
        opt
    })
}

/// Renders SVG text to PNG bytes (on white).
pub fn png_bytes(svg: &[u8]) -> Result<Vec<u8>> {
    use resvg::{tiny_skia, usvg};
    let tree = usvg::Tree::from_data(svg, svg_options()).map_err(e)?;
    let size = tree.size().to_int_size();
    let mut pixmap =
        tiny_skia::Pixmap::new(size.width(), size.height()).context("cannot allocate the PNG")?;
    pixmap.fill(tiny_skia::Color::WHITE);
    resvg::render(&tree, tiny_skia::Transform::default(), &mut pixmap.as_mut());
    pixmap.encode_png().map_err(e)
}

/// Renders an SVG file to a PNG beside it (through a temporary name of its own).
pub fn png_of(svg: &Path) -> Result<PathBuf> {
    let data = std::fs::read(svg).with_context(|| format!("cannot read {}", svg.display()))?;
    let png = svg.with_extension("png");
    crate::db::write_bytes_atomic(&png, &png_bytes(&data)?)?;
    Ok(png)
}

/// Renders SVG text to the PNG `png` (no SVG file written).
pub fn write_png(svg: &str, png: &Path) -> Result<PathBuf> {
    crate::db::write_bytes_atomic(png, &png_bytes(svg.as_bytes())?)?;
    Ok(png.to_path_buf())
}

/// A figure: its file stem and its SVG text.
pub type Figure = (&'static str, String);

/// The most runs d(t) draws.
const D_OF_T_RUNS: usize = 300;

/// The figures that a digest of labels allows ([`Digest::read`]: a campaign's, or the
/// store's, folded a page at a time; [`Digest::of`]: labels already read), as SVG text
/// (nothing written); the samples of the d(t) runs read one run at a time.
pub async fn figure_svgs(store: &Store, digest: &Digest) -> Result<Vec<Figure>> {
    let mut made = Vec::new();
    made.extend(phase_diagram(&digest.wall, "phase diagram beside a tilted wall")?);
    if !digest.wall.is_empty() {
        // d(t) of every run up to D_OF_T_RUNS, beyond that of as many places' first runs
        // evenly through the places (each run's samples are read: the cost stays bounded)
        let mut curves = Vec::new();
        for (job, phase, e_g) in digest.wall.curve_runs() {
            let xy: Vec<(f64, f64)> = runner::label::samples_of(store, job)
                .await?
                .into_iter()
                .filter_map(|r| Some((r.t, r.d?)))
                .collect();
            curves.push((phase, e_g, xy));
        }
        made.extend(d_of_t(&curves)?);
    }
    made.extend(free_space(&digest.free)?);
    Ok(made)
}

/// Writes figures (SVG, and PNG beside each) into `out`; returns the SVG paths.
pub fn write_figures(figures: &[Figure], out: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    use rayon::prelude::*;
    figures
        .par_iter()
        .map(|(stem, svg)| {
            let path = out.join(format!("{stem}.svg"));
            crate::db::write_atomic(&path, svg)?;
            png_of(&path)?;
            Ok(path)
        })
        .collect()
}

/// Draws and writes the figures of a campaign's labels (or of the whole store's) into
/// `out`; returns the SVG paths.
pub async fn figures(store: &Store, campaign: Option<&str>, out: &Path) -> Result<Vec<PathBuf>> {
    write_figures(&figure_svgs(store, &Digest::read(store, campaign).await?).await?, out)
}

/// Width of the legend panel at the right of every figure: a legend inside the plot
/// covered data points.
const LEGEND_W: u32 = 190;

/// A ring around a phase-diagram marker: what the label's resolution or certification
/// says (a certified label has none).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Ring {
    /// Some variant of `settle study certify` moved it: a grey circle.
    Fragile,
    /// Below the resolution near the wall: a black square.
    UnderResolved,
}

impl Ring {
    fn word(self) -> &'static str {
        match self {
            Ring::Fragile => "fragile",
            Ring::UnderResolved => "under-resolved",
        }
    }
}

/// The rings of a diagram's labels, by job.
pub type Rings = BTreeMap<i64, Ring>;

/// The phase diagram of `wall` with the rings given by job (`settle study certify`'s
/// figure); the labels without a ring get none.
pub fn ringed_phase_diagram(wall: &[&Labelled], rings: &Rings, caption: &str) -> Result<Option<Figure>> {
    let mut d = Diagram::default();
    for l in wall {
        d.add(l, rings.get(&l.job).copied());
    }
    phase_diagram(&d, caption)
}

fn draw_ring<DB: DrawingBackend, CT: CoordTranslate>(
    area: &DrawingArea<DB, CT>,
    ring: Ring,
    at: CT::From,
) -> Result<()>
where
    CT::From: Clone,
{
    let r = match ring {
        Ring::Fragile => area.draw(&Circle::new(at, 12, RGBColor(120, 120, 120).stroke_width(2))),
        Ring::UnderResolved => {
            area.draw(&(EmptyElement::at(at) + Rectangle::new([(-12, -12), (12, 12)], BLACK.stroke_width(2))))
        }
    };
    r.map_err(e)
}

/// What a legend entry shows.
enum Glyph {
    /// The marker of a label in the phase diagram.
    Marker(Phase),
    /// A ring around a marker.
    Ring(Ring),
    /// A filled dot of a colour.
    Dot(RGBColor),
    /// A line of a colour (curves).
    Line(RGBColor),
    /// Nothing (a spacer row).
    None,
}

/// `c` blended towards white: `depth` 1 is `c` itself, 0 is a pale tint of it.
fn shade(c: RGBColor, depth: f64) -> RGBColor {
    let w = 0.7 * (1.0 - depth.clamp(0.0, 1.0));
    let mix = |v: u8| (v as f64 + (255.0 - v as f64) * w).round() as u8;
    RGBColor(mix(c.0), mix(c.1), mix(c.2))
}

/// Draws the symbol of a label at `at`: one symbol and colour per label, the same in the
/// plot and in its legend.
fn draw_marker<DB: DrawingBackend, CT: CoordTranslate>(
    area: &DrawingArea<DB, CT>,
    phase: Phase,
    at: CT::From,
) -> Result<()>
where
    CT::From: Clone,
{
    let c = color(phase);
    let r = match phase {
        Phase::Sliding => area.draw(&TriangleMarker::new(at, 8, c.filled())),
        Phase::Rolling => area.draw(&Cross::new(at, 7, c.stroke_width(2))),
        Phase::Trapped => area.draw(&(EmptyElement::at(at) + Rectangle::new([(-6, -6), (6, 6)], c.filled()))),
        Phase::Escaping => area.draw(&Circle::new(at, 7, c.stroke_width(2))),
        Phase::Undetermined => area.draw(&(EmptyElement::at(at) + Cross::new((0, 0), 5, c.stroke_width(2)))),
        _ => area.draw(&Circle::new(at, 7, c.filled())),
    };
    r.map_err(e)
}

/// Splits a figure into the plot and the legend panel at its right.
fn with_legend_panel<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
) -> (DrawingArea<DB, plotters::coord::Shift>, DrawingArea<DB, plotters::coord::Shift>) {
    let w = root.dim_in_pixel().0;
    root.split_horizontally(w.saturating_sub(LEGEND_W))
}

/// Draws the legend (a title and one row per entry) in its panel.
fn legend<DB: DrawingBackend>(
    panel: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    entries: &[(String, Glyph)],
) -> Result<()> {
    let text = ("sans-serif", 15).into_font();
    let top = 70;
    panel
        .draw(&Text::new(title.to_string(), (10, top - 28), text.clone().style(FontStyle::Bold)))
        .map_err(e)?;
    for (k, (label, glyph)) in entries.iter().enumerate() {
        let y = top + 24 * k as i32;
        match glyph {
            Glyph::Marker(p) => draw_marker(panel, *p, (22, y))?,
            Glyph::Ring(r) => draw_ring(panel, *r, (22, y))?,
            Glyph::Dot(c) => panel.draw(&Circle::new((22, y), 6, c.filled())).map_err(e)?,
            Glyph::Line(c) => {
                panel.draw(&PathElement::new(vec![(10, y), (34, y)], c.stroke_width(3))).map_err(e)?
            }
            Glyph::None => {}
        }
        panel.draw(&Text::new(label.clone(), (44, y - 8), text.clone())).map_err(e)?;
    }
    Ok(())
}

/// The most distinct values an axis labels one by one (the swept E_G values, as the
/// paper's axes show them); with more, the axis's own ticks.
const FEW_VALUES: usize = 16;

/// Which of the positions `px` (increasing, in pixels) to mark so that marks are at least
/// `gap` apart: the first, then each one far enough from the last kept; the last position
/// replaces the one before it when that is too close, so both ends of the axis show.
fn spaced(px: &[f64], gap: f64) -> Vec<usize> {
    let mut kept: Vec<usize> = Vec::new();
    for (i, x) in px.iter().enumerate() {
        if kept.last().is_none_or(|&k| x - px[k] >= gap) {
            kept.push(i);
        }
    }
    if let (Some(&last), Some(end)) = (kept.last(), px.len().checked_sub(1)) {
        if last != end && kept.len() > 1 {
            kept.pop();
            kept.push(end);
        }
    }
    kept
}

/// A tick label of a log axis: 1, 2, 5, 10, 20, ... as written, others left out (the
/// default labels every minor tick, which crowds the axis with "10.0"-style labels).
fn log_tick(v: &f64) -> String {
    let m = v / 10f64.powf(v.log10().floor());
    if [1.0, 2.0, 5.0].iter().any(|k| (m - k).abs() < 1e-6) || (m - 10.0).abs() < 1e-6 {
        fmt(*v)
    } else {
        String::new()
    }
}

pub fn plot(args: PlotArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_read_only(&args.db).await?;
        crate::db::known_campaign(&store, args.campaign.as_deref()).await?;
        let files = figures(&store, args.campaign.as_deref(), &args.out).await?;
        if files.is_empty() {
            println!("no figures: no labelled run has a value to plot (run `settle classify` after the campaign; undetermined runs have no metrics)");
        }
        for f in files {
            println!("{}", f.display());
        }
        store.close().await;
        Ok(ExitCode::SUCCESS)
    })
}

/// A label of the run `job` with the parameters `params` (a test's run).
#[cfg(test)]
pub(crate) fn test_label(job: i64, params: &[(&str, f64)], phase: Phase, metrics: &str) -> Labelled {
    let params = params.iter().map(|&(k, v)| (k.to_string(), v)).collect();
    Labelled { job, params, phase, metrics: study::Metrics::parse(metrics).expect("metrics") }
}

#[cfg(test)]
mod tests {
    use super::spaced;

    /// 100 tilts across 600 px (6 px apart): labels 44 px apart, both ends kept; few tilts:
    /// every one.
    #[test]
    fn tick_labels_of_a_dense_axis_are_thinned_to_a_label_width() {
        let dense: Vec<f64> = (0..100).map(|i| 80.0 + 6.0 * f64::from(i)).collect();
        let kept = spaced(&dense, 44.0);
        assert_eq!(kept.first(), Some(&0));
        assert_eq!(kept.last(), Some(&99));
        assert!(kept.windows(2).all(|w| dense[w[1]] - dense[w[0]] >= 44.0), "{kept:?}");
        assert!(kept.len() >= 12 && kept.len() <= 14, "{} labels", kept.len());
        let few = [100.0, 250.0, 400.0, 550.0];
        assert_eq!(spaced(&few, 44.0), vec![0, 1, 2, 3]);
        assert_eq!(spaced(&[], 44.0), Vec::<usize>::new());
        assert_eq!(spaced(&[5.0], 44.0), vec![0]);
    }
}
