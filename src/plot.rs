//! `settle plot`: SVG figures regenerated from the database: the phase diagram (one symbol
//! per label), d(t) for the wall runs, and settling velocity and B against E_G for the
//! free-space runs.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{anyhow, Context, Result};
use classify::Phase;
use plotters::prelude::*;
use queue::Store;
use runner::SampleRecord;

use crate::db::{open_read_only, runtime};
use crate::tables::{fmt, labels, Labelled};

/// `settle plot`.
#[derive(clap::Args)]
pub struct PlotArgs {
    /// The job database.
    #[arg(long, default_value = "settle.db")]
    pub db: PathBuf,
    /// Only this campaign's jobs.
    #[arg(long)]
    pub campaign: Option<String>,
    /// Output directory.
    #[arg(long, default_value = "figures")]
    pub out: PathBuf,
}

/// The colour of a label in every figure.
fn color(p: Phase) -> RGBColor {
    match p {
        Phase::Depositing | Phase::ConcaveTaco => RGBColor(200, 30, 30),
        Phase::Sliding | Phase::ConvexTaco => RGBColor(30, 90, 200),
        Phase::Rolling | Phase::Complex => RGBColor(150, 80, 200),
        Phase::Trapped | Phase::Bowl => RGBColor(240, 140, 20),
        Phase::Escaping => RGBColor(30, 150, 60),
        Phase::Flat => RGBColor(120, 120, 120),
        Phase::Undetermined => RGBColor(0, 0, 0),
    }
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

/// Renders an SVG file to a PNG beside it.
fn png_of(svg: &Path) -> Result<PathBuf> {
    use resvg::{tiny_skia, usvg};
    let data = std::fs::read(svg).with_context(|| format!("cannot read {}", svg.display()))?;
    let mut opt = usvg::Options::default();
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
    let tree = usvg::Tree::from_data(&data, &opt).map_err(e)?;
    let size = tree.size().to_int_size();
    let mut pixmap =
        tiny_skia::Pixmap::new(size.width(), size.height()).context("cannot allocate the PNG")?;
    pixmap.fill(tiny_skia::Color::WHITE);
    resvg::render(&tree, tiny_skia::Transform::default(), &mut pixmap.as_mut());
    let png = svg.with_extension("png");
    pixmap.save_png(&png).map_err(e)?;
    Ok(png)
}

/// Writes the figures that the database's runs allow (SVG, and PNG beside each); returns
/// the SVG paths.
pub async fn figures(store: &Store, campaign: Option<&str>, out: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let labels = labels(store, campaign).await?;
    let wall: Vec<&Labelled> = labels.iter().filter(|l| l.is_wall()).collect();
    let free: Vec<&Labelled> = labels.iter().filter(|l| !l.is_wall()).collect();
    let mut written = Vec::new();
    if let Some(path) = phase_diagram(&wall, out)? {
        written.push(path);
    }
    if !wall.is_empty() {
        let mut curves = Vec::new();
        for l in &wall {
            let xy: Vec<(f64, f64)> = store
                .samples(l.job)
                .await?
                .iter()
                .map(|s| SampleRecord::from_json(&s.data, l.job, s.idx))
                .collect::<Result<Vec<_>, _>>()?
                .into_iter()
                .filter_map(|r| Some((r.t, r.d?)))
                .collect();
            curves.push((l.phase, xy));
        }
        if let Some(path) = d_of_t(&curves, out)? {
            written.push(path);
        }
    }
    if let Some(path) = free_space(&free, out)? {
        written.push(path);
    }
    for svg in &written {
        png_of(svg)?;
    }
    Ok(written)
}

/// Draws `p` with the symbol of its label (one symbol and colour per label).
type PhaseChart<'a, 'b> = ChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::combinators::LogCoord<f64>>,
>;

fn marker<'a>(chart: &mut PhaseChart<'a, 'a>, phase: Phase, pts: Vec<(f64, f64)>) -> Result<()> {
    let c = color(phase);
    macro_rules! series {
        ($make:expr) => {
            chart
                .draw_series(pts.iter().map(|&p| $make(p)))
                .map_err(e)?
                .label(phase.as_str())
                .legend(move |(x, y)| $make((x, y)))
        };
    }
    match phase {
        Phase::Sliding => series!(|p| TriangleMarker::new(p, 8, c.filled())),
        Phase::Rolling => series!(|p| Cross::new(p, 7, c.stroke_width(2))),
        Phase::Trapped => series!(|p| EmptyElement::at(p) + Rectangle::new([(-6, -6), (6, 6)], c.filled())),
        Phase::Escaping => series!(|p| Circle::new(p, 7, c.stroke_width(2))),
        Phase::Undetermined => series!(|p| EmptyElement::at(p) + Cross::new((0, 0), 5, c.stroke_width(2))),
        _ => series!(|p| Circle::new(p, 7, c.filled())),
    };
    Ok(())
}

/// The phase diagram: E_G (log) against the wall tilt; the d0 values of a cell side by
/// side, their offsets and the axis ranges taken from the data.
fn phase_diagram(wall: &[&Labelled], out: &Path) -> Result<Option<PathBuf>> {
    let Some((lo, hi)) = span(wall.iter().filter_map(|l| l.param(sweep::axis::E_G)), true) else {
        return Ok(None);
    };
    let alphas: Vec<f64> = {
        let set: BTreeSet<i64> = wall
            .iter()
            .filter_map(|l| l.param(sweep::axis::ALPHA_DEG))
            .map(|a| (a * 1e6).round() as i64)
            .collect();
        set.into_iter().map(|a| a as f64 / 1e6).collect()
    };
    let d0s: Vec<f64> = {
        let set: BTreeSet<i64> =
            wall.iter().filter_map(|l| l.param(sweep::axis::D0)).map(|d| (d * 1e6).round() as i64).collect();
        set.into_iter().map(|d| d as f64 / 1e6).collect()
    };
    // the tilts' smallest spacing sets the room for the d0 offsets
    let gap = alphas.windows(2).map(|w| w[1] - w[0]).fold(f64::INFINITY, f64::min);
    let gap = if gap.is_finite() { gap } else { 10.0 };
    let step = if d0s.len() > 1 { 0.4 * gap / (d0s.len() - 1) as f64 } else { 0.0 };
    let offset = |d0: Option<f64>| {
        let i = d0.and_then(|d| d0s.iter().position(|x| (x - d).abs() < 1e-9)).unwrap_or(0) as f64;
        (i - (d0s.len().max(1) - 1) as f64 / 2.0) * step
    };
    let (xlo, xhi) = (alphas[0] - 0.5 * gap, alphas[alphas.len() - 1] + 0.5 * gap);
    let path = out.join("phase-diagram.svg");
    {
        let root = SVGBackend::new(&path, (800, 600)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let mut chart = ChartBuilder::on(&root)
            .caption("phase diagram beside a tilted wall", ("sans-serif", 22))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(xlo..xhi, (lo..hi).log_scale())
            .map_err(e)?;
        let desc = if d0s.len() > 1 {
            format!(
                "wall tilt alpha [deg] (side by side, left to right: d0 = {})",
                d0s.iter().map(|d| fmt(*d)).collect::<Vec<_>>().join(", ")
            )
        } else {
            "wall tilt alpha [deg]".to_string()
        };
        chart.configure_mesh().x_desc(desc).y_desc("E_G").draw().map_err(e)?;
        for phase in Phase::ALL.into_iter().filter(|p| p.is_wall()) {
            let pts: Vec<(f64, f64)> = wall
                .iter()
                .filter(|l| l.phase == phase)
                .filter_map(|l| {
                    Some((
                        l.param(sweep::axis::ALPHA_DEG)? + offset(l.param(sweep::axis::D0)),
                        l.param(sweep::axis::E_G)?,
                    ))
                })
                .collect();
            if !pts.is_empty() {
                marker(&mut chart, phase, pts)?;
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(e)?;
        root.present().map_err(e)?;
    }
    Ok(Some(path))
}

/// d(t) of every wall run, coloured by label, one legend entry per label.
fn d_of_t(curves: &[(Phase, Vec<(f64, f64)>)], out: &Path) -> Result<Option<PathBuf>> {
    let (Some((_, t_max)), Some((_, d_max))) = (
        span(curves.iter().flat_map(|c| c.1.iter().map(|p| p.0)), false),
        span(curves.iter().flat_map(|c| c.1.iter().map(|p| p.1)), false),
    ) else {
        return Ok(None);
    };
    let path = out.join("d-of-t.svg");
    {
        let root = SVGBackend::new(&path, (900, 600)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("wall-normal distance d(t) of {} runs, coloured by label", curves.len()),
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_max, 0.0..d_max)
            .map_err(e)?;
        chart.configure_mesh().x_desc("t").y_desc("d").draw().map_err(e)?;
        let mut named = BTreeSet::new();
        for (phase, xy) in curves {
            let c = color(*phase);
            let series =
                chart.draw_series(LineSeries::new(xy.iter().copied(), c.stroke_width(2))).map_err(e)?;
            if named.insert(*phase) {
                let n = curves.iter().filter(|x| x.0 == *phase).count();
                series.label(format!("{phase} ({n})")).legend(move |(x, y)| {
                    PathElement::new(vec![(x - 10, y), (x + 10, y)], c.stroke_width(2))
                });
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(e)?;
        root.present().map_err(e)?;
    }
    Ok(Some(path))
}

/// Terminal settling velocity and final B against E_G of the free-space runs.
fn free_space(free: &[&Labelled], out: &Path) -> Result<Option<PathBuf>> {
    let pts: Vec<(f64, f64, f64, Phase)> = free
        .iter()
        .filter_map(|l| {
            Some((
                l.param(sweep::axis::E_G)?,
                l.metric(classify::metric::V_TERMINAL)?,
                l.metric(classify::metric::B_FINAL)?,
                l.phase,
            ))
        })
        .collect();
    let Some((lo, hi)) = span(pts.iter().map(|p| p.0), true) else {
        return Ok(None);
    };
    let path = out.join("free-space.svg");
    {
        let root = SVGBackend::new(&path, (900, 800)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let panels = root.split_evenly((2, 1));
        for (k, panel) in panels.iter().enumerate() {
            let y = |p: &(f64, f64, f64, Phase)| if k == 0 { p.1 } else { p.2 };
            let Some((ylo, yhi)) = span(pts.iter().map(y), false) else { continue };
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    if k == 0 { "terminal settling velocity" } else { "final wrinkling B" },
                    ("sans-serif", 20),
                )
                .margin(15)
                .x_label_area_size(40)
                .y_label_area_size(70)
                .build_cartesian_2d((lo..hi).log_scale(), ylo..yhi)
                .map_err(e)?;
            chart
                .configure_mesh()
                .x_desc("E_G")
                .y_desc(if k == 0 { "v_sed" } else { "B" })
                .draw()
                .map_err(e)?;
            for phase in Phase::ALL {
                let mine: Vec<_> = pts.iter().filter(|p| p.3 == phase).collect();
                if mine.is_empty() {
                    continue;
                }
                let c = color(phase);
                chart
                    .draw_series(mine.iter().map(|p| Circle::new((p.0, y(p)), 6, c.filled())))
                    .map_err(e)?
                    .label(phase.as_str())
                    .legend(move |(x, y)| Circle::new((x, y), 5, c.filled()));
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(e)?;
        }
        root.present().map_err(e)?;
    }
    Ok(Some(path))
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
