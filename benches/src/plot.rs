//! SVG plots of the trade-off report through `plotters`: run time against an error with the
//! Pareto front and the default marked, log–log scaling series with their fitted slopes, and
//! speed-up against thread count.

use plotters::coord::Shift;
use plotters::coord::ranged1d::AsRangedCoord;
use plotters::prelude::*;
use std::error::Error;
use std::path::Path;

/// A plot's outcome; plotters' errors as text.
pub type PlotResult = Result<(), Box<dyn Error>>;

/// One point of a time-against-error plot.
#[derive(Clone, Debug)]
pub struct TradePoint {
    /// Label drawn next to the point (the knob and its value).
    pub label: String,
    /// The error (x axis).
    pub error: f64,
    /// Milliseconds per frame (y axis).
    pub ms: f64,
    /// Whether this is the default setting (drawn large and red).
    pub default: bool,
    /// Whether the point is on the Pareto front (drawn filled and joined by a line).
    pub front: bool,
}

/// A white 900×620 SVG page at `path`.
fn canvas(path: &Path) -> Result<DrawingArea<SVGBackend<'_>, Shift>, Box<dyn Error>> {
    let root = SVGBackend::new(path, (900, 620)).into_drawing_area();
    root.fill(&WHITE)?;
    Ok(root)
}

/// A chart on an SVG page with axes of coordinate types `X` and `Y`.
type Chart<'a, 'b, X, Y> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<X, Y>>;

/// The chart every plot here draws on: `title` over axes `x` and `y` (linear or log ranges).
fn chart<'a, 'b, X: AsRangedCoord, Y: AsRangedCoord>(
    root: &'a DrawingArea<SVGBackend<'b>, Shift>,
    title: &str,
    x: X,
    y: Y,
) -> Result<Chart<'a, 'b, X::CoordDescType, Y::CoordDescType>, Box<dyn Error>> {
    Ok(ChartBuilder::on(root)
        .caption(title, ("sans-serif", 18))
        .margin(14)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(x, y)?)
}

fn bounds(v: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let lo = v.clone().fold(f64::INFINITY, f64::min);
    let hi = v.fold(f64::NEG_INFINITY, f64::max);
    if lo.is_finite() && hi.is_finite() { (lo, hi) } else { (1.0, 10.0) }
}

/// Time against error on log–log axes. Errors of 0 are drawn at the axis floor (a decade
/// below the smallest positive error) and the caption says so.
pub fn trade_off(path: &Path, title: &str, error_name: &str, points: &[TradePoint]) -> PlotResult {
    let min_pos = points.iter().map(|p| p.error).filter(|&e| e > 0.0).fold(f64::INFINITY, f64::min);
    let floor = if min_pos.is_finite() { min_pos / 10.0 } else { 1e-9 };
    let x = |e: f64| if e > 0.0 { e } else { floor };
    let (x0, x1) = bounds(points.iter().map(|p| x(p.error)));
    let (y0, y1) = bounds(points.iter().map(|p| p.ms));
    let root = canvas(path)?;
    let mut chart =
        chart(&root, title, (x0 / 2.0..x1 * 2.0).log_scale(), (y0 / 1.5..y1 * 1.5).log_scale())?;
    chart
        .configure_mesh()
        .x_desc(format!("{error_name} (0 drawn at {floor:.1e})"))
        .y_desc("ms per frame (median)")
        .draw()?;
    let mut front: Vec<(f64, f64)> =
        points.iter().filter(|p| p.front).map(|p| (x(p.error), p.ms)).collect();
    front.sort_by(|a, b| a.0.total_cmp(&b.0));
    chart
        .draw_series(LineSeries::new(front, RED.mix(0.6).stroke_width(2)))?
        .label("Pareto front")
        .legend(|(a, b)| PathElement::new([(a, b), (a + 20, b)], RED));
    chart
        .draw_series(
            points.iter().filter(|p| !p.front).map(|p| Circle::new((x(p.error), p.ms), 4, BLUE)),
        )?
        .label("dominated")
        .legend(|(a, b)| Circle::new((a + 10, b), 4, BLUE));
    chart
        .draw_series(
            points
                .iter()
                .filter(|p| p.front)
                .map(|p| Circle::new((x(p.error), p.ms), 4, BLUE.filled())),
        )?
        .label("on the front")
        .legend(|(a, b)| Circle::new((a + 10, b), 4, BLUE.filled()));
    chart
        .draw_series(
            points
                .iter()
                .filter(|p| p.default)
                .map(|p| Circle::new((x(p.error), p.ms), 8, RED.stroke_width(3))),
        )?
        .label("default")
        .legend(|(a, b)| Circle::new((a + 10, b), 6, RED.stroke_width(3)));
    chart.draw_series(
        points.iter().map(|p| {
            Text::new(p.label.clone(), (x(p.error), p.ms), ("sans-serif", 11).into_font())
        }),
    )?;
    chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw()?;
    root.present()?;
    Ok(())
}

/// One series of a log–log scaling plot, with its fitted slope for the legend.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend name.
    pub name: String,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
    /// The fitted log–log slope, printed in the legend.
    pub slope: Option<f64>,
}

const PALETTE: [RGBColor; 6] = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];

/// Series on log–log axes, each with its slope in the legend.
pub fn log_log(
    path: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[Series],
) -> PlotResult {
    let all = || series.iter().flat_map(|s| s.points.iter()).filter(|p| p.0 > 0.0 && p.1 > 0.0);
    let (x0, x1) = bounds(all().map(|p| p.0));
    let (y0, y1) = bounds(all().map(|p| p.1));
    let root = canvas(path)?;
    let mut chart =
        chart(&root, title, (x0 / 1.5..x1 * 1.5).log_scale(), (y0 / 1.5..y1 * 1.5).log_scale())?;
    chart.configure_mesh().x_desc(x_desc).y_desc(y_desc).draw()?;
    for (k, s) in series.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        let pts: Vec<(f64, f64)> =
            s.points.iter().copied().filter(|p| p.0 > 0.0 && p.1 > 0.0).collect();
        let name = match s.slope {
            Some(b) => format!("{} (slope {b:.2})", s.name),
            None => s.name.clone(),
        };
        chart
            .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))?
            .label(name)
            .legend(move |(a, b)| PathElement::new([(a, b), (a + 20, b)], c));
        chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 4, c.filled())))?;
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw()?;
    root.present()?;
    Ok(())
}

/// Speed-up against thread count per series (`(threads, speed-up)` points) with the ideal
/// line y = x.
pub fn speed_up(path: &Path, title: &str, series: &[Series]) -> PlotResult {
    let tmax = series.iter().flat_map(|s| s.points.iter().map(|p| p.0)).fold(2.0, f64::max);
    let root = canvas(path)?;
    let mut chart = chart(&root, title, 0.8..tmax + 0.2, 0.0..tmax + 0.2)?;
    chart.configure_mesh().x_desc("threads").y_desc("speed-up over 1 thread").draw()?;
    chart
        .draw_series(LineSeries::new([(1.0, 1.0), (tmax, tmax)], BLACK.mix(0.4)))?
        .label("ideal")
        .legend(|(a, b)| PathElement::new([(a, b), (a + 20, b)], BLACK.mix(0.4)));
    for (k, s) in series.iter().enumerate() {
        let c = PALETTE[k % (PALETTE.len() - 1)];
        chart
            .draw_series(LineSeries::new(s.points.clone(), c.stroke_width(2)))?
            .label(s.name.clone())
            .legend(move |(a, b)| PathElement::new([(a, b), (a + 20, b)], c));
        chart.draw_series(s.points.iter().map(|&p| Circle::new(p, 4, c.filled())))?;
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw()?;
    root.present()?;
    Ok(())
}
