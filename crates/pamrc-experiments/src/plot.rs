//! Figures (PNG, plotters) with a bundled open font (DejaVu Sans, `assets/fonts`), so nothing
//! depends on the fonts of the machine. A figure is a grid of [`Panel`]s of line or point
//! [`Series`], or a heat map.

use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use super::ExperimentError;

static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

/// Palette (colour-blind friendly, Okabe–Ito).
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
    RGBColor(240, 228, 66),
];

fn ensure_font() -> Result<(), ExperimentError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok()
            && plotters::style::register_font("sans-serif", FontStyle::Bold, FONT).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(ExperimentError::Plot("the bundled font could not be loaded".into()))
    }
}

fn plot_err<E: std::fmt::Display>(e: E) -> ExperimentError {
    ExperimentError::Plot(e.to_string())
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Style {
    /// Connected line.
    Line,
    /// Dots of this radius, px.
    Points(u32),
}

/// One data series.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label (empty: no legend entry).
    pub label: String,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
    /// Line or points.
    pub style: Style,
    /// Palette index.
    pub color: usize,
}

impl Series {
    /// A line.
    pub fn line(label: &str, points: Vec<(f64, f64)>, color: usize) -> Self {
        Self {
            label: label.into(),
            points,
            style: Style::Line,
            color,
        }
    }

    /// Dots.
    pub fn points(label: &str, points: Vec<(f64, f64)>, color: usize, radius: u32) -> Self {
        Self {
            label: label.into(),
            points,
            style: Style::Points(radius),
            color,
        }
    }
}

/// One panel of a figure.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    /// Title.
    pub title: String,
    /// x-axis label with unit.
    pub x_label: String,
    /// y-axis label with unit.
    pub y_label: String,
    /// Series.
    pub series: Vec<Series>,
    /// Logarithmic y axis.
    pub log_y: bool,
    /// Logarithmic x axis.
    pub log_x: bool,
}

impl Panel {
    /// A panel with labels and no series yet.
    pub fn new(title: &str, x_label: &str, y_label: &str) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            ..Self::default()
        }
    }

    /// Adds a series.
    pub fn with(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }

    /// Log y axis.
    pub fn log_y(mut self) -> Self {
        self.log_y = true;
        self
    }

    /// Log x axis.
    pub fn log_x(mut self) -> Self {
        self.log_x = true;
        self
    }
}

fn range(values: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && (!log || *v > 0.0)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return if log { (1e-3, 1.0) } else { (0.0, 1.0) };
    }
    if log {
        return (lo / 1.5, hi * 1.5);
    }
    if (hi - lo).abs() < 1e-12 {
        return (lo - 0.5, hi + 0.5);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

fn draw_panel(area: &DrawingArea<BitMapBackend<'_>, Shift>, panel: &Panel) -> Result<(), ExperimentError> {
    let xs = panel.series.iter().flat_map(|s| s.points.iter().map(|p| p.0));
    let ys = panel.series.iter().flat_map(|s| s.points.iter().map(|p| p.1));
    let (x0, x1) = range(xs, panel.log_x);
    let (y0, y1) = range(ys, panel.log_y);
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(&panel.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(64);
    macro_rules! draw {
        ($chart:expr) => {{
            let mut chart = $chart;
            chart
                .configure_mesh()
                .x_desc(panel.x_label.as_str())
                .y_desc(panel.y_label.as_str())
                .label_style(("sans-serif", 13))
                .axis_desc_style(("sans-serif", 15))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(plot_err)?;
            let mut any_label = false;
            for s in &panel.series {
                let color = PALETTE[s.color % PALETTE.len()];
                let pts = s.points.iter().copied().filter(|(x, y)| {
                    x.is_finite() && y.is_finite() && (!panel.log_x || *x > 0.0) && (!panel.log_y || *y > 0.0)
                });
                let anno = match s.style {
                    Style::Line => chart
                        .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                        .map_err(plot_err)?,
                    Style::Points(r) => chart
                        .draw_series(pts.map(|p| Circle::new(p, r, color.mix(0.7).filled())))
                        .map_err(plot_err)?,
                };
                if !s.label.is_empty() {
                    any_label = true;
                    anno.label(s.label.as_str())
                        .legend(move |(x, y)| Rectangle::new([(x, y - 4), (x + 14, y + 4)], color.filled()));
                }
            }
            if any_label {
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.85))
                    .border_style(RGBColor(180, 180, 180))
                    .label_font(("sans-serif", 13))
                    .draw()
                    .map_err(plot_err)?;
            }
        }};
    }
    // plotters labels a log axis at powers of ten only, so an axis spanning less than a
    // decade would carry no label at all: give it 1-2-5 (or 1..9) ticks.
    let log_x = || (x0..x1).log_scale().with_key_points(log_ticks(x0, x1));
    let log_y = || (y0..y1).log_scale().with_key_points(log_ticks(y0, y1));
    match (panel.log_x, panel.log_y) {
        (false, false) => draw!(builder.build_cartesian_2d(x0..x1, y0..y1).map_err(plot_err)?),
        (false, true) => draw!(builder.build_cartesian_2d(x0..x1, log_y()).map_err(plot_err)?),
        (true, false) => draw!(builder.build_cartesian_2d(log_x(), y0..y1).map_err(plot_err)?),
        (true, true) => draw!(builder.build_cartesian_2d(log_x(), log_y()).map_err(plot_err)?),
    }
    Ok(())
}

/// Tick values m·10^k in [lo, hi] (lo > 0) with m in {1, 2, 5}, or every m in 1..=9 when
/// that gives fewer than three; the ends themselves when even that gives fewer than two.
fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    if !(lo > 0.0 && hi > lo && hi.is_finite()) {
        return Vec::new();
    }
    let decades = lo.log10().floor() as i32..=hi.log10().ceil() as i32;
    let with = |mantissas: &[u32]| -> Vec<f64> {
        decades
            .clone()
            .flat_map(|k| mantissas.iter().map(move |m| format!("{m}e{k}")))
            .filter_map(|t| t.parse::<f64>().ok())
            .filter(|v| (lo..=hi).contains(v))
            .collect()
    };
    let ticks = with(&[1, 2, 5]);
    if ticks.len() >= 3 {
        return ticks;
    }
    let ticks = with(&[1, 2, 3, 4, 5, 6, 7, 8, 9]);
    if ticks.len() >= 2 {
        ticks
    } else {
        vec![lo, hi]
    }
}

/// Renders `panels` on a grid of `cols` columns into a PNG at `path`; each panel is
/// `panel_px` (width, height).
pub fn render(path: &Path, panels: &[Panel], cols: usize, panel_px: (u32, u32)) -> Result<(), ExperimentError> {
    ensure_font()?;
    let cols = cols.max(1);
    let rows = panels.len().div_ceil(cols).max(1);
    let size = (panel_px.0 * cols as u32, panel_px.1 * rows as u32);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let areas = root.split_evenly((rows, cols));
    for (area, panel) in areas.iter().zip(panels) {
        draw_panel(area, panel)?;
    }
    root.present().map_err(plot_err)?;
    Ok(())
}

/// A panel of stacked bars: one bar per category, one stack segment per series.
#[derive(Debug, Clone, Default)]
pub struct Bars {
    /// Title.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// Category names, left to right.
    pub categories: Vec<String>,
    /// (label, value per category), stacked bottom to top.
    pub stacks: Vec<(String, Vec<f64>)>,
}

/// Renders stacked-bar panels on a grid of `cols` columns into a PNG at `path`.
pub fn stacked_bars(path: &Path, panels: &[Bars], cols: usize, panel_px: (u32, u32)) -> Result<(), ExperimentError> {
    ensure_font()?;
    let cols = cols.max(1);
    let rows = panels.len().div_ceil(cols).max(1);
    let root = BitMapBackend::new(path, (panel_px.0 * cols as u32, panel_px.1 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    for (area, p) in root.split_evenly((rows, cols)).iter().zip(panels) {
        let n = p.categories.len();
        let top = (0..n)
            .map(|i| {
                p.stacks
                    .iter()
                    .map(|(_, v)| v.get(i).copied().unwrap_or(0.0).max(0.0))
                    .sum::<f64>()
            })
            .fold(0.0, f64::max)
            .max(1e-9);
        let mut chart = ChartBuilder::on(area)
            .caption(&p.title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(-0.5..(n as f64 - 0.5), 0.0..top * 1.25)
            .map_err(plot_err)?;
        let cats = p.categories.clone();
        chart
            .configure_mesh()
            .x_desc(p.x_label.as_str())
            .y_desc(p.y_label.as_str())
            .x_labels(n)
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 {
                    cats.get(i as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .label_style(("sans-serif", 12))
            .axis_desc_style(("sans-serif", 14))
            .disable_x_mesh()
            .draw()
            .map_err(plot_err)?;
        let mut base = vec![0.0; n];
        for (c, (label, values)) in p.stacks.iter().enumerate() {
            let color = PALETTE[c % PALETTE.len()];
            let rects: Vec<Rectangle<(f64, f64)>> = (0..n)
                .map(|i| {
                    let v = values.get(i).copied().unwrap_or(0.0).max(0.0);
                    let r = Rectangle::new(
                        [(i as f64 - 0.35, base[i]), (i as f64 + 0.35, base[i] + v)],
                        color.filled(),
                    );
                    base[i] += v;
                    r
                })
                .collect();
            chart
                .draw_series(rects)
                .map_err(plot_err)?
                .label(label.as_str())
                .legend(move |(x, y)| Rectangle::new([(x, y - 4), (x + 14, y + 4)], color.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(180, 180, 180))
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(plot_err)?;
    }
    root.present().map_err(plot_err)?;
    Ok(())
}

/// A heat map of `values[iy][ix]` over centres `xs` x `ys` (NaN cells left blank), with a
/// colour bar, into a PNG at `path`.
#[allow(clippy::too_many_arguments)]
pub fn heatmap(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    value_label: &str,
    xs: &[f64],
    ys: &[f64],
    values: &[Vec<f64>],
) -> Result<(), ExperimentError> {
    ensure_font()?;
    let root = BitMapBackend::new(path, (900, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let (main, bar) = root.split_horizontally(780);
    let (vmin, vmax) = range(values.iter().flatten().copied(), false);
    let half = |v: &[f64], i: usize| {
        if v.len() > 1 {
            (v[1] - v[0]).abs() / 2.0
        } else {
            0.5 + 0.0 * i as f64
        }
    };
    let (x0, x1) = (xs[0] - half(xs, 0), xs[xs.len() - 1] + half(xs, 0));
    let (y0, y1) = (ys[0] - half(ys, 0), ys[ys.len() - 1] + half(ys, 0));
    let mut chart = ChartBuilder::on(&main)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 15))
        .disable_mesh()
        .draw()
        .map_err(plot_err)?;
    let color = |v: f64| {
        let t = ((v - vmin) / (vmax - vmin)).clamp(0.0, 1.0);
        ViridisRGB::get_color(t)
    };
    let (hx, hy) = (half(xs, 0), half(ys, 0));
    for (iy, row) in values.iter().enumerate() {
        for (ix, &v) in row.iter().enumerate() {
            if v.is_finite() {
                let (cx, cy) = (xs[ix], ys[iy]);
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(cx - hx, cy - hy), (cx + hx, cy + hy)],
                        color(v).filled(),
                    )))
                    .map_err(plot_err)?;
            }
        }
    }
    let mut cb = ChartBuilder::on(&bar)
        .margin_top(40)
        .margin_bottom(52)
        .margin_right(8)
        .y_label_area_size(60)
        .caption(value_label, ("sans-serif", 13))
        .build_cartesian_2d(0.0..1.0, vmin..vmax)
        .map_err(plot_err)?;
    cb.configure_mesh()
        .disable_x_axis()
        .disable_mesh()
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(plot_err)?;
    let steps = 100;
    for i in 0..steps {
        let a = vmin + (vmax - vmin) * i as f64 / steps as f64;
        let b = vmin + (vmax - vmin) * (i + 1) as f64 / steps as f64;
        cb.draw_series(std::iter::once(Rectangle::new([(0.0, a), (1.0, b)], color(a).filled())))
            .map_err(plot_err)?;
    }
    root.present().map_err(plot_err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_axes_within_a_decade_get_ticks() {
        // The length-emulation NMSE axis: 0.02 .. 0.06 had no label at all.
        assert_eq!(log_ticks(0.018, 0.062), vec![0.02, 0.03, 0.04, 0.05, 0.06]);
        assert_eq!(log_ticks(0.05, 0.3), vec![0.05, 0.1, 0.2]);
        assert_eq!(
            log_ticks(100.0, 10_000.0),
            vec![100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0, 10_000.0]
        );
        assert_eq!(log_ticks(1.01, 1.05), vec![1.01, 1.05]);
        assert!(log_ticks(0.0, 1.0).is_empty());
    }

    #[test]
    fn renders_a_png_with_the_bundled_font() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.png");
        let panel = Panel::new("sine", "t (s)", "u (MPa)")
            .with(Series::line(
                "u",
                (0..50).map(|i| (i as f64, (i as f64 / 5.0).sin())).collect(),
                0,
            ))
            .with(Series::points("", vec![(1.0, 0.5)], 1, 3));
        render(&path, &[panel.clone(), panel.log_x()], 2, (400, 300)).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        let hm = dir.path().join("h.png");
        heatmap(
            &hm,
            "map",
            "x",
            "y",
            "v",
            &[1.0, 2.0],
            &[0.0, 1.0, 2.0],
            &[vec![1.0, 2.0], vec![f64::NAN, 3.0], vec![0.0, 1.0]],
        )
        .unwrap();
        assert!(std::fs::metadata(&hm).unwrap().len() > 1000);
        let bars = Bars {
            title: "b".into(),
            categories: vec!["50".into(), "75".into()],
            stacks: vec![("d1".into(), vec![0.5, 0.7]), ("d2".into(), vec![0.2, 0.1])],
            ..Bars::default()
        };
        let bp = dir.path().join("b.png");
        stacked_bars(&bp, &[bars], 1, (500, 400)).unwrap();
        assert!(std::fs::metadata(&bp).unwrap().len() > 1000);
    }
}
