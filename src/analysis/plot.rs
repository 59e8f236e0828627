//! Figures: line and scatter plots rendered with `plotters` into an RGB buffer and
//! written as PNG with `image`. Text uses the DejaVu Sans font shipped beside this file
//! (Bitstream Vera license, `DejaVuSans.LICENSE`), so plots have labels on any machine.

use super::AnalysisError;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::Path;

const W: u32 = 900;
const H: u32 = 650;

fn ensure_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, include_bytes!("DejaVuSans.ttf"))
            .unwrap_or_else(|_| panic!("the bundled DejaVu Sans font is valid"));
    });
}

fn plot_err(path: &Path) -> impl Fn(String) -> AnalysisError + '_ {
    move |message| AnalysisError::Output { path: path.to_owned(), message }
}

/// Writes an RGB buffer as PNG.
pub fn save_rgb(path: &Path, w: u32, h: u32, buf: Vec<u8>) -> Result<(), AnalysisError> {
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| plot_err(path)("buffer size".into()))?;
    img.save(path).map_err(|e| plot_err(path)(e.to_string()))
}

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Style {
    /// Solid line.
    Line,
    /// Dashed line.
    Dashed,
    /// Markers.
    Points,
}

/// One labelled series.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Points.
    pub points: Vec<(f64, f64)>,
    /// Drawing style.
    pub style: Style,
    /// Palette index.
    pub color: usize,
}

fn palette(k: usize) -> RGBColor {
    const P: [RGBColor; 9] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(23, 190, 207),
    ];
    P[k % P.len()]
}

/// A colour for `t` in [0, 1] (a viridis-like ramp).
pub fn ramp(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let stops =
        [(68.0, 1.0, 84.0), (59.0, 82.0, 139.0), (33.0, 145.0, 140.0), (94.0, 201.0, 98.0), (253.0, 231.0, 37.0)];
    let s = t * (stops.len() - 1) as f64;
    let k = (s.floor() as usize).min(stops.len() - 2);
    let f = s - k as f64;
    let mix = |a: f64, b: f64| (a + (b - a) * f) as u8;
    RGBColor(mix(stops[k].0, stops[k + 1].0), mix(stops[k].1, stops[k + 1].1), mix(stops[k].2, stops[k + 1].2))
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.filter(|v| v.is_finite()).fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi {
        (0.0, 1.0)
    } else if hi - lo < 1e-12 * hi.abs().max(1.0) {
        (lo - 0.5, hi + 0.5)
    } else {
        let pad = 0.05 * (hi - lo);
        (lo - pad, hi + pad)
    }
}

type Chart<'a, 'b> = ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;
type PlotResult<'b, T> = Result<T, DrawingAreaErrorKind<<BitMapBackend<'b> as DrawingBackend>::ErrorType>>;

/// Titled, labelled axes with a mesh on `area`. An axis whose label starts with
/// `log10 ` holds decimal logarithms: it is drawn as a log axis, its ticks reading the
/// values themselves (1, 10, 100) and its label without the prefix.
fn axes<'a, 'b>(
    area: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    x: (f64, f64),
    y: (f64, f64),
) -> PlotResult<'b, Chart<'a, 'b>> {
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
    let (xlog, xlabel) = log_axis(xlabel);
    let (ylog, ylabel) = log_axis(ylabel);
    // On a log axis, about one tick a decade.
    let count = |log: bool, r: (f64, f64)| if log { ((r.1 - r.0).ceil() as usize + 1).clamp(2, 12) } else { 10 };
    let fx = move |v: &f64| tick(if xlog { 10f64.powf(*v) } else { *v });
    let fy = move |v: &f64| tick(if ylog { 10f64.powf(*v) } else { *v });
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .y_desc(ylabel)
        .x_labels(count(xlog, x))
        .y_labels(count(ylog, y))
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .label_style(("sans-serif", 15))
        .draw()?;
    Ok(chart)
}

/// Whether `label` names a log axis (`log10 ...`), and the label to print.
fn log_axis(label: &str) -> (bool, &str) {
    match label.strip_prefix("log10 ") {
        Some(rest) => (true, rest),
        None => (false, label),
    }
}

/// An axis tick: at most four significant digits, no trailing zeros or point.
fn tick(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let mag = v.abs().log10().floor();
    if !(-4.0..6.0).contains(&mag) {
        return format!("{v:.1e}");
    }
    let decimals = (3.0 - mag).max(0.0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s }
}

/// The corner of the plot area with the fewest points, for the legend.
fn emptiest_corner(series: &[Series], x: (f64, f64), y: (f64, f64)) -> SeriesLabelPosition {
    let (xm, ym) = (0.5 * (x.0 + x.1), 0.5 * (y.0 + y.1));
    let mut n = [0usize; 4]; // upper left, upper right, lower left, lower right
    for &(px, py) in series.iter().flat_map(|s| &s.points) {
        n[2 * (py < ym) as usize + (px >= xm) as usize] += 1;
    }
    let k = (0..4).min_by_key(|&k| (n[k], [1, 0, 3, 2][k])).unwrap_or(1);
    [
        SeriesLabelPosition::UpperLeft,
        SeriesLabelPosition::UpperRight,
        SeriesLabelPosition::LowerLeft,
        SeriesLabelPosition::LowerRight,
    ][k]
        .clone()
}

/// A line / marker plot with axes, labels and a legend.
pub fn xy(path: &Path, title: &str, xlabel: &str, ylabel: &str, series: &[Series]) -> Result<(), AnalysisError> {
    ensure_font();
    let (x0, x1) = bounds(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
    let (y0, y1) = bounds(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
    let mut buf = vec![255u8; (W * H * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (W, H)).into_drawing_area();
        let e = |x: &dyn std::fmt::Display| plot_err(path)(x.to_string());
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let mut chart = axes(&root, title, xlabel, ylabel, (x0, x1), (y0, y1)).map_err(|x| e(&x))?;
        for s in series {
            let c = palette(s.color);
            let drawn = match s.style {
                Style::Line => chart.draw_series(LineSeries::new(s.points.clone(), c.stroke_width(2))),
                Style::Dashed => chart.draw_series(DashedLineSeries::new(s.points.clone(), 8, 5, c.stroke_width(2))),
                Style::Points => chart.draw_series(s.points.iter().map(|&p| Circle::new(p, 3, c.filled()))),
            }
            .map_err(|x| e(&x))?;
            // A series with an empty label (error bars, markers of a line) has no legend row.
            // Its swatch drawn in its own style, so that a dashed and a solid line of one
            // colour can be told apart.
            if !s.label.is_empty() {
                let (first, second, dot) = match s.style {
                    Style::Line => ((0, 12), (12, 24), 0),
                    Style::Dashed => ((0, 8), (14, 24), 0),
                    Style::Points => ((12, 12), (12, 12), 4),
                };
                drawn.label(s.label.clone()).legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + PathElement::new(vec![(first.0, 0), (first.1, 0)], c.stroke_width(3))
                        + PathElement::new(vec![(second.0, 0), (second.1, 0)], c.stroke_width(3))
                        + Circle::new((12, 0), dot, c.filled())
                });
            }
        }
        chart
            .configure_series_labels()
            .position(emptiest_corner(series, (x0, x1), (y0, y1)))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
    }
    save_rgb(path, W, H, buf)
}

/// An image of the camera's field `extent_mm` (x0, x1, z0, z1) drawn on axes in mm, its
/// row 0 at the top (`z1`); white pixels are left as the background.
pub fn raster(path: &Path, title: &str, img: &image::RgbImage, extent_mm: [f64; 4]) -> Result<(), AnalysisError> {
    ensure_font();
    let [x0, x1, z0, z1] = extent_mm;
    let (px, pz) = ((x1 - x0) / img.width() as f64, (z1 - z0) / img.height() as f64);
    let mut buf = vec![255u8; (W * H * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (W, H)).into_drawing_area();
        let e = |x: &dyn std::fmt::Display| plot_err(path)(x.to_string());
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let mut chart = axes(&root, title, "X (mm)", "Z (mm)", (x0, x1), (z0, z1)).map_err(|x| e(&x))?;
        let cells = img.enumerate_pixels().filter(|(_, _, p)| p.0 != [255, 255, 255]).map(|(c, r, p)| {
            let (x, z) = (x0 + c as f64 * px, z1 - r as f64 * pz);
            Rectangle::new([(x, z), (x + px, z - pz)], RGBColor(p[0], p[1], p[2]).filled())
        });
        chart.draw_series(cells).map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
    }
    save_rgb(path, W, H, buf)
}

/// A scatter plot coloured by a value, with a labelled colour bar.
#[allow(clippy::too_many_arguments)]
pub fn scatter(
    path: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    points: &[(f64, f64, f64)],
    value_label: &str,
    vmin: f64,
    vmax: f64,
) -> Result<(), AnalysisError> {
    ensure_font();
    let (x0, x1) = bounds(points.iter().map(|p| p.0));
    let (y0, y1) = bounds(points.iter().map(|p| p.1));
    let mut buf = vec![255u8; (W * H * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (W, H)).into_drawing_area();
        let e = |x: &dyn std::fmt::Display| plot_err(path)(x.to_string());
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let (main, bar) = root.split_horizontally(W - 110);
        let mut chart = axes(&main, title, xlabel, ylabel, (x0, x1), (y0, y1)).map_err(|x| e(&x))?;
        let span = (vmax - vmin).max(1e-30);
        chart
            .draw_series(points.iter().map(|&(x, y, v)| Circle::new((x, y), 2, ramp((v - vmin) / span).filled())))
            .map_err(|x| e(&x))?;
        let mut cb = ChartBuilder::on(&bar)
            .margin_top(50)
            .margin_bottom(65)
            .margin_right(10)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..1.0, vmin..vmax)
            .map_err(|x| e(&x))?;
        cb.configure_mesh()
            .disable_x_mesh()
            .disable_x_axis()
            .y_desc(value_label)
            .y_label_formatter(&|v| tick(*v))
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(|x| e(&x))?;
        let steps = 100;
        cb.draw_series((0..steps).map(|k| {
            let a = vmin + span * k as f64 / steps as f64;
            let b = vmin + span * (k + 1) as f64 / steps as f64;
            Rectangle::new([(0.0, a), (1.0, b)], ramp(k as f64 / steps as f64).filled())
        }))
        .map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
    }
    save_rgb(path, W, H, buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ticks read as numbers: no trailing point or zeros, exponents only far from 1.
    #[test]
    fn ticks_read_as_numbers() {
        let cases = [(6.0, "6"), (1.5, "1.5"), (-2.0, "-2"), (0.0, "0"), (0.125, "0.125"), (12345.0, "12345")];
        for (v, want) in cases {
            assert_eq!(tick(v), want, "{v}");
        }
        assert_eq!(tick(2.5e-5), "2.5e-5");
        assert_eq!(tick(3.0e7), "3.0e7");
    }

    /// The legend goes to the corner without data: here the points fill all but the
    /// upper right.
    #[test]
    fn the_legend_takes_the_emptiest_corner() {
        let points = vec![(0.1, 0.1), (0.2, 0.9), (0.9, 0.2), (0.15, 0.8), (0.8, 0.1)];
        let s = [Series { label: "a".into(), points, style: Style::Points, color: 0 }];
        assert!(matches!(emptiest_corner(&s, (0.0, 1.0), (0.0, 1.0)), SeriesLabelPosition::UpperRight));
        let low = vec![(0.9, 0.9), (0.1, 0.9), (0.1, 0.1)];
        let s = [Series { label: "b".into(), points: low, style: Style::Line, color: 1 }];
        assert!(matches!(emptiest_corner(&s, (0.0, 1.0), (0.0, 1.0)), SeriesLabelPosition::LowerRight));
    }
}
