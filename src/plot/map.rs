//! The figure of a map: for each slice, the labels as coloured regions (each triangle's
//! corner region in its corner's colour, so that region borders are the boundaries),
//! the boundaries as lines, and the points run as dots (ringed where their seeds
//! disagree).

use super::*;
use study::map::{Map, Slice};

/// The map's figure, a panel per slice side by side, as SVG text.
pub fn map_svg(map: &Map, slices: &[Slice], caption: &str) -> Result<String> {
    let mut svg = String::new();
    {
        let w = 120 + 620 * slices.len().max(1) as u32;
        let root = SVGBackend::with_string(&mut svg, (w + LEGEND_W, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let (plot, side) = with_legend_panel(&root);
        let plot = plot.titled(caption, ("sans-serif", 22)).map_err(e)?;
        let panels = plot.split_evenly((1, slices.len().max(1)));
        let mut seen: BTreeSet<usize> = BTreeSet::new();
        for (sl, panel) in slices.iter().zip(&panels) {
            draw_slice(map, sl, panel)?;
            seen.extend(
                sl.vertices.iter().map(|v| Phase::ALL.iter().position(|p| *p == v.phase).unwrap_or(0)),
            );
        }
        let mut entries: Vec<(String, Glyph)> =
            seen.into_iter().map(|i| (Phase::ALL[i].to_string(), Glyph::Dot(color(Phase::ALL[i])))).collect();
        entries.push(("boundary".into(), Glyph::Line(BLACK)));
        entries.push(("point run".into(), Glyph::Dot(BLACK)));
        if slices.iter().any(|s| s.vertices.iter().any(|v| v.fragile())) {
            entries.push(("seeds disagree".into(), Glyph::Ring(Ring::Fragile)));
        }
        legend(&side, "label", &entries)?;
        root.present().map_err(e)?;
    }
    Ok(svg)
}

fn draw_slice<DB: DrawingBackend>(
    map: &Map,
    sl: &Slice,
    area: &DrawingArea<DB, plotters::coord::Shift>,
) -> Result<()> {
    let (ul, uh) = sl.vertices.iter().fold((f64::MAX, f64::MIN), |m, v| (m.0.min(v.u), m.1.max(v.u)));
    let (vl, vh) = sl.vertices.iter().fold((f64::MAX, f64::MIN), |m, v| (m.0.min(v.v), m.1.max(v.v)));
    if !(ul < uh && vl < vh) {
        return Ok(());
    }
    let caption = if sl.coord.is_empty() { String::new() } else { study::grid::coord_text(&sl.coord) };
    let tick = |a: &study::map::MapAxis, u: f64| study::labels::sig(a.from_u(u), 3);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(ul..uh, vl..vh)
        .map_err(e)?;
    let xf = |u: &f64| tick(&map.x, *u);
    let yf = |v: &f64| tick(&map.y, *v);
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(((uh - ul).round() as usize + 1).clamp(2, 12))
        .y_labels(((vh - vl).round() as usize + 1).clamp(2, 12))
        .x_label_formatter(&xf)
        .y_label_formatter(&yf)
        .x_desc(axis_desc(&map.x))
        .y_desc(axis_desc(&map.y))
        .draw()
        .map_err(e)?;
    let uv = |i: usize| (sl.vertices[i].u, sl.vertices[i].v);
    let mid = |a: (f64, f64), b: (f64, f64)| (0.5 * (a.0 + b.0), 0.5 * (a.1 + b.1));
    let mut regions = Vec::new();
    for tri in &sl.triangles {
        let c = tri.iter().map(|&i| uv(i)).fold((0.0, 0.0), |m, p| (m.0 + p.0 / 3.0, m.1 + p.1 / 3.0));
        for k in 0..3 {
            let (p, q, r) = (uv(tri[k]), uv(tri[(k + 1) % 3]), uv(tri[(k + 2) % 3]));
            let fill = shade(color(sl.vertices[tri[k]].phase), 0.45).filled();
            regions.push(Polygon::new(vec![p, mid(p, q), c, mid(p, r)], fill));
        }
    }
    chart.draw_series(regions).map_err(e)?;
    for b in map.boundaries(sl) {
        chart.draw_series(LineSeries::new(b.uv.clone(), BLACK.stroke_width(2))).map_err(e)?;
    }
    let dots = sl.vertices.iter().map(|v| Circle::new((v.u, v.v), 2, BLACK.filled()));
    chart.draw_series(dots).map_err(e)?;
    let rings =
        sl.vertices.iter().filter(|v| v.fragile()).map(|v| Circle::new((v.u, v.v), 5, BLACK.stroke_width(1)));
    chart.draw_series(rings).map_err(e)?;
    Ok(())
}

fn axis_desc(a: &study::map::MapAxis) -> String {
    match a.name.as_str() {
        sweep::axis::E_G => "E_G (log scale)".into(),
        sweep::axis::ALPHA_DEG => "wall tilt alpha [deg]".into(),
        sweep::axis::PHI_DEG => "initial orientation phi [deg]".into(),
        other => other.to_string(),
    }
}
