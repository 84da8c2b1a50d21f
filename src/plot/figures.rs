//! The figures of a campaign's labels: the phase diagram, d(t) of the wall runs, the
//! free-space runs' settling velocity and wrinkling, each drawn from the data alone.

use super::*;

/// The phase diagram: E_G (log) against the wall tilt; the d0 values of a cell side by
/// side, their offsets and the axis ranges taken from the data; a ring around the places
/// of the runs the diagram holds with a ring (under-resolved, fragile), with a legend
/// entry for each kind.
pub(super) fn phase_diagram(wall: &Diagram, caption: &str) -> Result<Option<Figure>> {
    let Some((lo, hi)) = wall.e_g_span() else {
        return Ok(None);
    };
    let (alphas, d0s, gap, step) = tilt_layout(wall);
    let offset = |d0: Option<f64>| {
        let i =
            d0.and_then(|d| d0s.iter().position(|x| GridKey::of(*x) == GridKey::of(d))).unwrap_or(0) as f64;
        (i - (d0s.len().max(1) - 1) as f64 / 2.0) * step
    };
    let (xlo, xhi) = (alphas[0] - 0.5 * gap, alphas[alphas.len() - 1] + 0.5 * gap);
    let e_gs = wall.e_g_values();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 600)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let (plot, side) = with_legend_panel(&root);
        let mut chart = ChartBuilder::on(&plot)
            .caption(caption, ("sans-serif", 22))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(xlo..xhi, (lo..hi).log_scale())
            .map_err(e)?;
        let desc = tilt_desc(&d0s);
        // tick labels only at the swept tilts (drawn below), and no light mesh: on a log
        // axis its minor lines crowd into a grey band near each decade
        // with few E_G values, ticks and guides only at them (drawn below): the log
        // axis's own decade ticks would stand unlabelled between them
        chart
            .configure_mesh()
            .light_line_style(TRANSPARENT)
            .bold_line_style(BLACK.mix(0.08))
            .disable_x_mesh()
            .x_labels(0)
            .y_labels(if e_gs.is_some() { 0 } else { 10 })
            .y_label_formatter(&|v| if e_gs.is_some() { String::new() } else { log_tick(v) })
            .x_desc(desc)
            .y_desc("E_G")
            .draw()
            .map_err(e)?;
        // a guide line and a label at each swept tilt, thinned where they would crowd (a
        // dense axis of 100 tilts): labels at least a label's width apart, guides 4 px
        let guide = BLACK.mix(0.15);
        let xs: Vec<f64> = alphas.iter().map(|a| f64::from(chart.backend_coord(&(*a, lo)).0)).collect();
        let labelled = super::spaced(&xs, 44.0);
        let guided = super::spaced(&xs, 4.0);
        for (i, &a) in alphas.iter().enumerate() {
            if guided.contains(&i) {
                chart.draw_series(LineSeries::new([(a, lo), (a, hi)], guide.stroke_width(1))).map_err(e)?;
            }
            if labelled.contains(&i) {
                let (x, y) = chart.backend_coord(&(a, lo));
                let style =
                    ("sans-serif", 14).into_font().color(&BLACK).pos(Pos::new(HPos::Center, VPos::Top));
                root.draw(&Text::new(fmt(a), (x, y + 6), style)).map_err(e)?;
            }
        }
        // E_G labelled at the swept values when they are few, each with a guide and a tick
        for &g in e_gs.iter().flatten() {
            chart
                .draw_series(LineSeries::new([(xlo, g), (xhi, g)], BLACK.mix(0.08).stroke_width(1)))
                .map_err(e)?;
            let (x, y) = chart.backend_coord(&(xlo, g));
            root.draw(&PathElement::new(vec![(x - 4, y), (x, y)], BLACK.stroke_width(1))).map_err(e)?;
            let style = ("sans-serif", 14).into_font().color(&BLACK).pos(Pos::new(HPos::Right, VPos::Center));
            root.draw(&Text::new(fmt(g), (x - 6, y), style)).map_err(e)?;
        }
        let mut entries = Vec::new();
        let at = |(e_g, alpha, d0): (f64, f64, Option<f64>)| (alpha + offset(d0), e_g);
        for phase in Phase::ALL.into_iter().filter(|p| p.is_wall()) {
            let (places, runs) = wall.places_of(phase);
            if runs > 0 {
                // a marker per place (10^5 replicas drawn one on another made 12 MB)
                for p in places {
                    draw_marker(chart.plotting_area(), phase, at(p))?;
                }
                entries.push((format!("{phase} ({runs})"), Glyph::Marker(phase)));
            }
        }
        for ring in [Ring::Fragile, Ring::UnderResolved] {
            let (places, runs) = wall.ringed(ring);
            for p in places {
                draw_ring(chart.plotting_area(), ring, at(p))?;
            }
            if runs > 0 {
                entries.push((format!("{} ({runs})", ring.word()), Glyph::Ring(ring)));
            }
        }
        legend(&side, "label (runs)", &entries)?;
        root.present().map_err(e)?;
    }
    Ok(Some(("phase-diagram", svg)))
}

/// A tick label of a linear axis: the value to ten significant digits, trailing zeros
/// left out (the axis's key points are sums of steps: 0.6000000000000001 shows as 0.6).
fn linear_tick(v: &f64) -> String {
    if *v == 0.0 || !v.is_finite() {
        return fmt(*v);
    }
    let decimals = (9 - v.abs().log10().floor() as i32).clamp(0, 15) as usize;
    let text = format!("{v:.decimals$}");
    let text = if text.contains('.') { text.trim_end_matches('0').trim_end_matches('.') } else { &text };
    if text == "-0" {
        "0".into()
    } else {
        text.to_string()
    }
}

/// The x axis's description: the tilt, and the order of the d0 values side by side.
fn tilt_desc(d0s: &[f64]) -> String {
    if d0s.len() > 1 {
        format!(
            "wall tilt alpha [deg] (side by side, left to right: d0 = {})",
            d0s.iter().map(|d| fmt(*d)).collect::<Vec<_>>().join(", ")
        )
    } else {
        "wall tilt alpha [deg]".to_string()
    }
}

/// The phase diagram's tilts and d0 values (distinct, in order), the tilts' smallest
/// spacing (10 with one tilt) and the offset between the d0 values of a cell.
fn tilt_layout(wall: &Diagram) -> (Vec<f64>, Vec<f64>, f64, f64) {
    let (alphas, d0s) = wall.axes();
    // the tilts' smallest spacing sets the room for the d0 offsets
    let gap = alphas.windows(2).map(|w| w[1] - w[0]).fold(f64::INFINITY, f64::min);
    let gap = if gap.is_finite() { gap } else { 10.0 };
    let step = if d0s.len() > 1 { 0.4 * gap / (d0s.len() - 1) as f64 } else { 0.0 };
    (alphas, d0s, gap, step)
}

/// d(t) of every wall run, coloured by label, one legend entry per label.
/// One d(t) curve: its label, its E_G and its (t, d) points.
pub(super) type Curve = (Phase, f64, Vec<(f64, f64)>);

pub(super) fn d_of_t(curves: &[Curve]) -> Result<Option<Figure>> {
    let (Some((_, t_max)), Some((_, d_max))) = (
        span(curves.iter().flat_map(|c| c.2.iter().map(|p| p.0)), false),
        span(curves.iter().flat_map(|c| c.2.iter().map(|p| p.1)), false),
    ) else {
        return Ok(None);
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 600)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let (plot, side) = with_legend_panel(&root);
        let mut chart = ChartBuilder::on(&plot)
            .caption(
                format!("wall-normal distance d(t) of {} runs, coloured by label", curves.len()),
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_max, 0.0..d_max)
            .map_err(e)?;
        chart
            .configure_mesh()
            .light_line_style(TRANSPARENT)
            .x_label_formatter(&linear_tick)
            .y_label_formatter(&linear_tick)
            .x_desc("t")
            .y_desc("d")
            .draw()
            .map_err(e)?;
        let mut entries = Vec::new();
        for phase in Phase::ALL {
            let mut mine: Vec<_> = curves.iter().filter(|c| c.0 == phase).collect();
            if mine.is_empty() {
                continue;
            }
            // within a label, the shade orders the runs by E_G: pale for the smallest
            mine.sort_by(|a, b| a.1.total_cmp(&b.1));
            let c = color(phase);
            for (k, (_, _, xy)) in mine.iter().enumerate() {
                let depth = if mine.len() > 1 { k as f64 / (mine.len() - 1) as f64 } else { 1.0 };
                chart
                    .draw_series(LineSeries::new(xy.iter().copied(), shade(c, depth).stroke_width(2)))
                    .map_err(e)?;
            }
            entries.push((format!("{phase} ({})", mine.len()), Glyph::Line(c)));
        }
        let (lo, hi) = curves
            .iter()
            .map(|c| c.1)
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |a, v| (a.0.min(v), a.1.max(v)));
        if lo < hi {
            entries.push((String::new(), Glyph::None));
            entries.push((format!("E_G {} to {}, by rank:", fmt(lo), fmt(hi)), Glyph::None));
            entries.push(("pale: smallest E_G".to_string(), Glyph::Line(shade(BLACK, 0.0))));
            entries.push(("dark: largest E_G".to_string(), Glyph::Line(shade(BLACK, 1.0))));
        }
        legend(&side, "label (runs)", &entries)?;
        root.present().map_err(e)?;
    }
    Ok(Some(("d-of-t", svg)))
}

/// Terminal settling velocity and final B against E_G of the free-space runs.
pub(super) fn free_space(free: &FreeRuns) -> Result<Option<Figure>> {
    let pts = free.points();
    let [Some((lo, hi)), v_span, b_span] = free.spans() else {
        return Ok(None);
    };
    let e_gs = free.e_g_values();
    // past FREE_PER_E_G runs at an E_G, the first of them in job order are drawn
    let counted: usize = free.counts().values().sum();
    let thinned = if free.drawn() < counted {
        format!(" ({} of {counted} runs drawn, {FREE_PER_E_G} an E_G)", free.drawn())
    } else {
        String::new()
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 800)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let (plot, side) = with_legend_panel(&root);
        let panels = plot.split_evenly((2, 1));
        for (k, panel) in panels.iter().enumerate() {
            let y = |p: &(f64, f64, f64, Phase)| if k == 0 { p.1 } else { p.2 };
            let Some((ylo, yhi)) = (if k == 0 { v_span } else { b_span }) else { continue };
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    format!("{}{thinned}", ["terminal settling velocity", "final wrinkling B"][k]),
                    ("sans-serif", 20),
                )
                .margin(15)
                .x_label_area_size(40)
                .y_label_area_size(70)
                .build_cartesian_2d((lo..hi).log_scale(), ylo..yhi)
                .map_err(e)?;
            chart
                .configure_mesh()
                .light_line_style(TRANSPARENT)
                .bold_line_style(BLACK.mix(0.08))
                .x_label_formatter(&|v| if e_gs.is_some() { String::new() } else { log_tick(v) })
                .x_desc("E_G")
                .y_desc(if k == 0 { classify::metric::V_SED } else { "B" })
                .draw()
                .map_err(e)?;
            for p in &pts {
                chart.draw_series([Circle::new((p.0, y(p)), 6, color(p.3).filled())]).map_err(e)?;
            }
            for &g in e_gs.iter().flatten() {
                let (x, y) = chart.backend_coord(&(g, ylo));
                let style =
                    ("sans-serif", 14).into_font().color(&BLACK).pos(Pos::new(HPos::Center, VPos::Top));
                root.draw(&Text::new(fmt(g), (x, y + 6), style)).map_err(e)?;
            }
        }
        let entries: Vec<(String, Glyph)> = Phase::ALL
            .into_iter()
            .filter_map(|phase| {
                let n = free.counts().get(&phase).copied().unwrap_or(0);
                (n > 0).then(|| (format!("{phase} ({n})"), Glyph::Dot(color(phase))))
            })
            .collect();
        legend(&side, "shape (runs)", &entries)?;
        root.present().map_err(e)?;
    }
    Ok(Some(("free-space", svg)))
}

#[cfg(test)]
mod tests {
    use super::linear_tick;

    /// Ticks that are sums of steps print as the numbers they stand for (the d(t) figure
    /// of a run settling at d 0.3 showed 1.5999999999999999 and 0.6000000000000001).
    #[test]
    fn a_linear_axis_tick_is_the_number_it_stands_for() {
        for (v, text) in [
            (0.6000000000000001, "0.6"),
            (1.5999999999999999, "1.6"),
            (0.2, "0.2"),
            (1600.0, "1600"),
            (0.0, "0"),
            (-0.4, "-0.4"),
            (2.5e-5, "0.000025"),
            (0.1 + 0.2, "0.3"),
            (1234.5678, "1234.5678"),
        ] {
            assert_eq!(linear_tick(&v), text, "{v:?}");
        }
    }
}
