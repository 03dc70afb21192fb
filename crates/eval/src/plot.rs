//! SVG plots of trajectories and time series, drawn with plotters' SVG backend.
//!
//! The building blocks are reusable by any command: a figure is a column of [`Panel`]s, each
//! either a [`TopView`] (x-y of trajectories in MAP, equal scale on both axes, optionally over
//! subsampled map points) or a [`TimeSeriesPanel`] (any number of named series against time,
//! e.g. per-axis position error, or ICP fitness and time per frame in `replay`).
//! [`write_svg`] renders a figure into a `String`; writing it to a file is the caller's job.
//! [`eval_figure`] builds the `maploc eval` figure from the ATE residuals.

use maploc_geom::{Point, StampedPose};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::ate::AteResiduals;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlotError {
    #[error("cannot draw the plot: {0}")]
    Draw(String),
    #[error("the figure has no panels")]
    NoPanels,
}

fn draw_err<E: std::fmt::Debug>(e: E) -> PlotError {
    PlotError::Draw(format!("{e:?}"))
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mark {
    Line,
    /// Dots of the given radius in pixels.
    Dots(u32),
}

/// A named series of `(x, y)` points (for a time series: `(t_s, value)`). Non-finite points
/// are skipped, so a gap (e.g. a rejected frame) can be passed as NaN.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub label: String,
    pub color: RGBColor,
    pub mark: Mark,
    pub points: Vec<(f64, f64)>,
}

impl Series {
    pub fn line(label: impl Into<String>, color: RGBColor, points: Vec<(f64, f64)>) -> Self {
        Series {
            label: label.into(),
            color,
            mark: Mark::Line,
            points,
        }
    }

    pub fn dots(label: impl Into<String>, color: RGBColor, points: Vec<(f64, f64)>) -> Self {
        Series {
            label: label.into(),
            color,
            mark: Mark::Dots(2),
            points,
        }
    }

    fn finite(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
    }
}

/// Trajectories seen from above: x (m) right, y (m) up, in MAP.
#[derive(Debug, Clone, PartialEq)]
pub struct TopView<'a> {
    pub title: String,
    pub trajectories: Vec<Series>,
    /// Map points drawn underneath in light grey (MAP frame); may be empty.
    pub map_points: &'a [Point],
    /// At most this many map points are drawn (every k-th point), to keep the SVG small.
    pub max_map_points: usize,
}

/// Series against time (s) on the x axis.
#[derive(Debug, Clone, PartialEq)]
pub struct TimeSeriesPanel {
    pub title: String,
    pub y_label: String,
    pub series: Vec<Series>,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Panel<'a> {
    TopView(TopView<'a>),
    TimeSeries(TimeSeriesPanel),
}

impl Panel<'_> {
    /// Relative height of the panel in the figure (a top view gets more room).
    fn weight(&self) -> u32 {
        match self {
            Panel::TopView(_) => 2,
            Panel::TimeSeries(_) => 1,
        }
    }
}

/// Figure size in pixels: a column of panels `width` wide; a time-series panel is
/// `unit_height` tall and a top view twice that.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FigureSize {
    pub width: u32,
    pub unit_height: u32,
}

impl Default for FigureSize {
    fn default() -> Self {
        FigureSize {
            width: 900,
            unit_height: 260,
        }
    }
}

/// Ground truth, estimate and x/y/z error colours used by [`eval_figure`].
pub const GT_COLOR: RGBColor = RGBColor(30, 30, 30);
pub const EST_COLOR: RGBColor = RGBColor(214, 39, 40);
pub const AXIS_COLORS: [RGBColor; 3] = [
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(31, 119, 180),
];
const MAP_COLOR: RGBColor = RGBColor(200, 200, 200);

/// Renders the panels top to bottom into an SVG document in `out` (replacing its contents).
pub fn write_svg(out: &mut String, panels: &[Panel], size: FigureSize) -> Result<(), PlotError> {
    if panels.is_empty() {
        return Err(PlotError::NoPanels);
    }
    out.clear();
    let units: u32 = panels.iter().map(Panel::weight).sum();
    let height = units * size.unit_height;
    {
        let root = SVGBackend::with_string(out, (size.width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let mut rest = root.clone();
        for p in panels {
            let h = (p.weight() * size.unit_height) as i32;
            let (area, below) = rest.split_vertically(h);
            match p {
                Panel::TopView(v) => draw_top_view(&area, v)?,
                Panel::TimeSeries(s) => draw_time_series(&area, s)?,
            }
            rest = below;
        }
        root.present().map_err(draw_err)?;
    }
    Ok(())
}

/// A range covering `lo..hi` with a margin, never empty.
fn padded(lo: f64, hi: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    let pad = if span > 0.0 {
        0.05 * span
    } else {
        0.5f64.max(lo.abs() * 0.1)
    };
    (lo - pad, hi + pad)
}

fn bounds<'a>(it: impl Iterator<Item = &'a Series>) -> ((f64, f64), (f64, f64)) {
    let mut x = (f64::INFINITY, f64::NEG_INFINITY);
    let mut y = (f64::INFINITY, f64::NEG_INFINITY);
    for s in it {
        for (a, b) in s.finite() {
            x = (x.0.min(a), x.1.max(a));
            y = (y.0.min(b), y.1.max(b));
        }
    }
    (x, y)
}

/// The legend of the series drawn so far, in the upper right corner.
fn draw_legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
) -> Result<(), PlotError> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(draw_err)
}

fn draw_series<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    s: &Series,
) -> Result<(), PlotError> {
    let color = s.color;
    let label = s.label.clone();
    match s.mark {
        Mark::Line => {
            chart
                .draw_series(LineSeries::new(s.finite(), color.stroke_width(2)))
                .map_err(draw_err)?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                });
        }
        Mark::Dots(r) => {
            chart
                .draw_series(s.finite().map(move |p| Circle::new(p, r, color.filled())))
                .map_err(draw_err)?
                .label(label)
                .legend(move |(x, y)| Circle::new((x + 9, y), r.max(3), color.filled()));
        }
    }
    Ok(())
}

fn draw_top_view<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    v: &TopView,
) -> Result<(), PlotError> {
    let stride = if v.max_map_points == 0 {
        usize::MAX
    } else {
        v.map_points.len().div_ceil(v.max_map_points).max(1)
    };
    let map: Vec<(f64, f64)> = v
        .map_points
        .iter()
        .step_by(stride.min(v.map_points.len().max(1)))
        .take(v.max_map_points)
        .map(|p| (f64::from(p.x), f64::from(p.y)))
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    // Frame the trajectories (the map may be much larger); keep one metre the same length on
    // both axes so shapes are not distorted.
    let ((x0, x1), (y0, y1)) = bounds(v.trajectories.iter());
    let (mut x0, mut x1) = padded(x0, x1);
    let (mut y0, mut y1) = padded(y0, y1);
    let (w, h) = area.dim_in_pixel();
    let (pw, ph) = (
        f64::from(w.saturating_sub(90).max(1)),
        f64::from(h.saturating_sub(80).max(1)),
    );
    let scale = ((x1 - x0) / pw).max((y1 - y0) / ph);
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    (x0, x1) = (cx - 0.5 * scale * pw, cx + 0.5 * scale * pw);
    (y0, y1) = (cy - 0.5 * scale * ph, cy + 0.5 * scale * ph);

    let mut chart = ChartBuilder::on(area)
        .caption(&v.title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("x (m, MAP)")
        .y_desc("y (m, MAP)")
        .draw()
        .map_err(draw_err)?;
    if !map.is_empty() {
        let in_view = map
            .into_iter()
            .filter(|&(x, y)| x >= x0 && x <= x1 && y >= y0 && y <= y1);
        chart
            .draw_series(in_view.map(|p| Circle::new(p, 1, MAP_COLOR.filled())))
            .map_err(draw_err)?
            .label("map points")
            .legend(|(x, y)| Circle::new((x + 9, y), 3, MAP_COLOR.filled()));
    }
    for s in &v.trajectories {
        draw_series(&mut chart, s)?;
    }
    draw_legend(&mut chart)
}

fn draw_time_series<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &TimeSeriesPanel,
) -> Result<(), PlotError> {
    let ((x0, x1), (y0, y1)) = bounds(p.series.iter());
    let (x0, x1) = if x1 > x0 { (x0, x1) } else { padded(x0, x1) };
    let (y0, y1) = padded(y0, y1);
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(p.y_label.as_str())
        .draw()
        .map_err(draw_err)?;
    for s in &p.series {
        draw_series(&mut chart, s)?;
    }
    draw_legend(&mut chart)
}

/// The `maploc eval` figure: top view of ground truth and (aligned) estimate, optionally over
/// map points, then the per-axis position error (est - gt, MAP axes, millimetres) over time,
/// then the rotation error (deg).
pub fn eval_figure<'a>(
    gt: &[StampedPose],
    residuals: &AteResiduals,
    map_points: &'a [Point],
) -> Vec<Panel<'a>> {
    let gt_xy = gt
        .iter()
        .map(|p| (p.pose.translation.x, p.pose.translation.y))
        .collect();
    let est_xy = residuals
        .residuals
        .iter()
        .map(|r| (r.est_position.x, r.est_position.y))
        .collect();
    let est_label = if residuals.alignment.is_some() {
        "estimate (aligned)"
    } else {
        "estimate"
    };
    let top = TopView {
        title: "Top view (MAP x-y)".into(),
        trajectories: vec![
            Series::line("ground truth", GT_COLOR, gt_xy),
            Series::line(est_label, EST_COLOR, est_xy),
        ],
        map_points,
        max_map_points: 20_000,
    };
    let axes = ["x", "y", "z"]
        .iter()
        .enumerate()
        .map(|(k, name)| {
            Series::line(
                format!("{name} error"),
                AXIS_COLORS[k],
                residuals
                    .residuals
                    .iter()
                    .map(|r| (r.t_s, 1e3 * r.error[k]))
                    .collect(),
            )
        })
        .collect();
    let rot = Series::line(
        "rotation error",
        EST_COLOR,
        residuals
            .residuals
            .iter()
            .map(|r| (r.t_s, r.rotation_error_deg))
            .collect(),
    );
    vec![
        Panel::TopView(top),
        Panel::TimeSeries(TimeSeriesPanel {
            title: "Position error per axis (estimate - ground truth)".into(),
            y_label: "error (mm)".into(),
            series: axes,
        }),
        Panel::TimeSeries(TimeSeriesPanel {
            title: "Rotation error".into(),
            y_label: "angle (deg)".into(),
            series: vec![rot],
        }),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ate::{ate_residuals, AteOptions};
    use maploc_geom::{MonoTime, Pose};
    use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};

    fn circle(n: i64, r: f64) -> Vec<StampedPose> {
        (0..n)
            .map(|k| {
                let a = k as f64 * 0.1;
                StampedPose {
                    t: MonoTime(k * 50_000_000),
                    pose: Isometry3::from_parts(
                        Translation3::new(r * a.cos(), r * a.sin(), 1.0),
                        UnitQuaternion::identity(),
                    ),
                }
            })
            .collect()
    }

    /// Counts `<polyline` elements (plotters draws a line series as one polyline).
    fn count(svg: &str, needle: &str) -> usize {
        svg.matches(needle).count()
    }

    #[test]
    fn eval_figure_draws_every_panel_and_series() {
        let gt = circle(64, 2.0);
        let est = circle(64, 2.05);
        let res = ate_residuals(&gt, &est, &AteOptions::default()).unwrap();
        let map: Vec<Point> = (0..50_000)
            .map(|k| {
                Point3::new(
                    (k % 100) as f32 * 0.05 - 2.5,
                    (k / 100) as f32 * 0.01 - 2.5,
                    0.0,
                )
            })
            .collect();
        let panels = eval_figure(&gt, &res, &map);
        assert_eq!(panels.len(), 3);
        let mut svg = String::new();
        write_svg(&mut svg, &panels, FigureSize::default()).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..80.min(svg.len())]);
        assert!(svg.contains(r#"width="900" height="1040""#));
        for text in [
            "Top view (MAP x-y)",
            "ground truth",
            "estimate",
            "x error",
            "z error",
            "Rotation error",
            "time (s)",
            "map points",
        ] {
            assert!(svg.contains(text), "missing {text}");
        }
        // 2 trajectories + 3 axes + rotation = 6 data polylines, plus legend samples.
        assert!(count(&svg, "<polyline") >= 6);
        // The map is subsampled to at most 20000 dots (plus one legend dot).
        let dots = count(&svg, "<circle");
        assert!(dots <= 20_001 && dots > 1000, "{dots}");
    }

    #[test]
    fn generic_time_series_panel_skips_gaps() {
        let panel = Panel::TimeSeries(TimeSeriesPanel {
            title: "ICP fitness".into(),
            y_label: "fitness (m^2)".into(),
            series: vec![Series::dots(
                "fitness",
                EST_COLOR,
                vec![(0.0, 1e-3), (0.1, f64::NAN), (0.2, 2e-3)],
            )],
        });
        let mut svg = String::new();
        write_svg(
            &mut svg,
            &[panel],
            FigureSize {
                width: 400,
                unit_height: 200,
            },
        )
        .unwrap();
        assert!(svg.contains("ICP fitness"));
        // Two finite points, one legend dot.
        assert_eq!(count(&svg, "<circle"), 3);
    }

    #[test]
    fn degenerate_inputs_still_draw() {
        // One pose: zero-size ranges must be padded, not fail.
        let gt = vec![StampedPose {
            t: MonoTime(0),
            pose: Pose::identity(),
        }];
        let res = ate_residuals(&gt, &gt, &AteOptions::default()).unwrap();
        let mut svg = String::new();
        write_svg(
            &mut svg,
            &eval_figure(&gt, &res, &[]),
            FigureSize::default(),
        )
        .unwrap();
        assert!(svg.contains("Top view"));
        assert_eq!(
            write_svg(&mut svg, &[], FigureSize::default()),
            Err(PlotError::NoPanels)
        );
    }
}
