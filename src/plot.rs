//! `settle plot`: SVG figures regenerated from the database: the phase diagram (one symbol
//! per label), d(t) for the wall runs, and settling velocity and B against E_G for the
//! free-space runs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{anyhow, Context, Result};
use classify::CLASSIFIER_VERSION;
use plotters::prelude::*;
use queue::Store;
use serde_json::Value;

use crate::campaign::runtime;
use crate::classify_cmd::rows;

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

const LABELS: [(&str, RGBColor); 11] = [
    ("depositing", RGBColor(200, 30, 30)),
    ("sliding", RGBColor(30, 90, 200)),
    ("rolling", RGBColor(150, 80, 200)),
    ("trapped", RGBColor(240, 140, 20)),
    ("escaping", RGBColor(30, 150, 60)),
    ("flat", RGBColor(120, 120, 120)),
    ("convex taco", RGBColor(30, 90, 200)),
    ("concave taco", RGBColor(200, 30, 30)),
    ("bowl", RGBColor(240, 140, 20)),
    ("complex", RGBColor(150, 80, 200)),
    ("undetermined", RGBColor(0, 0, 0)),
];

fn color(label: &str) -> RGBColor {
    LABELS.iter().find(|l| l.0 == label).map_or(BLACK, |l| l.1)
}

fn e(err: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("plot: {err}")
}

fn filter(campaign: Option<&str>) -> String {
    campaign.map_or(String::new(), |c| format!("AND jp.campaign = '{}'", c.replace('\'', "''")))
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
    let f = filter(campaign);
    let labels = rows(
        store,
        &format!(
            "SELECT jp.job_id, jp.e_g, jp.alpha_deg, jp.d0, l.label, l.metrics FROM labels l JOIN job_params jp ON jp.job_id = l.job_id
             WHERE l.classifier_version = {CLASSIFIER_VERSION} {f} ORDER BY jp.e_g, jp.alpha_deg, jp.d0"
        ),
    )
    .await?;
    let num = |r: &BTreeMap<String, Value>, k: &str| r.get(k).and_then(Value::as_f64);
    let wall: Vec<_> = labels.iter().filter(|r| num(r, "alpha_deg").is_some()).collect();
    let free: Vec<_> = labels.iter().filter(|r| num(r, "alpha_deg").is_none()).collect();
    let mut written = Vec::new();
    if !wall.is_empty() {
        // phase diagram
        let path = out.join("phase-diagram.svg");
        {
            let root = SVGBackend::new(&path, (800, 600)).into_drawing_area();
            root.fill(&WHITE).map_err(e)?;
            let egs: Vec<f64> = wall.iter().filter_map(|r| num(r, "e_g")).collect();
            let (lo, hi) = egs.iter().fold((f64::MAX, f64::MIN), |a, v| (a.0.min(*v), a.1.max(*v)));
            let mut chart = ChartBuilder::on(&root)
                .caption("phase diagram beside a tilted wall", ("sans-serif", 22))
                .margin(15)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(-5.0f64..95.0, (lo / 1.5..hi * 1.5).log_scale())
                .map_err(e)?;
            chart
                .configure_mesh()
                .x_desc("wall tilt alpha [deg] (of each pair: left d0 = 1.5, right d0 = 3)")
                .y_desc("E_G")
                .draw()
                .map_err(e)?;
            for (name, c) in LABELS.iter().take(5).chain(LABELS.iter().skip(10)) {
                let pts: Vec<(f64, f64)> = wall
                    .iter()
                    .filter(|r| r["label"].as_str() == Some(name))
                    .filter_map(|r| {
                        let shift = if num(r, "d0").unwrap_or(1.5) > 2.0 { 2.0 } else { -2.0 };
                        Some((num(r, "alpha_deg")? + shift, num(r, "e_g")?))
                    })
                    .collect();
                if pts.is_empty() {
                    continue;
                }
                // one symbol (and colour) per label
                let c = *c;
                macro_rules! series {
                    ($make:expr) => {
                        chart
                            .draw_series(pts.iter().map(|&p| $make(p)))
                            .map_err(e)?
                            .label(*name)
                            .legend(move |(x, y)| $make((x, y)))
                    };
                }
                match *name {
                    "sliding" => series!(|p| TriangleMarker::new(p, 8, c.filled())),
                    "rolling" => series!(|p| Cross::new(p, 7, c.stroke_width(2))),
                    "trapped" => {
                        series!(|p| EmptyElement::at(p) + Rectangle::new([(-6, -6), (6, 6)], c.filled()))
                    }
                    "escaping" => series!(|p| Circle::new(p, 7, c.stroke_width(2))),
                    "undetermined" => series!(|p| Circle::new(p, 3, c.filled())),
                    _ => series!(|p| Circle::new(p, 7, c.filled())),
                };
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(e)?;
            root.present().map_err(e)?;
        }
        written.push(path);
        // d(t) curves
        let path = out.join("d-of-t.svg");
        {
            let mut curves = Vec::new();
            for r in &wall {
                let id = r["job_id"].as_i64().unwrap_or(0);
                let pts =
                    rows(store, &format!("SELECT t, d FROM series WHERE job_id = {id} ORDER BY idx")).await?;
                let xy: Vec<(f64, f64)> =
                    pts.iter().filter_map(|p| Some((num(p, "t")?, num(p, "d")?))).collect();
                curves.push((
                    r["label"].as_str().unwrap_or("").to_string(),
                    num(r, "e_g"),
                    num(r, "alpha_deg"),
                    xy,
                ));
            }
            let t_max = curves.iter().flat_map(|c| c.3.iter().map(|p| p.0)).fold(1.0, f64::max);
            let d_max = curves.iter().flat_map(|c| c.3.iter().map(|p| p.1)).fold(1.0, f64::max);
            let root = SVGBackend::new(&path, (900, 600)).into_drawing_area();
            root.fill(&WHITE).map_err(e)?;
            let mut chart = ChartBuilder::on(&root)
                .caption("wall-normal distance d(t), coloured by label", ("sans-serif", 22))
                .margin(15)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..t_max, 0.0..d_max * 1.05)
                .map_err(e)?;
            chart.configure_mesh().x_desc("t").y_desc("d").draw().map_err(e)?;
            for (label, eg, alpha, xy) in curves {
                let c = color(&label);
                chart
                    .draw_series(LineSeries::new(xy, c.stroke_width(2)))
                    .map_err(e)?
                    .label(format!(
                        "E_G = {}, alpha = {}: {label}",
                        eg.unwrap_or(f64::NAN),
                        alpha.unwrap_or(f64::NAN)
                    ))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x - 10, y), (x + 10, y)], c.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(e)?;
            root.present().map_err(e)?;
        }
        written.push(path);
    }
    if !free.is_empty() {
        let path = out.join("free-space.svg");
        {
            let pts: Vec<(f64, f64, f64, String)> = free
                .iter()
                .filter_map(|r| {
                    let m: Value = serde_json::from_str(r["metrics"].as_str()?).ok()?;
                    Some((
                        num(r, "e_g")?,
                        m["v_terminal"].as_f64()?,
                        m["b"].as_f64()?,
                        r["label"].as_str()?.to_string(),
                    ))
                })
                .collect();
            let (lo, hi) = pts.iter().fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.0), a.1.max(p.0)));
            let root = SVGBackend::new(&path, (900, 800)).into_drawing_area();
            root.fill(&WHITE).map_err(e)?;
            let panels = root.split_evenly((2, 1));
            for (k, panel) in panels.iter().enumerate() {
                let ys: Vec<f64> = pts.iter().map(|p| if k == 0 { p.1 } else { p.2 }).collect();
                let (ylo, yhi) = ys.iter().fold((f64::MAX, f64::MIN), |a, v| (a.0.min(*v), a.1.max(*v)));
                let pad = 0.1 * (yhi - ylo).max(1e-3);
                let mut chart = ChartBuilder::on(panel)
                    .caption(
                        if k == 0 { "terminal settling velocity" } else { "final wrinkling B" },
                        ("sans-serif", 20),
                    )
                    .margin(15)
                    .x_label_area_size(40)
                    .y_label_area_size(70)
                    .build_cartesian_2d((lo / 1.5..hi * 1.5).log_scale(), ylo - pad..yhi + pad)
                    .map_err(e)?;
                chart
                    .configure_mesh()
                    .x_desc("E_G")
                    .y_desc(if k == 0 { "v_sed" } else { "B" })
                    .draw()
                    .map_err(e)?;
                chart
                    .draw_series(
                        pts.iter().map(|p| {
                            Circle::new((p.0, if k == 0 { p.1 } else { p.2 }), 6, color(&p.3).filled())
                        }),
                    )
                    .map_err(e)?;
            }
            root.present().map_err(e)?;
        }
        written.push(path);
    }
    for svg in &written {
        png_of(svg)?;
    }
    Ok(written)
}

pub fn plot(args: PlotArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = Store::open_existing(&args.db).await?;
        let files = figures(&store, args.campaign.as_deref(), &args.out).await?;
        if files.is_empty() {
            println!("no labelled runs to plot (run `settle classify` first)");
        }
        for f in files {
            println!("{}", f.display());
        }
        Ok(ExitCode::SUCCESS)
    })
}
