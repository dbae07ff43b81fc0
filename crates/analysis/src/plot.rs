//! Small hand-written SVG figures (line charts, polar plots, histograms) in the style of a
//! paper figure, and their PNG rasterisation with `resvg`.
//!
//! Why hand-written rather than `plotters`: the polar plot of Fig. 6 is not a plotters chart
//! type, gaps and fall markers need exact control, and plain SVG text keeps the files small
//! and diffable. PNGs come from rasterising that same SVG, so both always agree.

use std::fmt::Write as _;
use std::sync::{Arc, OnceLock};

use crate::error::AnalysisError;

/// Line colours (Tableau 10), one per policy.
pub const PALETTE: [&str; 8] = [
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf",
];

pub fn color(i: usize) -> &'static str {
    PALETTE[i % PALETTE.len()]
}

const FONT: &str = "DejaVu Sans, Arial, Helvetica, sans-serif";

/// Escapes text for SVG/HTML.
pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// An SVG document being written.
pub struct Svg {
    pub w: f64,
    pub h: f64,
    body: String,
}

impl Svg {
    pub fn new(w: f64, h: f64) -> Self {
        let mut s = Svg {
            w,
            h,
            body: String::new(),
        };
        s.raw(&format!(
            "<rect x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\" fill=\"white\"/>"
        ));
        s
    }

    pub fn raw(&mut self, s: &str) {
        self.body.push_str(s);
        self.body.push('\n');
    }

    pub fn line(&mut self, x1: f64, y1: f64, x2: f64, y2: f64, stroke: &str, width: f64) {
        self.raw(&format!(
            "<line x1=\"{x1:.2}\" y1=\"{y1:.2}\" x2=\"{x2:.2}\" y2=\"{y2:.2}\" stroke=\"{stroke}\" stroke-width=\"{width}\"/>"
        ));
    }

    pub fn dashed(&mut self, x1: f64, y1: f64, x2: f64, y2: f64, stroke: &str, width: f64) {
        self.raw(&format!(
            "<line x1=\"{x1:.2}\" y1=\"{y1:.2}\" x2=\"{x2:.2}\" y2=\"{y2:.2}\" stroke=\"{stroke}\" stroke-width=\"{width}\" stroke-dasharray=\"5,4\"/>"
        ));
    }

    /// A polyline; `pts` are drawn as one path.
    pub fn polyline(&mut self, pts: &[(f64, f64)], stroke: &str, width: f64, closed: bool) {
        if pts.len() < 2 {
            return;
        }
        let mut d = String::new();
        for (k, (x, y)) in pts.iter().enumerate() {
            let _ = write!(d, "{}{x:.2},{y:.2} ", if k == 0 { "M" } else { "L" });
        }
        if closed {
            d.push('Z');
        }
        self.raw(&format!(
            "<path d=\"{d}\" fill=\"none\" stroke=\"{stroke}\" stroke-width=\"{width}\" stroke-linejoin=\"round\"/>"
        ));
    }

    pub fn circle(&mut self, x: f64, y: f64, r: f64, fill: &str, stroke: &str) {
        self.raw(&format!(
            "<circle cx=\"{x:.2}\" cy=\"{y:.2}\" r=\"{r}\" fill=\"{fill}\" stroke=\"{stroke}\"/>"
        ));
    }

    /// An x-shaped marker.
    pub fn cross(&mut self, x: f64, y: f64, r: f64, stroke: &str) {
        self.line(x - r, y - r, x + r, y + r, stroke, 2.0);
        self.line(x - r, y + r, x + r, y - r, stroke, 2.0);
    }

    pub fn rect(&mut self, x: f64, y: f64, w: f64, h: f64, fill: &str, stroke: &str) {
        self.raw(&format!(
            "<rect x=\"{x:.2}\" y=\"{y:.2}\" width=\"{:.2}\" height=\"{:.2}\" fill=\"{fill}\" stroke=\"{stroke}\"/>",
            w.max(0.0),
            h.max(0.0)
        ));
    }

    /// Text; `anchor` is start, middle or end.
    pub fn text(&mut self, x: f64, y: f64, size: f64, anchor: &str, s: &str) {
        self.raw(&format!(
            "<text x=\"{x:.2}\" y=\"{y:.2}\" font-size=\"{size}\" text-anchor=\"{anchor}\">{}</text>",
            esc(s)
        ));
    }

    /// Text rotated by -90 deg about its anchor (y-axis labels).
    pub fn vtext(&mut self, x: f64, y: f64, size: f64, s: &str) {
        self.raw(&format!(
            "<text x=\"{x:.2}\" y=\"{y:.2}\" font-size=\"{size}\" text-anchor=\"middle\" transform=\"rotate(-90 {x:.2} {y:.2})\">{}</text>",
            esc(s)
        ));
    }

    pub fn finish(self) -> String {
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"{FONT}\" fill=\"black\">\n{}</svg>\n",
            self.body,
            w = self.w,
            h = self.h
        )
    }
}

/// About `n` round tick values covering [lo, hi].
pub fn nice_ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    if !(lo.is_finite() && hi.is_finite()) || hi <= lo {
        return vec![lo];
    }
    let raw = (hi - lo) / n.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let start = (lo / step).ceil() * step;
    let mut v = Vec::new();
    let mut x = start;
    while x <= hi + step * 1e-9 {
        v.push(if x.abs() < step * 1e-9 { 0.0 } else { x });
        x += step;
    }
    v
}

/// A tick label without trailing zeros.
pub fn fmt_tick(x: f64) -> String {
    let s = format!("{x:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

/// A data series of a line chart; non-finite y values break the line (gaps).
pub struct Series {
    pub label: String,
    pub color: String,
    pub points: Vec<(f64, f64)>,
    pub dashed: bool,
}

/// A vertical marker line with a label.
pub struct VLine {
    pub x: f64,
    pub label: String,
    pub color: String,
}

/// One panel of a line chart.
pub struct Panel {
    pub title: String,
    pub xlabel: String,
    pub ylabel: String,
    pub series: Vec<Series>,
    pub vlines: Vec<VLine>,
    /// Horizontal reference lines (y, label).
    pub hlines: Vec<(f64, String)>,
    /// Point markers (x, y, colour, label for the legend or empty).
    pub markers: Vec<(f64, f64, String)>,
    pub y_range: Option<(f64, f64)>,
}

impl Panel {
    pub fn new(title: &str, xlabel: &str, ylabel: &str) -> Self {
        Panel {
            title: title.into(),
            xlabel: xlabel.into(),
            ylabel: ylabel.into(),
            series: Vec::new(),
            vlines: Vec::new(),
            hlines: Vec::new(),
            markers: Vec::new(),
            y_range: None,
        }
    }

    /// Draws the panel into the box (x0, y0, w, h) of `svg`, axes and legend included.
    pub fn draw(&self, svg: &mut Svg, x0: f64, y0: f64, w: f64, h: f64) {
        let (ml, mr, mt, mb) = (70.0, 20.0, 34.0, 50.0);
        let (px, py, pw, ph) = (x0 + ml, y0 + mt, w - ml - mr, h - mt - mb);
        let finite = |v: f64| v.is_finite();
        let xs = self
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.0))
            .chain(self.vlines.iter().map(|v| v.x))
            .filter(|v| finite(*v));
        let (mut xlo, mut xhi) = minmax(xs);
        let (mut ylo, mut yhi) = match self.y_range {
            Some(r) => r,
            None => minmax(
                self.series
                    .iter()
                    .flat_map(|s| s.points.iter().map(|p| p.1))
                    .chain(self.hlines.iter().map(|h| h.0))
                    .chain(self.markers.iter().map(|m| m.1))
                    .filter(|v| finite(*v)),
            ),
        };
        if !(xlo.is_finite() && xhi > xlo) {
            (xlo, xhi) = (0.0, 1.0);
        }
        if !(ylo.is_finite() && yhi.is_finite()) {
            (ylo, yhi) = (0.0, 1.0);
        }
        if yhi - ylo < 1e-9 {
            ylo -= 0.5;
            yhi += 0.5;
        }
        if self.y_range.is_none() {
            let pad = 0.05 * (yhi - ylo);
            ylo -= pad;
            yhi += pad;
        }
        let sx = |x: f64| px + (x - xlo) / (xhi - xlo) * pw;
        let sy = |y: f64| py + ph - (y - ylo) / (yhi - ylo) * ph;
        svg.text(px + pw / 2.0, y0 + 20.0, 15.0, "middle", &self.title);
        // grid and ticks
        for t in nice_ticks(ylo, yhi, 5) {
            let y = sy(t);
            svg.line(px, y, px + pw, y, "#e4e4e4", 1.0);
            svg.line(px - 5.0, y, px, y, "black", 1.0);
            svg.text(px - 8.0, y + 4.0, 12.0, "end", &fmt_tick(t));
        }
        for t in nice_ticks(xlo, xhi, 8) {
            let x = sx(t);
            svg.line(x, py, x, py + ph, "#e4e4e4", 1.0);
            svg.line(x, py + ph, x, py + ph + 5.0, "black", 1.0);
            svg.text(x, py + ph + 19.0, 12.0, "middle", &fmt_tick(t));
        }
        svg.rect(px, py, pw, ph, "none", "black");
        svg.text(px + pw / 2.0, y0 + h - 10.0, 13.0, "middle", &self.xlabel);
        svg.vtext(x0 + 18.0, py + ph / 2.0, 13.0, &self.ylabel);
        // the legend's box (drawn last, over the curves): in the inner corner of the plot that
        // covers the fewest points of the curves, top right when several tie
        let labels: Vec<&Series> = self.series.iter().filter(|s| !s.label.is_empty()).collect();
        let lw = labels
            .iter()
            .map(|s| s.label.chars().count())
            .max()
            .unwrap_or(0) as f64
            * 7.0
            + 40.0;
        let lh = labels.len() as f64 * 18.0 + 8.0;
        let screen: Vec<Vec<(f64, f64)>> = self
            .series
            .iter()
            .map(|s| {
                s.points
                    .iter()
                    .map(|&(x, y)| {
                        if x.is_finite() && y.is_finite() {
                            (sx(x), sy(y.clamp(ylo, yhi)))
                        } else {
                            (f64::NAN, f64::NAN)
                        }
                    })
                    .collect()
            })
            .collect();
        let corners = [
            (px + pw - lw - 8.0, py + 8.0),
            (px + 8.0, py + 8.0),
            (px + pw - lw - 8.0, py + ph - lh - 8.0),
            (px + 8.0, py + ph - lh - 8.0),
        ];
        let (lx, ly) = corners
            .iter()
            .copied()
            .min_by_key(|&(cx, cy)| covered_points(&screen, (cx, cy, lw, lh)))
            .unwrap_or(corners[0]);
        for (y, label) in &self.hlines {
            if *y >= ylo && *y <= yhi {
                let ys = sy(*y);
                svg.dashed(px, ys, px + pw, ys, "#777", 1.0);
                // a label the legend would cover or touch goes to the line's left end
                let label_w = label.chars().count() as f64 * 6.5;
                let covered = !labels.is_empty()
                    && ys + 2.0 >= ly
                    && ys - 15.0 <= ly + lh
                    && px + pw - 4.0 >= lx
                    && px + pw - 4.0 - label_w <= lx + lw;
                if covered {
                    svg.text(px + 4.0, ys - 4.0, 11.0, "start", label);
                } else {
                    svg.text(px + pw - 4.0, ys - 4.0, 11.0, "end", label);
                }
            }
        }
        for (k, v) in self.vlines.iter().enumerate() {
            let x = sx(v.x);
            svg.dashed(x, py, x, py + ph, &v.color, 1.5);
            svg.text(
                x + 4.0,
                py + 14.0 + 14.0 * k as f64,
                11.0,
                "start",
                &v.label,
            );
        }
        for (s, pts) in self.series.iter().zip(&screen) {
            let mut run: Vec<(f64, f64)> = Vec::new();
            let flush = |run: &mut Vec<(f64, f64)>, svg: &mut Svg| {
                if run.len() >= 2 {
                    let mut d = String::new();
                    for (k, (x, y)) in run.iter().enumerate() {
                        let _ = write!(d, "{}{x:.2},{y:.2} ", if k == 0 { "M" } else { "L" });
                    }
                    svg.raw(&format!(
                        "<path d=\"{d}\" fill=\"none\" stroke=\"{}\" stroke-width=\"2\" stroke-linejoin=\"round\"{}/>",
                        s.color,
                        if s.dashed { " stroke-dasharray=\"6,4\"" } else { "" }
                    ));
                }
                run.clear();
            };
            for &(x, y) in pts {
                if x.is_finite() && y.is_finite() {
                    run.push((x, y));
                } else {
                    flush(&mut run, svg);
                }
            }
            flush(&mut run, svg);
        }
        for (x, y, c) in &self.markers {
            if x.is_finite() && y.is_finite() {
                svg.circle(sx(*x), sy(*y), 5.0, c, "black");
            }
        }
        // the legend, in the corner chosen above
        if !labels.is_empty() {
            svg.raw(&format!(
                "<rect x=\"{lx:.2}\" y=\"{ly:.2}\" width=\"{lw:.2}\" height=\"{lh:.2}\" fill=\"white\" fill-opacity=\"0.85\" stroke=\"#999\"/>"
            ));
            for (k, s) in labels.iter().enumerate() {
                let y = ly + 16.0 + k as f64 * 18.0;
                if s.dashed {
                    svg.dashed(lx + 6.0, y - 4.0, lx + 30.0, y - 4.0, &s.color, 2.0);
                } else {
                    svg.line(lx + 6.0, y - 4.0, lx + 30.0, y - 4.0, &s.color, 2.0);
                }
                svg.text(lx + 36.0, y, 12.0, "start", &s.label);
            }
        }
    }
}

/// How many points of the curves (screen coordinates; a NaN breaks a line) fall inside the box
/// (x, y, w, h) grown by 4 px: each segment is sampled at 16 points from its start (its end is
/// the next segment's start, a line's last point counts alone), so a line that only crosses the
/// box counts too.
fn covered_points(curves: &[Vec<(f64, f64)>], (x, y, w, h): (f64, f64, f64, f64)) -> usize {
    let inside =
        |(a, b): (f64, f64)| a >= x - 4.0 && a <= x + w + 4.0 && b >= y - 4.0 && b <= y + h + 4.0;
    let mut n = 0;
    for c in curves {
        for (k, &p) in c.iter().enumerate() {
            if !(p.0.is_finite() && p.1.is_finite()) {
                continue;
            }
            match c.get(k + 1) {
                Some(&q) if q.0.is_finite() && q.1.is_finite() => {
                    n += (0..16)
                        .map(|i| i as f64 / 16.0)
                        .filter(|t| inside((p.0 + t * (q.0 - p.0), p.1 + t * (q.1 - p.1))))
                        .count();
                }
                _ => n += usize::from(inside(p)),
            }
        }
    }
    n
}

fn minmax(it: impl Iterator<Item = f64>) -> (f64, f64) {
    it.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    })
}

/// Panels stacked vertically in one figure.
pub fn stacked(panels: &[Panel], w: f64, panel_h: f64) -> String {
    let mut svg = Svg::new(w, panel_h * panels.len() as f64);
    for (k, p) in panels.iter().enumerate() {
        p.draw(&mut svg, 0.0, k as f64 * panel_h, w, panel_h);
    }
    svg.finish()
}

static FONTS: OnceLock<Arc<resvg::usvg::fontdb::Database>> = OnceLock::new();

/// The fonts for text in PNGs: DejaVu (or any TTF under /usr/share/fonts) when present. With
/// none, text is left out of the PNG and the rest still renders.
fn fonts() -> Arc<resvg::usvg::fontdb::Database> {
    FONTS
        .get_or_init(|| {
            let mut db = resvg::usvg::fontdb::Database::new();
            let dirs = [
                "/usr/share/fonts/truetype/dejavu",
                "/usr/share/fonts/truetype",
                "/usr/share/fonts",
                "/usr/local/share/fonts",
            ];
            for d in dirs {
                load_dir(&mut db, std::path::Path::new(d), 0);
                if !db.is_empty() {
                    break;
                }
            }
            let families: Vec<String> = db
                .faces()
                .flat_map(|f| f.families.iter().map(|(n, _)| n.clone()))
                .collect();
            let pick = ["DejaVu Sans", "Liberation Sans", "Arial"]
                .into_iter()
                .find(|f| families.iter().any(|n| n == f))
                .map(str::to_string)
                .or_else(|| families.first().cloned());
            if let Some(f) = pick {
                db.set_sans_serif_family(f);
            }
            if db.is_empty() {
                tracing::warn!(
                    "no fonts found under /usr/share/fonts: PNGs are written without text"
                );
            }
            Arc::new(db)
        })
        .clone()
}

fn load_dir(db: &mut resvg::usvg::fontdb::Database, dir: &std::path::Path, depth: usize) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<_> = rd.flatten().map(|e| e.path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() && depth < 3 {
            load_dir(db, &p, depth + 1);
        } else if p
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("ttf") || e.eq_ignore_ascii_case("otf"))
            && let Ok(bytes) = std::fs::read(&p)
        {
            db.load_font_data(bytes);
        }
    }
}

/// Rasterises an SVG to PNG bytes at `scale` (2 for a crisp figure), with the system fonts.
pub fn svg_to_png(svg: &str, scale: f32) -> Result<Vec<u8>, AnalysisError> {
    svg_to_png_with(svg, scale, fonts())
}

/// [`svg_to_png`] with the given fonts (an empty database draws no text).
pub fn svg_to_png_with(
    svg: &str,
    scale: f32,
    fontdb: Arc<resvg::usvg::fontdb::Database>,
) -> Result<Vec<u8>, AnalysisError> {
    let opt = resvg::usvg::Options {
        fontdb,
        ..Default::default()
    };
    let tree =
        resvg::usvg::Tree::from_str(svg, &opt).map_err(|e| AnalysisError::Render(e.to_string()))?;
    let size = tree
        .size()
        .to_int_size()
        .scale_by(scale)
        .ok_or_else(|| AnalysisError::Render("the figure has no size".into()))?;
    let mut pix = resvg::tiny_skia::Pixmap::new(size.width(), size.height())
        .ok_or_else(|| AnalysisError::Render("cannot allocate the image".into()))?;
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::from_scale(scale, scale),
        &mut pix.as_mut(),
    );
    pix.encode_png()
        .map_err(|e| AnalysisError::Render(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panel_with_target(target: f64) -> String {
        let mut p = Panel::new("t", "x", "y");
        p.series.push(Series {
            label: "a run with a long legend entry".into(),
            color: "blue".into(),
            points: vec![(0.0, 0.1), (1.0, 0.15)],
            dashed: false,
        });
        p.hlines.push((target, "target".into()));
        stacked(&[p], 600.0, 300.0)
    }

    fn target_anchor(svg: &str) -> &str {
        let at = svg
            .find(">target</text>")
            .expect("the target's label is drawn");
        let start = svg[..at].rfind("<text").expect("in a text element");
        let tag = &svg[start..at];
        if tag.contains("text-anchor=\"start\"") {
            "start"
        } else {
            "end"
        }
    }

    /// The legend box's x: the first `<rect` with a white fill.
    fn legend_x(svg: &str) -> f64 {
        let at = svg
            .find("fill=\"white\" fill-opacity")
            .expect("a legend box is drawn");
        let start = svg[..at].rfind("<rect").expect("in a rect element");
        let tag = &svg[start..at];
        let x = tag
            .split("x=\"")
            .nth(1)
            .and_then(|r| r.split('"').next())
            .expect("the box has an x");
        x.parse().expect("a number")
    }

    #[test]
    fn the_legend_avoids_the_corner_the_curve_runs_through() {
        let panel = |points: Vec<(f64, f64)>| {
            let mut p = Panel::new("t", "x", "y");
            p.series.push(Series {
                label: "run".into(),
                color: "blue".into(),
                points,
                dashed: false,
            });
            stacked(&[p], 600.0, 300.0)
        };
        // falling: the top right corner is free, the legend stays there
        let falling = legend_x(&panel(vec![(0.0, 1.0), (0.5, 0.5), (1.0, 0.0)]));
        // rising to the top right corner: the legend moves to the left
        let rising = legend_x(&panel(vec![(0.0, 0.0), (0.5, 0.5), (1.0, 1.0)]));
        assert!(falling > 300.0, "legend at x = {falling}");
        assert!(rising < 100.0, "legend at x = {rising}");
    }

    #[test]
    fn a_target_label_under_the_legend_moves_to_the_left_end() {
        // the legend sits top right: a target at the top of the range is labelled on the left,
        // one at the bottom on the right as usual
        assert_eq!(target_anchor(&panel_with_target(0.3)), "start");
        assert_eq!(target_anchor(&panel_with_target(0.0)), "end");
    }
}
