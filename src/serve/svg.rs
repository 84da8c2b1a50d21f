//! The dashboard's figures as inline SVG: the throughput over time and the phase diagram
//! as it fills in.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use classify::Phase;
use queue::Cell;
use study::fmt;

use crate::report::esc;

/// Results stored per interval, from the first to the newest (the bars the store
/// counted).
pub(crate) fn throughput(counts: Option<(f64, f64, Vec<i64>)>) -> String {
    let Some((t0, t1, count)) = counts else {
        return "<p class=\"throughput\">No job finished yet.</p>".into();
    };
    let bars = count.len().max(1);
    let span = (t1 - t0).max(1e-3);
    let total: i64 = count.iter().sum();
    let top = (*count.iter().max().unwrap_or(&1)).max(1) as f64;
    let (w, h) = (600.0, 80.0);
    let bw = w / bars as f64;
    let mut s = format!("<p class=\"throughput\">{total} jobs finished over {}; per {} interval:</p><svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\">", duration(span), duration(span / bars as f64));
    for (k, c) in count.iter().enumerate() {
        let bh = h * *c as f64 / top;
        let _ = write!(s, "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{bh:.1}\" fill=\"#2a8a3a\"><title>{c}</title></rect>", k as f64 * bw, h - bh, bw - 1.0);
    }
    s.push_str("</svg>");
    s
}

fn duration(s: f64) -> String {
    if s < 10.0 {
        format!("{s:.1} s")
    } else if s < 120.0 {
        format!("{s:.0} s")
    } else if s < 7200.0 {
        format!("{:.1} min", s / 60.0)
    } else {
        format!("{:.1} h", s / 3600.0)
    }
}

fn colour(label: Option<&str>) -> String {
    match label.and_then(|l| l.parse::<Phase>().ok()) {
        Some(p) => crate::plot::phase_hex(p),
        None => "#e4e4e4".into(),
    }
}

/// The parameters the diagram reads, in the order `Store::cells` returns them.
pub(crate) const AXES: [&str; 4] = sweep::axis::ALL;

/// The phase diagram of a campaign's cells: E_G across, alpha (or phi) down, a panel for
/// each d0; a cell that holds several jobs (phi, seeds) takes its most frequent label,
/// grey while none is labelled. Each cell links to its first job.
pub(crate) fn diagram(cells: &[Cell]) -> String {
    let at = |n: &str| AXES.iter().position(|a| *a == n).expect("an axis");
    let has = |n: &str| cells.iter().any(|c| c.values[at(n)].is_some());
    let y_name = if has(sweep::axis::ALPHA_DEG) { sweep::axis::ALPHA_DEG } else { sweep::axis::PHI_DEG };
    let key = |c: &Cell, names: &[&str]| names.iter().find_map(|n| c.values[at(n)]);
    // (panel, y, x) -> jobs
    type Grid = BTreeMap<(u64, u64, u64), Vec<usize>>;
    let mut grid: Grid = BTreeMap::new();
    let ord = |v: Option<f64>| v.map_or(0, |x| x.to_bits() ^ if x < 0.0 { u64::MAX } else { 1 << 63 });
    for (i, c) in cells.iter().enumerate() {
        grid.entry((ord(key(c, &["d0"])), ord(key(c, &[y_name])), ord(key(c, &["e_g"]))))
            .or_default()
            .push(i);
    }
    if grid.is_empty() {
        return "<p>No jobs.</p>".into();
    }
    let xs: Vec<u64> = {
        let mut v: Vec<u64> = grid.keys().map(|k| k.2).collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let ys: Vec<u64> = {
        let mut v: Vec<u64> = grid.keys().map(|k| k.1).collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let panels: Vec<u64> = {
        let mut v: Vec<u64> = grid.keys().map(|k| k.0).collect();
        v.dedup();
        v
    };
    let cw = (640.0 / xs.len() as f64).clamp(4.0, 36.0);
    let ch = (320.0 / ys.len() as f64).clamp(4.0, 28.0);
    let (left, top) = (70.0, 20.0);
    let (pw, ph) = ((left + cw * xs.len() as f64 + 10.0).max(300.0), top + ch * ys.len() as f64 + 36.0);
    let value = |b: u64| f64::from_bits(if b & (1 << 63) != 0 { b ^ (1 << 63) } else { b ^ u64::MAX });
    let mut s = String::from("<div class=\"diagram\">");
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    for p in &panels {
        let title = if has("d0") { format!("d0 = {}", fmt(value(*p))) } else { String::new() };
        let _ = write!(s, "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{pw:.0}\" height=\"{ph:.0}\"><text x=\"{left}\" y=\"14\" font-size=\"13\">{}</text>", esc(&title));
        for ((pp, y, x), jobs) in grid.range((*p, 0, 0)..=(*p, u64::MAX, u64::MAX)) {
            debug_assert_eq!(pp, p);
            let mut tally: BTreeMap<&str, usize> = BTreeMap::new();
            for &i in jobs {
                if let Some(l) = cells[i].label.as_deref() {
                    *tally.entry(l).or_default() += 1;
                }
            }
            let top_label = tally.iter().max_by_key(|(l, n)| (**n, std::cmp::Reverse(**l))).map(|(l, _)| *l);
            if let Some(l) = top_label {
                *seen.entry(l.to_string()).or_default() += 1;
            }
            let xi = xs.binary_search(x).unwrap_or(0) as f64;
            let yi = ys.binary_search(y).unwrap_or(0) as f64;
            let labelled: usize = tally.values().sum();
            let what: Vec<String> = tally.iter().map(|(l, n)| format!("{l} {n}")).collect();
            let _ = write!(
                s,
                "<a href=\"/jobs/{}\"><rect class=\"cell\" data-label=\"{}\" x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"{}\" stroke=\"white\"><title>E_G = {}, {y_name} = {}: {labelled} of {} labelled{}{}</title></rect></a>",
                cells[jobs[0]].job,
                top_label.unwrap_or("none"),
                left + xi * cw,
                top + yi * ch,
                cw,
                ch,
                colour(top_label),
                fmt(value(*x)),
                fmt(value(*y)),
                jobs.len(),
                if what.is_empty() { "" } else { ": " },
                esc(&what.join(", "))
            );
        }
        axes(&mut s, &xs, &ys, (left, top, cw, ch, ph), y_name);
    }
    s.push_str("<p class=\"legend\">");
    for (l, n) in &seen {
        let _ = write!(s, "<span style=\"color:{}\">&#9632;</span> {} ({n} cells) ", colour(Some(l)), esc(l));
    }
    s.push_str("<span style=\"color:#e4e4e4\">&#9632;</span> not labelled yet</p></div>");
    s
}

/// The diagram's axes: the first, middle and last values of each.
fn axes(
    s: &mut String,
    xs: &[u64],
    ys: &[u64],
    (left, top, cw, ch, ph): (f64, f64, f64, f64, f64),
    y_name: &str,
) {
    let value = |b: u64| f64::from_bits(if b & (1 << 63) != 0 { b ^ (1 << 63) } else { b ^ u64::MAX });
    // the first, middle and last, each once (two values have no middle of their own)
    let ticks = |n: usize| {
        let mut t = vec![0, n / 2, n - 1];
        t.dedup();
        t
    };
    for k in ticks(xs.len()) {
        let _ = write!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\">{}</text>",
            left + k as f64 * cw,
            ph - 20.0,
            fmt(value(xs[k]))
        );
    }
    for k in ticks(ys.len()) {
        let _ = write!(
            s,
            "<text x=\"4\" y=\"{:.1}\" font-size=\"11\">{}</text>",
            top + (k as f64 + 0.8) * ch,
            fmt(value(ys[k]))
        );
    }
    let _ = write!(
        s,
        "<text x=\"{left}\" y=\"{:.1}\" font-size=\"12\">E_G across, {y_name} down</text></svg>",
        ph - 4.0
    );
}
