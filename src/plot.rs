//! Figures as SVG text: line charts (several series, optional mean +- spread bands, reference
//! lines and points, an equal-aspect mode for x-y trajectories) and grouped bar charts, laid out
//! as panels of one figure, each with a title, axes with ticks and units, and a legend.
//!
//! Hand-written rather than `plotters`: SVG is plain text, the output needs no font files at
//! build or run time (viewers render the `sans-serif` text with any font they have), and every
//! series is a `<g class="series" data-name="...">` element with a stable `id`, so tests and
//! scripts can find it. Text widths are estimated (0.6 em per character) for the layout.

use std::fmt::Write as _;

/// Colours of the series, in order (Okabe-Ito, readable by most colour-blind readers).
pub const PALETTE: [&str; 8] = [
    "#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#F0E442",
];

/// The colour of series `i`.
pub fn color(i: usize) -> &'static str {
    PALETTE[i % PALETTE.len()]
}

/// One line of a line chart.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Name, shown in the legend and in the `data-name` attribute.
    pub name: String,
    /// Points (x, y); a non-finite coordinate breaks the line.
    pub points: Vec<(f64, f64)>,
    /// Optional band (x, low, high), drawn shaded under the line (mean +- spread).
    pub band: Vec<(f64, f64, f64)>,
    /// Colour; `None` takes the palette colour of the series' index.
    pub color: Option<String>,
    /// Draw dashed.
    pub dashed: bool,
}

impl Series {
    /// A solid line with the palette colour.
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Series {
            name: name.into(),
            points,
            band: Vec::new(),
            color: None,
            dashed: false,
        }
    }

    /// Add a shaded band (x, low, high).
    pub fn with_band(mut self, band: Vec<(f64, f64, f64)>) -> Self {
        self.band = band;
        self
    }

    /// Set the colour.
    pub fn with_color(mut self, color: impl Into<String>) -> Self {
        self.color = Some(color.into());
        self
    }

    /// Draw dashed.
    pub fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }
}

/// A horizontal or vertical reference line (a target, a band edge, an event).
#[derive(Clone, Debug, PartialEq)]
pub struct RefLine {
    /// Position on the y axis (horizontal line) or x axis (vertical line).
    pub value: f64,
    /// Label drawn at the line's end.
    pub label: String,
    /// Horizontal (a y value) or vertical (an x value).
    pub horizontal: bool,
}

impl RefLine {
    /// A horizontal line at y = `value`.
    pub fn y(value: f64, label: impl Into<String>) -> Self {
        RefLine {
            value,
            label: label.into(),
            horizontal: true,
        }
    }
    /// A vertical line at x = `value`.
    pub fn x(value: f64, label: impl Into<String>) -> Self {
        RefLine {
            value,
            label: label.into(),
            horizontal: false,
        }
    }
}

/// A labelled marker.
#[derive(Clone, Debug, PartialEq)]
pub struct RefPoint {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// Label.
    pub label: String,
}

/// A line chart.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LineChart {
    /// Title.
    pub title: String,
    /// x axis label, with its unit.
    pub x_label: String,
    /// y axis label, with its unit.
    pub y_label: String,
    /// The lines.
    pub series: Vec<Series>,
    /// Reference lines.
    pub ref_lines: Vec<RefLine>,
    /// Reference points.
    pub ref_points: Vec<RefPoint>,
    /// One unit on x is as long as one unit on y (for x-y trajectories).
    pub equal_aspect: bool,
}

/// One group of bars per category, one bar per series.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BarChart {
    /// Title.
    pub title: String,
    /// Label of the categories.
    pub x_label: String,
    /// y axis label, with its unit.
    pub y_label: String,
    /// Category names along x.
    pub categories: Vec<String>,
    /// The series: a name and one value per category.
    pub series: Vec<BarSeries>,
}

/// The bars of one series.
#[derive(Clone, Debug, PartialEq)]
pub struct BarSeries {
    /// Name, shown in the legend.
    pub name: String,
    /// One value per category (a non-finite value draws no bar).
    pub values: Vec<f64>,
    /// Optional error half-widths, one per category, drawn as whiskers.
    pub errors: Vec<f64>,
}

/// One panel of a figure.
#[derive(Clone, Debug, PartialEq)]
pub enum Panel {
    /// A line chart.
    Line(LineChart),
    /// A bar chart.
    Bar(BarChart),
}

/// A figure: panels on a grid.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// Title over the whole figure (may be empty).
    pub title: String,
    /// The panels, row by row.
    pub panels: Vec<Panel>,
    /// Panels per row.
    pub columns: usize,
    /// Size of one panel, px.
    pub panel_width: f64,
    /// Size of one panel, px.
    pub panel_height: f64,
}

impl Figure {
    /// A figure of `panels` in `columns` columns, 640 x 360 px per panel.
    pub fn new(title: impl Into<String>, columns: usize, panels: Vec<Panel>) -> Self {
        Figure {
            title: title.into(),
            panels,
            columns: columns.max(1),
            panel_width: 640.0,
            panel_height: 360.0,
        }
    }

    /// The figure as an SVG document.
    pub fn to_svg(&self) -> String {
        let cols = self.columns.max(1);
        let rows = self.panels.len().div_ceil(cols).max(1);
        let head = if self.title.is_empty() { 0.0 } else { 34.0 };
        let w = self.panel_width * cols as f64;
        let h = head + self.panel_height * rows as f64;
        let mut out = String::with_capacity(64 * 1024);
        let _ = writeln!(
            out,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.0} {h:.0}" font-family="sans-serif" font-size="12">"#
        );
        let _ = writeln!(out, "<title>{}</title>", esc(&self.title));
        out.push_str("<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n");
        if !self.title.is_empty() {
            let _ = writeln!(
                out,
                r#"<text class="figure-title" x="{:.1}" y="22" text-anchor="middle" font-size="16" font-weight="bold">{}</text>"#,
                w / 2.0,
                esc(&self.title)
            );
        }
        for (i, p) in self.panels.iter().enumerate() {
            let x0 = (i % cols) as f64 * self.panel_width;
            let y0 = head + (i / cols) as f64 * self.panel_height;
            let rect = Rect {
                x: x0,
                y: y0,
                w: self.panel_width,
                h: self.panel_height,
            };
            match p {
                Panel::Line(c) => line_panel(&mut out, i, c, rect),
                Panel::Bar(c) => bar_panel(&mut out, i, c, rect),
            }
        }
        out.push_str("</svg>\n");
        out
    }
}

/// Escape text for XML content and attributes.
pub fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c if (c as u32) < 0x20 && c != '\n' && c != '\t' => o.push(' '),
            c => o.push(c),
        }
    }
    o
}

/// A lowercase identifier made of letters, digits and dashes.
pub fn slug(s: &str) -> String {
    let mut o = String::new();
    for c in s.chars() {
        if c.is_ascii_alphanumeric() {
            o.push(c.to_ascii_lowercase());
        } else if !o.ends_with('-') && !o.is_empty() {
            o.push('-');
        }
    }
    while o.ends_with('-') {
        o.pop();
    }
    if o.is_empty() { "x".to_string() } else { o }
}

#[derive(Clone, Copy, Debug)]
struct Rect {
    x: f64,
    y: f64,
    w: f64,
    h: f64,
}

/// Estimated width of `s` at `size` px.
fn text_width(s: &str, size: f64) -> f64 {
    0.6 * size * s.chars().count() as f64
}

/// An axis range and its ticks.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// Lowest value shown.
    pub lo: f64,
    /// Highest value shown.
    pub hi: f64,
    /// Tick positions.
    pub ticks: Vec<f64>,
    /// Decimals of the tick labels.
    pub decimals: usize,
}

/// A 1-2-5 step near `raw`.
fn nice_step(raw: f64) -> f64 {
    let e = raw.log10().floor();
    let base = 10f64.powf(e);
    let f = raw / base;
    let m = if f <= 1.0 {
        1.0
    } else if f <= 2.0 {
        2.0
    } else if f <= 5.0 {
        5.0
    } else {
        10.0
    };
    m * base
}

impl Axis {
    /// An axis covering `[lo, hi]` with about `target` ticks. `round_out` widens the range to
    /// whole ticks. A degenerate or non-finite range is widened to something sensible.
    pub fn new(lo: f64, hi: f64, target: usize, round_out: bool) -> Axis {
        let (mut lo, mut hi) = if lo.is_finite() && hi.is_finite() && lo <= hi {
            (lo, hi)
        } else {
            (0.0, 1.0)
        };
        if hi - lo < 1e-12 * lo.abs().max(1.0) {
            let pad = if lo.abs() > 1e-9 { 0.1 * lo.abs() } else { 1.0 };
            lo -= pad;
            hi += pad;
        }
        let step = nice_step((hi - lo) / target.max(1) as f64);
        if round_out {
            lo = (lo / step + 1e-9).floor() * step;
            hi = (hi / step - 1e-9).ceil() * step;
        }
        let first = (lo / step - 1e-9).ceil() as i64;
        let last = (hi / step + 1e-9).floor() as i64;
        let ticks = (first..=last).map(|k| k as f64 * step).collect();
        let decimals = if step >= 1.0 {
            0
        } else {
            (-step.log10().floor()) as usize
        };
        Axis {
            lo,
            hi,
            ticks,
            decimals,
        }
    }

    /// A tick label.
    pub fn label(&self, v: f64) -> String {
        let s = format!("{:.*}", self.decimals, v);
        if s.trim_start_matches('-')
            .chars()
            .all(|c| c == '0' || c == '.')
        {
            format!("{:.*}", self.decimals, 0.0)
        } else {
            s
        }
    }
}

/// Map data coordinates to pixels inside a plot area.
struct Map {
    area: Rect,
    x: Axis,
    y: Axis,
}

impl Map {
    fn px(&self, x: f64) -> f64 {
        self.area.x + (x - self.x.lo) / (self.x.hi - self.x.lo) * self.area.w
    }
    fn py(&self, y: f64) -> f64 {
        self.area.y + self.area.h - (y - self.y.lo) / (self.y.hi - self.y.lo) * self.area.h
    }
}

/// Data range of the finite values.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        })
}

/// Width of the legend for these names.
fn legend_width(names: &[&str]) -> f64 {
    let widest = names
        .iter()
        .map(|n| text_width(n, 12.0))
        .fold(0.0, f64::max);
    if names.is_empty() {
        0.0
    } else {
        (widest + 34.0).min(220.0)
    }
}

/// The panel frame: title and the plot area left for the data.
fn plot_area(r: Rect, legend_w: f64) -> Rect {
    let left = 72.0;
    let right = 16.0 + legend_w;
    let top = 32.0;
    let bottom = 48.0;
    Rect {
        x: r.x + left,
        y: r.y + top,
        w: (r.w - left - right).max(40.0),
        h: (r.h - top - bottom).max(40.0),
    }
}

fn axes(
    out: &mut String,
    r: Rect,
    m: &Map,
    title: &str,
    x_label: &str,
    y_label: &str,
    x_ticks: bool,
) {
    let a = m.area;
    let _ = writeln!(
        out,
        r#"<text class="panel-title" x="{:.1}" y="{:.1}" text-anchor="middle" font-size="14" font-weight="bold">{}</text>"#,
        a.x + a.w / 2.0,
        r.y + 20.0,
        esc(title)
    );
    out.push_str("<g class=\"axes\" stroke=\"#000\" fill=\"none\">\n");
    let _ = writeln!(
        out,
        r##"<rect x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" stroke="#888"/>"##,
        a.x, a.y, a.w, a.h
    );
    // Grid and ticks.
    for &t in &m.y.ticks {
        let y = m.py(t);
        let _ = writeln!(
            out,
            r##"<line x1="{:.2}" y1="{y:.2}" x2="{:.2}" y2="{y:.2}" stroke="#ddd"/><line x1="{:.2}" y1="{y:.2}" x2="{:.2}" y2="{y:.2}"/>"##,
            a.x,
            a.x + a.w,
            a.x - 5.0,
            a.x
        );
    }
    if x_ticks {
        for &t in &m.x.ticks {
            let x = m.px(t);
            let _ = writeln!(
                out,
                r##"<line x1="{x:.2}" y1="{:.2}" x2="{x:.2}" y2="{:.2}" stroke="#ddd"/><line x1="{x:.2}" y1="{:.2}" x2="{x:.2}" y2="{:.2}"/>"##,
                a.y,
                a.y + a.h,
                a.y + a.h,
                a.y + a.h + 5.0
            );
        }
    }
    out.push_str("</g>\n<g class=\"tick-labels\" fill=\"#000\">\n");
    for &t in &m.y.ticks {
        let _ = writeln!(
            out,
            r#"<text x="{:.2}" y="{:.2}" text-anchor="end">{}</text>"#,
            a.x - 8.0,
            m.py(t) + 4.0,
            esc(&m.y.label(t))
        );
    }
    if x_ticks {
        for &t in &m.x.ticks {
            let _ = writeln!(
                out,
                r#"<text x="{:.2}" y="{:.2}" text-anchor="middle">{}</text>"#,
                m.px(t),
                a.y + a.h + 18.0,
                esc(&m.x.label(t))
            );
        }
    }
    out.push_str("</g>\n");
    let _ = writeln!(
        out,
        r#"<text class="x-label" x="{:.2}" y="{:.2}" text-anchor="middle">{}</text>"#,
        a.x + a.w / 2.0,
        a.y + a.h + 38.0,
        esc(x_label)
    );
    let (lx, ly) = (r.x + 16.0, a.y + a.h / 2.0);
    let _ = writeln!(
        out,
        r#"<text class="y-label" x="{lx:.2}" y="{ly:.2}" text-anchor="middle" transform="rotate(-90 {lx:.2} {ly:.2})">{}</text>"#,
        esc(y_label)
    );
}

/// A legend right of the plot area: one entry (name, colour, as a bar or a line) per series.
fn legend(out: &mut String, a: Rect, entries: &[(&str, &str, bool, bool)]) {
    if entries.is_empty() {
        return;
    }
    let x = a.x + a.w + 12.0;
    out.push_str("<g class=\"legend\">\n");
    for (i, (name, col, bar, dashed)) in entries.iter().enumerate() {
        let y = a.y + 10.0 + 18.0 * i as f64;
        if *bar {
            let _ = writeln!(
                out,
                r#"<rect x="{x:.2}" y="{:.2}" width="16" height="10" fill="{col}"/>"#,
                y - 5.0
            );
        } else {
            let dash = if *dashed {
                " stroke-dasharray=\"5 3\""
            } else {
                ""
            };
            let _ = writeln!(
                out,
                r#"<line x1="{x:.2}" y1="{y:.2}" x2="{:.2}" y2="{y:.2}" stroke="{col}" stroke-width="2"{dash}/>"#,
                x + 16.0
            );
        }
        let _ = writeln!(
            out,
            r#"<text x="{:.2}" y="{:.2}">{}</text>"#,
            x + 22.0,
            y + 4.0,
            esc(name)
        );
    }
    out.push_str("</g>\n");
}

/// The path of a polyline; a non-finite point starts a new piece.
fn path_d(m: &Map, pts: impl Iterator<Item = (f64, f64)>) -> String {
    let mut d = String::new();
    let mut pen_down = false;
    for (x, y) in pts {
        if !(x.is_finite() && y.is_finite()) {
            pen_down = false;
            continue;
        }
        let cmd = if pen_down { 'L' } else { 'M' };
        let _ = write!(d, "{cmd}{:.2} {:.2} ", m.px(x), m.py(y));
        pen_down = true;
    }
    d.trim_end().to_string()
}

fn line_panel(out: &mut String, index: usize, c: &LineChart, r: Rect) {
    let names: Vec<&str> = c.series.iter().map(|s| s.name.as_str()).collect();
    let area = plot_area(r, legend_width(&names));
    let xs = c
        .series
        .iter()
        .flat_map(|s| {
            s.points
                .iter()
                .map(|p| p.0)
                .chain(s.band.iter().map(|b| b.0))
        })
        .chain(
            c.ref_lines
                .iter()
                .filter(|l| !l.horizontal)
                .map(|l| l.value),
        )
        .chain(c.ref_points.iter().map(|p| p.x));
    let ys = c
        .series
        .iter()
        .flat_map(|s| {
            s.points
                .iter()
                .map(|p| p.1)
                .chain(s.band.iter().flat_map(|b| [b.1, b.2]))
        })
        .chain(c.ref_lines.iter().filter(|l| l.horizontal).map(|l| l.value))
        .chain(c.ref_points.iter().map(|p| p.y));
    let (mut x0, mut x1) = range(xs);
    let (mut y0, mut y1) = range(ys);
    let (xa, ya) = if c.equal_aspect && x0 <= x1 && y0 <= y1 {
        // Pad, then widen the narrower range so that one unit has one length on both axes.
        let pad = 0.05 * (x1 - x0).max(y1 - y0).max(0.1);
        x0 -= pad;
        x1 += pad;
        y0 -= pad;
        y1 += pad;
        let scale = ((x1 - x0) / area.w).max((y1 - y0) / area.h);
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let (hw, hh) = (scale * area.w / 2.0, scale * area.h / 2.0);
        (
            Axis::new(cx - hw, cx + hw, 6, false),
            Axis::new(cy - hh, cy + hh, 5, false),
        )
    } else {
        if y0 <= y1 {
            // A little room above and below, but never across zero.
            let pad = 0.04 * (y1 - y0);
            y0 = if y0 >= 0.0 {
                (y0 - pad).max(0.0)
            } else {
                y0 - pad
            };
            y1 = if y1 <= 0.0 {
                (y1 + pad).min(0.0)
            } else {
                y1 + pad
            };
        }
        (Axis::new(x0, x1, 8, true), Axis::new(y0, y1, 5, true))
    };
    let m = Map { area, x: xa, y: ya };
    let id = format!("p{index}-{}", slug(&c.title));
    let _ = writeln!(
        out,
        r#"<g class="panel" id="{id}" data-title="{}">"#,
        esc(&c.title)
    );
    axes(out, r, &m, &c.title, &c.x_label, &c.y_label, true);
    let _ = writeln!(
        out,
        r#"<clipPath id="{id}-clip"><rect x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}"/></clipPath>"#,
        area.x, area.y, area.w, area.h
    );
    let _ = writeln!(out, r#"<g clip-path="url(#{id}-clip)">"#);
    for l in &c.ref_lines {
        let (x1, y1, x2, y2) = if l.horizontal {
            let y = m.py(l.value);
            (area.x, y, area.x + area.w, y)
        } else {
            let x = m.px(l.value);
            (x, area.y, x, area.y + area.h)
        };
        let _ = writeln!(
            out,
            r##"<g class="ref-line" data-name="{}"><line x1="{x1:.2}" y1="{y1:.2}" x2="{x2:.2}" y2="{y2:.2}" stroke="#666" stroke-dasharray="4 4"/><text x="{:.2}" y="{:.2}" fill="#666" font-size="10" text-anchor="end">{}</text></g>"##,
            esc(&l.label),
            if l.horizontal { x2 - 4.0 } else { x1 - 4.0 },
            if l.horizontal { y1 - 4.0 } else { y1 + 12.0 },
            esc(&l.label)
        );
    }
    let colors: Vec<String> = c
        .series
        .iter()
        .enumerate()
        .map(|(i, s)| s.color.clone().unwrap_or_else(|| color(i).to_string()))
        .collect();
    for (i, s) in c.series.iter().enumerate() {
        if s.band.is_empty() {
            continue;
        }
        let upper = s.band.iter().map(|b| (b.0, b.2));
        let lower = s.band.iter().rev().map(|b| (b.0, b.1));
        let d = path_d(&m, upper.chain(lower));
        let _ = writeln!(
            out,
            r#"<g class="band" id="{id}-band{i}" data-name="{}"><path d="{d} Z" fill="{}" fill-opacity="0.2" stroke="none"/></g>"#,
            esc(&s.name),
            colors[i]
        );
    }
    for (i, s) in c.series.iter().enumerate() {
        let d = path_d(&m, s.points.iter().copied());
        let dash = if s.dashed {
            " stroke-dasharray=\"6 3\""
        } else {
            ""
        };
        let _ = writeln!(
            out,
            r#"<g class="series" id="{id}-s{i}-{}" data-name="{}"><path d="{d}" fill="none" stroke="{}" stroke-width="1.5" stroke-linejoin="round"{dash}/></g>"#,
            slug(&s.name),
            esc(&s.name),
            colors[i]
        );
    }
    for p in &c.ref_points {
        if !(p.x.is_finite() && p.y.is_finite()) {
            continue;
        }
        let (x, y) = (m.px(p.x), m.py(p.y));
        let _ = writeln!(
            out,
            r##"<g class="ref-point" data-name="{}"><circle cx="{x:.2}" cy="{y:.2}" r="4" fill="none" stroke="#000" stroke-width="1.5"/><text x="{:.2}" y="{:.2}" font-size="10">{}</text></g>"##,
            esc(&p.label),
            x + 6.0,
            y - 6.0,
            esc(&p.label)
        );
    }
    out.push_str("</g>\n");
    let entries: Vec<(&str, &str, bool, bool)> = c
        .series
        .iter()
        .zip(&colors)
        .map(|(s, col)| (s.name.as_str(), col.as_str(), false, s.dashed))
        .collect();
    legend(out, area, &entries);
    out.push_str("</g>\n");
}

fn bar_panel(out: &mut String, index: usize, c: &BarChart, r: Rect) {
    let names: Vec<&str> = c.series.iter().map(|s| s.name.as_str()).collect();
    let area = plot_area(r, legend_width(&names));
    let tops = c.series.iter().flat_map(|s| {
        s.values
            .iter()
            .enumerate()
            .map(move |(k, v)| v + s.errors.get(k).copied().unwrap_or(0.0).max(0.0))
    });
    let (lo, hi) = range(tops.chain(c.series.iter().flat_map(|s| s.values.iter().copied())));
    let (lo, hi) = if lo <= hi {
        (lo.min(0.0), hi.max(0.0) * 1.08)
    } else {
        (0.0, 1.0)
    };
    let ncat = c.categories.len().max(1);
    let m = Map {
        area,
        x: Axis {
            lo: 0.0,
            hi: ncat as f64,
            ticks: Vec::new(),
            decimals: 0,
        },
        y: Axis::new(lo, hi, 5, true),
    };
    let id = format!("p{index}-{}", slug(&c.title));
    let _ = writeln!(
        out,
        r#"<g class="panel" id="{id}" data-title="{}">"#,
        esc(&c.title)
    );
    axes(out, r, &m, &c.title, &c.x_label, &c.y_label, false);
    for (k, cat) in c.categories.iter().enumerate() {
        let _ = writeln!(
            out,
            r#"<text class="category" x="{:.2}" y="{:.2}" text-anchor="middle">{}</text>"#,
            m.px(k as f64 + 0.5),
            area.y + area.h + 18.0,
            esc(cat)
        );
    }
    let nser = c.series.len().max(1) as f64;
    let group = 0.8;
    let bw = group / nser;
    let zero = m.py(0.0f64.clamp(m.y.lo, m.y.hi));
    for (i, s) in c.series.iter().enumerate() {
        let col = color(i);
        let _ = writeln!(
            out,
            r#"<g class="series" id="{id}-s{i}-{}" data-name="{}" fill="{col}">"#,
            slug(&s.name),
            esc(&s.name)
        );
        for (k, v) in s.values.iter().enumerate().take(ncat) {
            if !v.is_finite() {
                continue;
            }
            let x = m.px(k as f64 + 0.1 + bw * i as f64);
            let w = m.px(bw) - m.px(0.0);
            let y = m.py(*v);
            let (top, h) = if y < zero {
                (y, zero - y)
            } else {
                (zero, y - zero)
            };
            let _ = writeln!(
                out,
                r#"<rect x="{x:.2}" y="{top:.2}" width="{:.2}" height="{h:.2}"><title>{}: {}</title></rect>"#,
                (w - 1.0).max(1.0),
                esc(&s.name),
                fmt_value(*v)
            );
            if let Some(e) = s.errors.get(k).filter(|e| e.is_finite() && **e > 0.0) {
                let cx = x + w / 2.0;
                let _ = writeln!(
                    out,
                    r##"<line x1="{cx:.2}" y1="{:.2}" x2="{cx:.2}" y2="{:.2}" stroke="#000"/>"##,
                    m.py(v + e),
                    m.py(v - e)
                );
            }
            let _ = writeln!(
                out,
                r##"<text x="{:.2}" y="{:.2}" text-anchor="middle" font-size="9" fill="#333">{}</text>"##,
                x + w / 2.0,
                top - 3.0,
                fmt_value(*v)
            );
        }
        out.push_str("</g>\n");
    }
    let entries: Vec<(&str, &str, bool, bool)> = c
        .series
        .iter()
        .enumerate()
        .map(|(i, s)| (s.name.as_str(), color(i), true, false))
        .collect();
    legend(out, area, &entries);
    out.push_str("</g>\n");
}

/// A value with three significant digits (at most 4 decimals).
pub fn fmt_value(v: f64) -> String {
    if !v.is_finite() {
        return "-".to_string();
    }
    let a = v.abs();
    if a >= 100.0 || a == 0.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else if a >= 1.0 {
        format!("{v:.2}")
    } else if a >= 0.001 {
        let d = (2.0 - a.log10().floor()) as usize;
        format!("{v:.*}", d.min(4))
    } else {
        format!("{v:.1e}")
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Parse an SVG and return the `data-name`s of the series of each panel.
    pub(crate) fn series_names(svg: &str) -> Vec<Vec<String>> {
        let doc = roxmltree::Document::parse(svg).expect("well-formed SVG");
        let root = doc.root_element();
        assert_eq!(root.tag_name().name(), "svg");
        assert_eq!(
            root.tag_name().namespace(),
            Some("http://www.w3.org/2000/svg")
        );
        root.children()
            .filter(|n| n.attribute("class") == Some("panel"))
            .map(|p| {
                p.descendants()
                    .filter(|n| n.attribute("class") == Some("series"))
                    .map(|n| n.attribute("data-name").unwrap_or("").to_string())
                    .collect()
            })
            .collect()
    }

    #[test]
    fn nice_axes() {
        let a = Axis::new(0.0, 10.0, 5, true);
        assert_eq!(a.ticks, vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        assert_eq!((a.lo, a.hi, a.decimals), (0.0, 10.0, 0));
        let a = Axis::new(-0.13, 0.42, 5, true);
        assert!(
            (a.lo + 0.2).abs() < 1e-12 && (a.hi - 0.6).abs() < 1e-12,
            "{a:?}"
        );
        assert_eq!(a.decimals, 1);
        assert_eq!(a.label(-0.0), "0.0");
        assert_eq!(a.label(0.2), "0.2");
        let a = Axis::new(3.0, 3.0, 5, true);
        assert!(a.lo < 3.0 && a.hi > 3.0 && !a.ticks.is_empty());
        let a = Axis::new(f64::NAN, 1.0, 5, true);
        assert_eq!((a.lo, a.hi), (0.0, 1.0));
        let a = Axis::new(0.0, 0.003, 3, true);
        assert_eq!(a.decimals, 3);
    }

    #[test]
    fn line_and_bar_figure_is_valid_svg_with_every_series() {
        let pts: Vec<(f64, f64)> = (0..50)
            .map(|i| (i as f64 * 0.1, (i as f64).sin()))
            .collect();
        let mut gap = pts.clone();
        gap[10].1 = f64::NAN;
        let line = LineChart {
            title: "Height <z> & more".into(),
            x_label: "time (s)".into(),
            y_label: "z (m)".into(),
            series: vec![
                Series::new("pid", pts.clone())
                    .with_band(pts.iter().map(|p| (p.0, p.1 - 0.1, p.1 + 0.1)).collect()),
                Series::new("wac \"best\"", gap).dashed(),
            ],
            ref_lines: vec![RefLine::y(0.5, "band"), RefLine::x(2.0, "gust")],
            ref_points: vec![RefPoint {
                x: 0.0,
                y: 0.0,
                label: "start".into(),
            }],
            equal_aspect: false,
        };
        let xy = LineChart {
            title: "Top view".into(),
            x_label: "x (m)".into(),
            y_label: "y (m)".into(),
            series: vec![Series::new("pid", vec![(0.0, 0.0), (0.1, 0.4)])],
            equal_aspect: true,
            ..LineChart::default()
        };
        let bar = BarChart {
            title: "Mean deviation".into(),
            x_label: "axis".into(),
            y_label: "m".into(),
            categories: vec!["x".into(), "y".into(), "z".into()],
            series: vec![
                BarSeries {
                    name: "pid".into(),
                    values: vec![0.1, 0.2, 0.05],
                    errors: vec![0.01, 0.02, 0.0],
                },
                BarSeries {
                    name: "ddpg".into(),
                    values: vec![0.3, f64::NAN, -0.1],
                    errors: vec![],
                },
            ],
        };
        let f = Figure::new(
            "A & B",
            2,
            vec![Panel::Line(line), Panel::Line(xy), Panel::Bar(bar)],
        );
        let svg = f.to_svg();
        assert_eq!(
            series_names(&svg),
            vec![
                vec!["pid".to_string(), "wac \"best\"".to_string()],
                vec!["pid".to_string()],
                vec!["pid".to_string(), "ddpg".to_string()],
            ]
        );
        let doc = roxmltree::Document::parse(&svg).unwrap();
        let ids: Vec<&str> = doc
            .descendants()
            .filter_map(|n| n.attribute("id"))
            .collect();
        let mut uniq = ids.clone();
        uniq.sort_unstable();
        uniq.dedup();
        assert_eq!(ids.len(), uniq.len(), "ids are unique: {ids:?}");
        // The NaN point splits the dashed line into two pieces.
        let dashed = doc
            .descendants()
            .find(|n| n.attribute("data-name") == Some("wac \"best\""))
            .unwrap();
        let d = dashed
            .first_element_child()
            .unwrap()
            .attribute("d")
            .unwrap();
        assert_eq!(d.matches('M').count(), 2);
        assert!(
            doc.descendants()
                .any(|n| n.attribute("class") == Some("band"))
        );
        assert!(svg.contains("Height &lt;z&gt; &amp; more"));
    }

    #[test]
    fn equal_aspect_has_equal_scales() {
        let c = LineChart {
            series: vec![Series::new("a", vec![(0.0, 0.0), (10.0, 1.0)])],
            equal_aspect: true,
            ..LineChart::default()
        };
        let svg = Figure::new("", 1, vec![Panel::Line(c)]).to_svg();
        let doc = roxmltree::Document::parse(&svg).unwrap();
        let d = doc
            .descendants()
            .find(|n| n.attribute("data-name") == Some("a"))
            .and_then(|n| n.first_element_child())
            .and_then(|n| n.attribute("d"))
            .unwrap()
            .to_string();
        let nums: Vec<f64> = d
            .split(['M', 'L', ' '])
            .filter(|s| !s.is_empty())
            .map(|s| s.parse().unwrap())
            .collect();
        let (dx, dy) = (nums[2] - nums[0], nums[1] - nums[3]);
        assert!((dx / dy - 10.0).abs() < 0.01, "{dx} {dy}");
    }

    #[test]
    fn values_and_slugs() {
        assert_eq!(fmt_value(0.04567), "0.0457");
        assert_eq!(fmt_value(1234.4), "1234");
        assert_eq!(fmt_value(f64::NAN), "-");
        assert_eq!(slug("Pitch (deg) / roll"), "pitch-deg-roll");
        assert_eq!(slug("--"), "x");
    }
}
