//! SVG plots of the report, drawn with `plotters` into strings, and the
//! small numeric helpers behind them (decimation, axis ranges).
//!
//! Every plot takes plain data (timelines of [`RunRecord`]s, world shapes,
//! stress points) and returns one `<svg>` element as a `String`, ready to be
//! inlined into HTML. Positions are in the `map` frame (metres), times in
//! seconds from the start of a run.

use crate::metrics::CONVERGED_LOCATION_M;
use crate::scenario::record::{RunRecord, StressPoint, StressResult, TimelinePoint};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use sim::{Shape, SolidKind, World};

/// Most points drawn per plot, over all its series.
pub const MAX_POINTS_PER_PLOT: usize = 1500;
/// Fewest points kept per series when many series share a plot.
pub const MIN_POINTS_PER_SERIES: usize = 100;
/// Floor of the logarithmic error axis, metres (errors below are drawn here).
pub const ERROR_FLOOR_M: f64 = 1e-3;
/// A gap this long (metres) between consecutive trajectory points breaks the
/// line (teleports, global-search jumps of the estimate).
pub const TRAJECTORY_BREAK_M: f64 = 1.0;
/// Updated scans averaged (centred window) when turning filter times into Hz.
pub const HZ_SMOOTHING_WINDOW: usize = 9;

/// Width of every plot, pixels.
pub(crate) const WIDTH: u32 = 720;
pub(crate) const MARGIN: u32 = 12;
pub(crate) const X_LABEL_AREA: u32 = 42;
pub(crate) const Y_LABEL_AREA: u32 = 62;

/// A plot could not be drawn (plotters reported an error, e.g. no usable
/// system font for the labels).
#[derive(Debug, thiserror::Error)]
#[error("could not draw the {what} plot: {reason}")]
pub struct PlotError {
    pub what: &'static str,
    pub reason: String,
}

pub(crate) type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// Runs `draw` on an SVG canvas of `size` pixels and returns the SVG text.
pub(crate) fn render(
    what: &'static str,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend, Shift>) -> DrawResult,
) -> Result<String, PlotError> {
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, size).into_drawing_area();
        let res = root
            .fill(&WHITE)
            .map_err(|e| Box::new(e) as Box<dyn std::error::Error>)
            .and_then(|_| draw(&root))
            .and_then(|_| root.present().map_err(|e| e.into()));
        res.map_err(|e| PlotError {
            what,
            reason: e.to_string(),
        })?;
    }
    Ok(buf)
}

// ---------------------------------------------------------------------------
// Decimation and ranges.

/// Indices of at most `max` (>= 2) evenly spaced elements of a sequence of
/// `len`, always keeping the first and the last, increasing and unique.
pub fn decimate_stride(len: usize, max: usize) -> Vec<usize> {
    let max = max.max(2);
    if len <= max {
        return (0..len).collect();
    }
    // k = 0..max-1 mapped onto 0..len-1; rounding down keeps them unique
    // because the step (len-1)/(max-1) is > 1.
    (0..max)
        .map(|k| ((k as u128 * (len as u128 - 1)) / (max as u128 - 1)) as usize)
        .collect()
}

/// Indices of at most `max` (>= 4) elements of `ys` that keep the shape of the
/// series: the first and the last, and in each of equal-width buckets the
/// smallest and the largest value (so spikes survive). Increasing and unique.
/// Non-finite values are treated as ordinary points (never chosen as extremes
/// over finite ones).
pub fn decimate_minmax(ys: &[f64], max: usize) -> Vec<usize> {
    let max = max.max(4);
    let len = ys.len();
    if len <= max {
        return (0..len).collect();
    }
    let buckets = (max - 2) / 2;
    let inner = len - 2; // elements 1..len-1
    let mut out = Vec::with_capacity(max);
    out.push(0);
    for b in 0..buckets {
        let lo = 1 + (b * inner) / buckets;
        let hi = 1 + ((b + 1) * inner) / buckets;
        if lo >= hi {
            continue;
        }
        let (mut imin, mut imax) = (lo, lo);
        for i in lo..hi {
            let v = ys[i];
            if !v.is_finite() {
                continue;
            }
            if !ys[imin].is_finite() || v < ys[imin] {
                imin = i;
            }
            if !ys[imax].is_finite() || v > ys[imax] {
                imax = i;
            }
        }
        let (a, c) = if imin <= imax {
            (imin, imax)
        } else {
            (imax, imin)
        };
        out.push(a);
        if c != a {
            out.push(c);
        }
    }
    out.push(len - 1);
    out
}

/// Linear axis range covering `[lo, hi]` with `frac` of the span added on
/// each side. Non-finite input gives `(0, 1)`; an empty span is widened to
/// +-5% of the value (at least +-0.5).
pub fn padded_range(lo: f64, hi: f64, frac: f64) -> (f64, f64) {
    if !lo.is_finite() || !hi.is_finite() || lo > hi {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    if span <= 0.0 {
        let w = (0.05 * lo.abs()).max(0.5);
        return (lo - w, hi + w);
    }
    (lo - frac * span, hi + frac * span)
}

/// Logarithmic axis range covering the positive finite `values` (values below
/// `floor` count as `floor`), widened to whole decades. No usable value gives
/// `(floor, 10 floor)`.
pub fn log_range(values: impl IntoIterator<Item = f64>, floor: f64) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for v in values {
        if v.is_finite() {
            let v = v.max(floor);
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if !lo.is_finite() {
        return (floor, 10.0 * floor);
    }
    let dlo = libm::floor(libm::log10(lo));
    let mut dhi = libm::ceil(libm::log10(hi));
    if dhi <= dlo {
        dhi = dlo + 1.0;
    }
    (libm::pow(10.0, dlo), libm::pow(10.0, dhi))
}

/// Ranges that contain `x` and `y` (metres) and give both axes the same
/// metres per pixel on a plotting area of `w` x `h` pixels: the axis with
/// room to spare is widened symmetrically.
pub fn equal_aspect(x: (f64, f64), y: (f64, f64), w: u32, h: u32) -> ((f64, f64), (f64, f64)) {
    let (w, h) = (f64::from(w.max(1)), f64::from(h.max(1)));
    let xs = (x.1 - x.0).max(1e-9);
    let ys = (y.1 - y.0).max(1e-9);
    let scale = (xs / w).max(ys / h); // metres per pixel
    let (cx, cy) = (0.5 * (x.0 + x.1), 0.5 * (y.0 + y.1));
    let (hx, hy) = (0.5 * scale * w, 0.5 * scale * h);
    ((cx - hx, cx + hx), (cy - hy, cy + hy))
}

/// Points per series when `series` share one plot.
pub fn per_series_budget(series: usize) -> usize {
    (MAX_POINTS_PER_PLOT / series.max(1)).max(MIN_POINTS_PER_SERIES)
}

/// Splits a path into pieces wherever consecutive points are farther apart
/// than `gap` metres.
fn split_at_jumps(points: &[(f64, f64)], gap: f64) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    for &p in points {
        if let Some(&q) = cur.last()
            && (p.0 - q.0).hypot(p.1 - q.1) > gap
        {
            out.push(std::mem::take(&mut cur));
        }
        cur.push(p);
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// Colour of the i-th series.
pub(crate) fn series_color(i: usize) -> RGBColor {
    const C: [RGBColor; 10] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        RGBColor(23, 190, 207),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(188, 189, 34),
        RGBColor(127, 127, 127),
    ];
    C[i % C.len()]
}

const KIDNAP_COLOR: RGBColor = RGBColor(230, 85, 13);

fn finite_or(v: f64, d: f64) -> f64 {
    if v.is_finite() { v } else { d }
}

// ---------------------------------------------------------------------------
// Trajectory over the world.

/// Estimate against ground truth in the x-y plane (equal aspect) over the
/// world's solids, for one or more runs of the same scenario. Kidnap landing
/// points (ground truth just after each teleport) are marked with crosses.
pub fn trajectory_svg(runs: &[&RunRecord], world: Option<&World>) -> Result<String, PlotError> {
    let budget = per_series_budget(2 * runs.len());
    let series: Vec<RunPaths> = runs.iter().map(|r| run_paths(r, budget)).collect();
    // Frame the robot's area; include the world when it is not much larger.
    let mut extent = Extent::default();
    for s in &series {
        for p in s.truth.iter().chain(&s.landings) {
            extent.grow(p.0, p.1);
        }
    }
    let mut shapes: Vec<(&Shape, SolidKind)> = Vec::new();
    if let Some(w) = world {
        let (bmin, bmax) = w.geometry.bounds();
        if bmax.x > bmin.x {
            extent.grow(bmin.x, bmin.y);
            extent.grow(bmax.x, bmax.y);
        }
        shapes = w
            .geometry
            .shapes()
            .iter()
            .zip(w.geometry.kinds().iter().copied())
            .collect();
    }
    for s in &series {
        for p in &s.estimate {
            extent.grow(p.0, p.1);
        }
    }
    let (x0, x1) = padded_range(extent.xlo, extent.xhi, 0.03);
    let (y0, y1) = padded_range(extent.ylo, extent.yhi, 0.03);
    let plot_w = WIDTH - 2 * MARGIN - Y_LABEL_AREA;
    let aspect = (y1 - y0) / (x1 - x0).max(1e-9);
    let plot_h = (f64::from(plot_w) * aspect).clamp(240.0, 720.0).round() as u32;
    let ((x0, x1), (y0, y1)) = equal_aspect((x0, x1), (y0, y1), plot_w, plot_h);
    let height = plot_h + 2 * MARGIN + X_LABEL_AREA;

    render("trajectory", (WIDTH, height), |root| {
        let mut chart = ChartBuilder::on(root)
            .margin(MARGIN)
            .x_label_area_size(X_LABEL_AREA)
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x (m, map)")
            .y_desc("y (m, map)")
            .draw()?;
        draw_solids(&mut chart, &shapes)?;
        draw_trajectories(&mut chart, &series)?;
        legend(&mut chart, SeriesLabelPosition::UpperRight)
    })
}

/// One run's paths in the x-y plane (`map` frame, metres), decimated.
struct RunPaths {
    seed: u64,
    /// The filter's estimate.
    estimate: Vec<(f64, f64)>,
    /// The ground truth.
    truth: Vec<(f64, f64)>,
    /// Kidnap landing points: ground truth just after each teleport.
    landings: Vec<(f64, f64)>,
}

/// The paths of run `r`, at most `budget` points per path (finite points only).
fn run_paths(r: &RunRecord, budget: usize) -> RunPaths {
    let idx = decimate_stride(r.timeline.len(), budget);
    let xy = |q: [f64; 3]| (q[0], q[1]);
    let finite = |p: &(f64, f64)| p.0.is_finite() && p.1.is_finite();
    RunPaths {
        seed: r.seed,
        estimate: idx
            .iter()
            .map(|&i| xy(r.timeline[i].est))
            .filter(finite)
            .collect(),
        truth: idx
            .iter()
            .map(|&i| xy(r.timeline[i].gt))
            .filter(finite)
            .collect(),
        landings: r
            .kidnap_times
            .iter()
            .filter_map(|&k| r.timeline.iter().find(|p| p.t >= k))
            .map(|p| (p.gt[0], p.gt[1]))
            .collect(),
    }
}

/// The bounding box of the finite points seen so far, metres.
struct Extent {
    xlo: f64,
    xhi: f64,
    ylo: f64,
    yhi: f64,
}

impl Default for Extent {
    /// Empty: every bound infinite the wrong way round.
    fn default() -> Self {
        Extent {
            xlo: f64::INFINITY,
            xhi: f64::NEG_INFINITY,
            ylo: f64::INFINITY,
            yhi: f64::NEG_INFINITY,
        }
    }
}

impl Extent {
    /// Grows the box to hold `(x, y)` when both are finite.
    fn grow(&mut self, x: f64, y: f64) {
        if x.is_finite() && y.is_finite() {
            self.xlo = self.xlo.min(x);
            self.xhi = self.xhi.max(x);
            self.ylo = self.ylo.min(y);
            self.yhi = self.yhi.max(y);
        }
    }
}

/// A chart over the `map` frame, metres.
type MapChart<'a> = ChartContext<'a, SVGBackend<'a>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Fills the world's solids: walls darker than furniture; circles as
/// 24-gons (radius in map units).
fn draw_solids(chart: &mut MapChart<'_>, shapes: &[(&Shape, SolidKind)]) -> DrawResult {
    let wall = RGBColor(120, 120, 120).mix(0.55).filled();
    let furniture = RGBColor(160, 160, 160).mix(0.4).filled();
    for (shape, kind) in shapes {
        let style = if *kind == SolidKind::Furniture {
            furniture
        } else {
            wall
        };
        match shape {
            Shape::Polygon(pts) => {
                let pts: Vec<(f64, f64)> = pts.iter().map(|p| (p.x, p.y)).collect();
                chart.draw_series(std::iter::once(Polygon::new(pts, style)))?;
            }
            Shape::Circle { center, radius } => {
                // A polygon keeps the radius in map units.
                let pts: Vec<(f64, f64)> = (0..24)
                    .map(|k| {
                        let a = std::f64::consts::TAU * k as f64 / 24.0;
                        (
                            center.x + radius * libm::cos(a),
                            center.y + radius * libm::sin(a),
                        )
                    })
                    .collect();
                chart.draw_series(std::iter::once(Polygon::new(pts, style)))?;
            }
        }
    }
    Ok(())
}

/// Draws the estimates (one colour per run, broken at jumps), the ground
/// truth on top of them and the kidnap landings, with legend entries.
fn draw_trajectories(chart: &mut MapChart<'_>, series: &[RunPaths]) -> DrawResult {
    for (k, run) in series.iter().enumerate() {
        let color = series_color(k);
        let est_style = color.stroke_width(2);
        let mut first = true;
        for piece in split_at_jumps(&run.estimate, TRAJECTORY_BREAK_M) {
            let s = if piece.len() == 1 {
                chart.draw_series(piece.iter().map(|&p| Circle::new(p, 2, color.filled())))?
            } else {
                chart.draw_series(LineSeries::new(piece, est_style))?
            };
            if first {
                s.label(format!("estimate, seed {}", run.seed))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], est_style));
            }
            first = false;
        }
    }
    let gt_style = BLACK.mix(0.8).stroke_width(1);
    let mut first = true;
    for run in series {
        for piece in split_at_jumps(&run.truth, TRAJECTORY_BREAK_M) {
            let s = chart.draw_series(LineSeries::new(piece, gt_style))?;
            if first {
                s.label("ground truth")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], gt_style));
            }
            first = false;
        }
    }
    let landings: Vec<(f64, f64)> = series.iter().flat_map(|s| s.landings.clone()).collect();
    if !landings.is_empty() {
        chart
            .draw_series(
                landings
                    .iter()
                    .map(|&p| Cross::new(p, 6, KIDNAP_COLOR.stroke_width(3))),
            )?
            .label("kidnap landing")
            .legend(|(x, y)| Cross::new((x + 9, y), 5, KIDNAP_COLOR.stroke_width(2)));
    }
    Ok(())
}

// ---------------------------------------------------------------------------
// Error over time.

/// Location error (m) over time, one line per run, on a logarithmic or linear
/// y axis, with the convergence bound and kidnap times drawn.
pub fn error_svg(runs: &[&RunRecord], log_y: bool) -> Result<String, PlotError> {
    let budget = per_series_budget(runs.len());
    let series: Vec<(u64, Vec<(f64, f64)>)> = runs
        .iter()
        .map(|r| {
            let ys: Vec<f64> = r.timeline.iter().map(|p| p.err_m).collect();
            let pts = decimate_minmax(&ys, budget)
                .into_iter()
                .map(|i| (r.timeline[i].t, r.timeline[i].err_m))
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .map(|(t, e)| (t, if log_y { e.max(ERROR_FLOOR_M) } else { e }))
                .collect();
            (r.seed, pts)
        })
        .collect();
    let t_end = time_end(runs);
    let kidnaps = kidnap_times(runs);
    let ys = series
        .iter()
        .flat_map(|s| s.1.iter().map(|p| p.1))
        .chain([CONVERGED_LOCATION_M]);
    let size = (WIDTH, 340);
    if log_y {
        let (ylo, yhi) = log_range(ys, ERROR_FLOOR_M);
        render("error", size, |root| {
            log_time_panel(
                root,
                t_end,
                (ylo, yhi),
                "location error (m, log)",
                &series,
                &kidnaps,
                Some(t_end),
            )
        })
    } else {
        let hi = ys.fold(0.0f64, |a, b| a.max(finite_or(b, 0.0)));
        let (ylo, yhi) = (0.0, padded_range(0.0, hi, 0.05).1);
        render("error", size, |root| {
            let mut chart = ChartBuilder::on(root)
                .margin(MARGIN)
                .x_label_area_size(X_LABEL_AREA)
                .y_label_area_size(Y_LABEL_AREA)
                .build_cartesian_2d(0.0..t_end, ylo..yhi)?;
            chart
                .configure_mesh()
                .x_desc("time (s)")
                .y_desc("location error (m)")
                .draw()?;
            draw_time_series(&mut chart, &series, &kidnaps, (ylo, yhi), Some(t_end))
        })
    }
}

/// Draws `series` with the kidnap times (and the convergence bound up to
/// `bound_until`; see [`draw_time_series`]) on `area`, over `0..t_end`
/// seconds and a logarithmic y axis `ylo..yhi` labelled `y_desc`.
fn log_time_panel(
    area: &DrawingArea<SVGBackend, Shift>,
    t_end: f64,
    (ylo, yhi): (f64, f64),
    y_desc: &str,
    series: &[(u64, Vec<(f64, f64)>)],
    kidnaps: &[f64],
    bound_until: Option<f64>,
) -> DrawResult {
    let mut chart = ChartBuilder::on(area)
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(0.0..t_end, (ylo..yhi).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(y_desc)
        .y_label_formatter(&|v| format!("{v}"))
        .draw()?;
    draw_time_series(&mut chart, series, kidnaps, (ylo, yhi), bound_until)
}

/// End of the time axis: the last timeline time over the runs (at least 1 s).
fn time_end(runs: &[&RunRecord]) -> f64 {
    runs.iter()
        .flat_map(|r| {
            r.timeline
                .last()
                .map(|p| p.t)
                .into_iter()
                .chain([r.duration_s])
        })
        .filter(|t| t.is_finite())
        .fold(1.0f64, f64::max)
}

/// Kidnap times over all runs, sorted and deduplicated.
fn kidnap_times(runs: &[&RunRecord]) -> Vec<f64> {
    let mut k: Vec<f64> = runs
        .iter()
        .flat_map(|r| r.kidnap_times.iter().copied())
        .filter(|t| t.is_finite())
        .collect();
    k.sort_by(f64::total_cmp);
    k.dedup();
    k
}

/// Draws one line per series, the kidnap times as vertical lines and, when
/// `bound_until` is given, the convergence bound as a dashed line.
fn draw_time_series<'a, Y>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, Cartesian2d<RangedCoordf64, Y>>,
    series: &[(u64, Vec<(f64, f64)>)],
    kidnaps: &[f64],
    (ylo, yhi): (f64, f64),
    bound_until: Option<f64>,
) -> DrawResult
where
    Y: Ranged<ValueType = f64>,
{
    for (k, (seed, pts)) in series.iter().enumerate() {
        let style = series_color(k).stroke_width(1);
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), style))?
            .label(format!("seed {seed}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
    }
    if let Some(t_end) = bound_until {
        chart
            .draw_series(DashedLineSeries::new(
                [(0.0, CONVERGED_LOCATION_M), (t_end, CONVERGED_LOCATION_M)],
                6,
                4,
                BLACK.stroke_width(1),
            ))?
            .label(format!("convergence bound {CONVERGED_LOCATION_M} m"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK));
    }
    draw_kidnap_lines(chart, kidnaps, (ylo, yhi))?;
    legend(chart, SeriesLabelPosition::UpperRight)
}

fn draw_kidnap_lines<'a, Y>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, Cartesian2d<RangedCoordf64, Y>>,
    kidnaps: &[f64],
    (ylo, yhi): (f64, f64),
) -> DrawResult
where
    Y: Ranged<ValueType = f64>,
{
    if kidnaps.is_empty() {
        return Ok(());
    }
    let style = KIDNAP_COLOR.stroke_width(2);
    chart
        .draw_series(
            kidnaps
                .iter()
                .map(|&t| PathElement::new(vec![(t, ylo), (t, yhi)], style)),
        )?
        .label("kidnap")
        .legend(move |(x, y)| PathElement::new(vec![(x + 9, y - 6), (x + 9, y + 6)], style));
    Ok(())
}

// ---------------------------------------------------------------------------
// Particles and filter rate.

/// Filter rate (Hz) over time: `1 / filter_s` of the updated scans, with
/// `filter_s` averaged over a centred window of [`HZ_SMOOTHING_WINDOW`]
/// updated scans. Returns (t, Hz) pairs.
pub fn filter_rate(timeline: &[TimelinePoint]) -> Vec<(f64, f64)> {
    let upd: Vec<&TimelinePoint> = timeline
        .iter()
        .filter(|p| p.updated && p.filter_s > 0.0 && p.filter_s.is_finite())
        .collect();
    let half = HZ_SMOOTHING_WINDOW / 2;
    // Prefix sums for the window means.
    let mut prefix = Vec::with_capacity(upd.len() + 1);
    prefix.push(0.0);
    for p in &upd {
        prefix.push(prefix.last().copied().unwrap_or(0.0) + p.filter_s);
    }
    (0..upd.len())
        .map(|i| {
            let lo = i.saturating_sub(half);
            let hi = (i + half + 1).min(upd.len());
            let mean = (prefix[hi] - prefix[lo]) / (hi - lo) as f64;
            (upd[i].t, 1.0 / mean)
        })
        .collect()
}

/// Two panels: the particle count over time (log) and the filter rate in Hz
/// over time (log), one line per run; kidnaps marked.
pub fn particles_hz_svg(runs: &[&RunRecord]) -> Result<String, PlotError> {
    // Two panels share the plot's point budget.
    let budget = per_series_budget(2 * runs.len());
    let particles: Vec<(u64, Vec<(f64, f64)>)> = runs
        .iter()
        .map(|r| {
            let ys: Vec<f64> = r.timeline.iter().map(|p| p.particles as f64).collect();
            let pts = decimate_minmax(&ys, budget)
                .into_iter()
                .map(|i| (r.timeline[i].t, (r.timeline[i].particles as f64).max(1.0)))
                .filter(|p| p.0.is_finite())
                .collect();
            (r.seed, pts)
        })
        .collect();
    let rates: Vec<(u64, Vec<(f64, f64)>)> = runs
        .iter()
        .map(|r| {
            let hz = filter_rate(&r.timeline);
            let ys: Vec<f64> = hz.iter().map(|p| p.1).collect();
            let pts = decimate_minmax(&ys, budget)
                .into_iter()
                .map(|i| hz[i])
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .collect();
            (r.seed, pts)
        })
        .collect();
    let t_end = time_end(runs);
    let kidnaps = kidnap_times(runs);
    let prange = log_range(particles.iter().flat_map(|s| s.1.iter().map(|p| p.1)), 1.0);
    let hrange = log_range(rates.iter().flat_map(|s| s.1.iter().map(|p| p.1)), 0.01);
    render("particles and Hz", (WIDTH, 560), |root| {
        let panels = root.split_evenly((2, 1));
        for (panel, (data, (ylo, yhi), desc)) in panels.iter().zip([
            (&particles, prange, "particles (log)"),
            (&rates, hrange, "filter rate (Hz, log)"),
        ]) {
            log_time_panel(panel, t_end, (ylo, yhi), desc, data, &kidnaps, None)?;
        }
        Ok(())
    })
}

// ---------------------------------------------------------------------------
// Stress sweep.

/// Three panels against the particle budget (log axis), one line per
/// random-kidnap rate: success rate (%), true convergence time (s, mean with
/// a +-1 std bar) and the filter rate during global search (Hz, log).
/// Points are sorted by budget within each rate; settings where no seed
/// converged are left out of the convergence panel.
pub fn stress_plot_svg(result: &StressResult) -> Result<String, PlotError> {
    let points = &result.points;
    let mut rates: Vec<f64> = points
        .iter()
        .map(|p| p.kidnap_rate_per_m)
        .filter(|r| r.is_finite())
        .collect();
    rates.sort_by(f64::total_cmp);
    rates.dedup();
    let lines: Vec<StressLine> = rates
        .iter()
        .map(|&rate| stress_line(points, rate))
        .collect();
    let prange = log_range(
        points
            .iter()
            .filter(|p| p.particles > 0)
            .map(|p| p.particles as f64),
        1.0,
    );
    let conv_hi = lines
        .iter()
        .flat_map(|l| l.convergence.iter().map(|p| p.1 + p.2))
        .fold(0.0f64, f64::max);
    let crange = (0.0, padded_range(0.0, conv_hi, 0.1).1);
    let hrange = log_range(lines.iter().flat_map(|l| l.hz.iter().map(|p| p.1)), 0.01);
    render("stress", (WIDTH, 780), |root| {
        let panels = root.split_evenly((3, 1));
        for (j, panel) in panels.iter().enumerate() {
            let mut builder = ChartBuilder::on(panel);
            builder
                .margin(MARGIN)
                .margin_right(3 * MARGIN)
                .x_label_area_size(X_LABEL_AREA)
                .y_label_area_size(Y_LABEL_AREA);
            let x = (prange.0..prange.1).log_scale();
            if j == 2 {
                let mut chart = builder.build_cartesian_2d(x, (hrange.0..hrange.1).log_scale())?;
                chart
                    .configure_mesh()
                    .x_desc("particles (log)")
                    .y_desc("global-search rate (Hz, log)")
                    .x_label_formatter(&|v| format!("{v}"))
                    .y_label_formatter(&|v| format!("{v}"))
                    .draw()?;
                for (k, l) in lines.iter().enumerate() {
                    draw_stress_line(&mut chart, &l.name, &l.hz, k)?;
                }
                legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
                continue;
            }
            let yr = if j == 0 { (0.0, 105.0) } else { crange };
            let mut chart = builder.build_cartesian_2d(x, yr.0..yr.1)?;
            chart
                .configure_mesh()
                .x_desc("particles (log)")
                .y_desc(if j == 0 {
                    "success rate (%)"
                } else {
                    "convergence time (s)"
                })
                .x_label_formatter(&|v| format!("{v}"))
                .draw()?;
            for (k, l) in lines.iter().enumerate() {
                if j == 0 {
                    draw_stress_line(&mut chart, &l.name, &l.success, k)?;
                } else {
                    draw_convergence_line(&mut chart, l, k)?;
                }
            }
            legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        }
        Ok(())
    })
}

/// One random-kidnap rate's line in the three stress panels, points sorted
/// by particle budget (x).
struct StressLine {
    /// Legend entry.
    name: String,
    /// (particles, success rate in %).
    success: Vec<(f64, f64)>,
    /// (particles, mean, std of the true convergence time in seconds), for
    /// the settings where some seed converged.
    convergence: Vec<(f64, f64, f64)>,
    /// (particles, mean global-search rate in Hz).
    hz: Vec<(f64, f64)>,
}

/// The line of kidnap rate `rate` (per metre) over the settings `points`
/// with a positive particle budget.
fn stress_line(points: &[StressPoint], rate: f64) -> StressLine {
    let mut pts: Vec<_> = points
        .iter()
        .filter(|p| p.kidnap_rate_per_m == rate && p.particles > 0)
        .collect();
    pts.sort_by_key(|p| p.particles);
    let x = |p: &StressPoint| p.particles as f64;
    let success = pts
        .iter()
        .map(|p| (x(p), 100.0 * p.success_rate))
        .filter(|p| p.1.is_finite())
        .collect();
    let convergence = pts
        .iter()
        .filter_map(|p| {
            p.convergence_s
                .filter(|c| c.mean.is_finite() && c.std.is_finite())
                .map(|c| (x(p), c.mean, c.std))
        })
        .collect();
    let hz = pts
        .iter()
        .filter_map(|p| {
            p.global_hz
                .filter(|h| h.mean.is_finite() && h.mean > 0.0)
                .map(|h| (x(p), h.mean))
        })
        .collect();
    let name = if rate == 0.0 {
        "no kidnaps".to_string()
    } else {
        format!("kidnap rate {rate} /m")
    };
    StressLine {
        name,
        success,
        convergence,
        hz,
    }
}

/// Draws line `l`'s mean convergence times (colour `k`) with a +-1 std bar
/// (clipped at 0 s) at each point.
fn draw_convergence_line<'a, X, Y>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, Cartesian2d<X, Y>>,
    l: &StressLine,
    k: usize,
) -> DrawResult
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let means: Vec<(f64, f64)> = l.convergence.iter().map(|p| (p.0, p.1)).collect();
    draw_stress_line(chart, &l.name, &means, k)?;
    let style = series_color(k).stroke_width(1);
    chart.draw_series(
        l.convergence
            .iter()
            .map(|&(x, m, s)| PathElement::new(vec![(x, (m - s).max(0.0)), (x, m + s)], style)),
    )?;
    Ok(())
}

fn draw_stress_line<'a, X, Y>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, Cartesian2d<X, Y>>,
    name: &str,
    data: &[(f64, f64)],
    k: usize,
) -> DrawResult
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let color = series_color(k);
    let style = color.stroke_width(2);
    chart
        .draw_series(LineSeries::new(data.iter().copied(), style))?
        .label(name)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
    chart.draw_series(data.iter().map(|&p| Circle::new(p, 3, color.filled())))?;
    Ok(())
}

/// Draws the series labels of `chart` at `position`, on a light box.
fn legend<'a, X, Y>(
    chart: &mut ChartContext<'a, SVGBackend<'a>, Cartesian2d<X, Y>>,
    position: SeriesLabelPosition,
) -> DrawResult
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn is_strictly_increasing(v: &[usize]) -> bool {
        v.windows(2).all(|w| w[0] < w[1])
    }

    #[test]
    fn stride_keeps_ends_and_bounds_the_count() {
        for len in [0usize, 1, 2, 3, 10, 1499, 1500, 1501, 4000, 100_003] {
            for max in [2usize, 3, 7, 100, 1500] {
                let idx = decimate_stride(len, max);
                assert!(idx.len() <= max.max(2), "len {len} max {max}");
                assert_eq!(idx.len(), len.min(max.max(2)), "len {len} max {max}");
                assert!(is_strictly_increasing(&idx));
                if len > 0 {
                    assert_eq!(idx[0], 0);
                    assert_eq!(*idx.last().unwrap(), len - 1);
                }
                // Even spacing: no gap is more than the ideal step rounded up.
                if idx.len() > 1 {
                    let step = (len - 1) as f64 / (idx.len() - 1) as f64;
                    for w in idx.windows(2) {
                        assert!((w[1] - w[0]) as f64 <= step.ceil() + 1e-9);
                    }
                }
            }
        }
    }

    #[test]
    fn minmax_keeps_ends_spikes_and_bounds_the_count() {
        // A slow sine with two one-sample spikes: both must survive.
        let n = 10_000;
        let mut ys: Vec<f64> = (0..n).map(|i| libm::sin(i as f64 * 1e-3)).collect();
        ys[3_217] = 50.0;
        ys[7_771] = -40.0;
        for max in [4usize, 5, 10, 101, 1500] {
            let idx = decimate_minmax(&ys, max);
            assert!(idx.len() <= max, "{} > {max}", idx.len());
            assert!(is_strictly_increasing(&idx));
            assert_eq!(idx[0], 0);
            assert_eq!(*idx.last().unwrap(), n - 1);
            assert!(idx.contains(&3_217) && idx.contains(&7_771), "max {max}");
        }
        // Every bucket's extreme is kept: compare with a brute-force scan of
        // the bucket boundaries.
        let idx = decimate_minmax(&ys, 202);
        let buckets = 100;
        let inner = n - 2;
        for b in 0..buckets {
            let lo = 1 + b * inner / buckets;
            let hi = 1 + (b + 1) * inner / buckets;
            let max_v = ys[lo..hi].iter().copied().fold(f64::MIN, f64::max);
            let min_v = ys[lo..hi].iter().copied().fold(f64::MAX, f64::min);
            assert!(idx.iter().any(|&i| (lo..hi).contains(&i) && ys[i] == max_v));
            assert!(idx.iter().any(|&i| (lo..hi).contains(&i) && ys[i] == min_v));
        }
        // Short input is returned whole; non-finite values do not panic.
        assert_eq!(decimate_minmax(&[1.0, 2.0], 10), vec![0, 1]);
        let nan: Vec<f64> = (0..50)
            .map(|i| if i % 3 == 0 { f64::NAN } else { i as f64 })
            .collect();
        let idx = decimate_minmax(&nan, 10);
        assert!(idx.len() <= 10 && is_strictly_increasing(&idx));
    }

    #[test]
    fn ranges_contain_their_input() {
        assert_eq!(padded_range(0.0, 10.0, 0.1), (-1.0, 11.0));
        assert_eq!(padded_range(2.0, 2.0, 0.1), (1.5, 2.5));
        assert_eq!(padded_range(f64::NAN, 1.0, 0.1), (0.0, 1.0));
        assert_eq!(log_range([0.02, 0.3, 7.0], 1e-3), (0.01, 10.0));
        // Values below the floor count as the floor; one decade at least.
        assert_eq!(log_range([0.0, 1e-6], 1e-3), (1e-3, 1e-2));
        let (lo, hi) = log_range([100.0], 1.0);
        assert!((lo - 100.0).abs() < 1e-9 && (hi - 1000.0).abs() < 1e-9);
        assert_eq!(log_range([f64::NAN], 0.5), (0.5, 5.0));
    }

    #[test]
    fn equal_aspect_gives_equal_scales_and_contains_the_data() {
        for (x, y, w, h) in [
            ((0.0, 30.0), (0.0, 15.0), 600u32, 300u32),
            ((0.0, 30.0), (0.0, 15.0), 600, 600),
            ((-2.0, 2.0), (0.0, 40.0), 640, 240),
            ((5.0, 5.0), (1.0, 1.0), 100, 50),
        ] {
            let ((x0, x1), (y0, y1)) = equal_aspect(x, y, w, h);
            let sx = (x1 - x0) / w as f64;
            let sy = (y1 - y0) / h as f64;
            assert!((sx - sy).abs() <= 1e-12 * sx.max(1e-12), "{sx} vs {sy}");
            assert!(x0 <= x.0 + 1e-12 && x1 >= x.1 - 1e-12);
            assert!(y0 <= y.0 + 1e-12 && y1 >= y.1 - 1e-12);
            // Tight on at least one axis.
            let tight =
                ((x1 - x0) - (x.1 - x.0)).abs() < 1e-9 || ((y1 - y0) - (y.1 - y.0)).abs() < 1e-9;
            assert!(tight || x.1 == x.0);
        }
    }

    #[test]
    fn plot_area_matches_the_equal_aspect_layout() {
        // The trajectory plot assumes plotters leaves exactly this plotting
        // area; check it against plotters itself.
        let mut buf = String::new();
        let root = SVGBackend::with_string(&mut buf, (WIDTH, 400)).into_drawing_area();
        let chart = ChartBuilder::on(&root)
            .margin(MARGIN)
            .x_label_area_size(X_LABEL_AREA)
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(0.0..1.0, 0.0..1.0)
            .unwrap();
        let (w, h) = chart.plotting_area().dim_in_pixel();
        assert_eq!(w, WIDTH - 2 * MARGIN - Y_LABEL_AREA);
        assert_eq!(h, 400 - 2 * MARGIN - X_LABEL_AREA);
    }

    #[test]
    fn filter_rate_is_the_inverse_of_the_window_mean() {
        let tl: Vec<TimelinePoint> = (0..20)
            .map(|i| TimelinePoint {
                t: i as f64 * 0.025,
                filter_s: if i % 2 == 0 { 0.01 } else { 0.0 },
                updated: i % 2 == 0,
                ..Default::default()
            })
            .collect();
        let hz = filter_rate(&tl);
        assert_eq!(hz.len(), 10);
        for (t, f) in &hz {
            assert!((f - 100.0).abs() < 1e-9, "{f} at {t}");
        }
        // A slow call at update 5: the windows containing it average it in.
        let mut tl2 = tl.clone();
        tl2[10].filter_s = 0.1;
        let hz2 = filter_rate(&tl2);
        for (i, (_, f)) in hz2.iter().enumerate() {
            let lo = i.saturating_sub(HZ_SMOOTHING_WINDOW / 2);
            let hi = (i + HZ_SMOOTHING_WINDOW / 2 + 1).min(10);
            let n = (hi - lo) as f64;
            let slow = (lo..hi).contains(&5);
            let mean = if slow {
                (0.01 * (n - 1.0) + 0.1) / n
            } else {
                0.01
            };
            assert!((f - 1.0 / mean).abs() < 1e-9);
        }
    }

    #[test]
    fn split_breaks_at_teleports() {
        let p = [(0.0, 0.0), (0.1, 0.0), (5.0, 0.0), (5.1, 0.0), (5.2, 0.0)];
        let pieces = split_at_jumps(&p, 1.0);
        assert_eq!(pieces.len(), 2);
        assert_eq!(pieces[0].len(), 2);
        assert_eq!(pieces[1].len(), 3);
    }

    #[test]
    fn stress_plot_has_one_line_per_rate() {
        use crate::scenario::record::{MeanStd, StressPoint};
        let ms = |m: f64| {
            Some(MeanStd {
                mean: m,
                std: 0.5,
                n: 3,
            })
        };
        let mut points = Vec::new();
        for (k, rate) in [0.0, 0.05].into_iter().enumerate() {
            for (j, n) in [5000usize, 20000, 80000].into_iter().enumerate() {
                points.push(StressPoint {
                    particles: n,
                    kidnap_rate_per_m: rate,
                    success_rate: 0.5 + 0.2 * j as f64 - 0.1 * k as f64,
                    convergence_s: if j == 0 { None } else { ms(4.0 - j as f64) },
                    converged_rate: 1.0,
                    kidnaps: 0,
                    recovered_rate: None,
                    recovery_s: None,
                    global_hz: ms(100.0 / (j + 1) as f64),
                    tracking_hz: ms(200.0),
                    average_hz: ms(150.0),
                    seeds: vec![1, 2, 3],
                });
            }
        }
        let mut r = StressResult {
            scenario: "s".into(),
            observation: "enm".into(),
            points,
            wall_s: 1.0,
        };
        let svg = stress_plot_svg(&r).unwrap();
        assert!(svg.starts_with("<svg"));
        // Each rate is named in the legend of each of the three panels.
        assert_eq!(svg.matches("no kidnaps").count(), 3);
        assert_eq!(
            svg.matches("kidnap rate 0.05 /m").count(),
            3,
            "legend entries per panel"
        );
        r.points.clear();
        assert!(stress_plot_svg(&r).is_ok());
    }
}
