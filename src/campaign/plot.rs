//! The campaign's picture: success rate, false-convergence rate and time
//! to converge against the measured ambiguity, one series per observation
//! model (a point per world, a line through the means per ambiguity).

use std::collections::BTreeMap;

use plotters::prelude::*;

use super::Row;
use crate::report::plot::{
    MARGIN, PlotError, WIDTH, X_LABEL_AREA, Y_LABEL_AREA, render, series_color,
};

/// Per observation model: (ambiguity, value) of every row that has one.
fn series(rows: &[Row], value: impl Fn(&Row) -> Option<f64>) -> BTreeMap<String, Vec<(f64, f64)>> {
    let mut m: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
    for r in rows {
        if let Some(v) = value(r) {
            m.entry(r.observation.clone())
                .or_default()
                .push((r.ambiguity as f64, v));
        }
    }
    m
}

/// The mean of the values at each ambiguity, in ambiguity order.
fn means(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut by: BTreeMap<i64, (f64, usize)> = BTreeMap::new();
    for &(a, v) in points {
        let e = by.entry(a as i64).or_insert((0.0, 0));
        e.0 += v;
        e.1 += 1;
    }
    by.into_iter()
        .map(|(a, (s, n))| (a as f64, s / n as f64))
        .collect()
}

/// The three panels as SVG.
pub fn campaign_svg(rows: &[Row]) -> Result<String, PlotError> {
    let x_hi = rows.iter().map(|r| r.ambiguity).max().unwrap_or(0) as f64 + 1.0;
    let t_hi = rows
        .iter()
        .filter_map(|r| r.convergence_s)
        .fold(1.0f64, f64::max)
        * 1.1;
    type Panel = (&'static str, f64, Box<dyn Fn(&Row) -> Option<f64>>);
    let panels: [Panel; 3] = [
        (
            "success rate (%)",
            105.0,
            Box::new(|r| Some(100.0 * r.success_rate)),
        ),
        (
            "false convergence (%)",
            105.0,
            Box::new(|r| Some(100.0 * r.false_convergence_rate)),
        ),
        ("time to converge (s)", t_hi, Box::new(|r| r.convergence_s)),
    ];
    render("campaign", (WIDTH, 780), |root| {
        for (area, (label, y_hi, value)) in root.split_evenly((3, 1)).iter().zip(panels) {
            let mut chart = ChartBuilder::on(area)
                .margin(MARGIN)
                .margin_right(3 * MARGIN)
                .x_label_area_size(X_LABEL_AREA)
                .y_label_area_size(Y_LABEL_AREA)
                .build_cartesian_2d(-0.5..x_hi, 0.0..y_hi)?;
            chart
                .configure_mesh()
                .x_desc("ambiguity (look-alike places of the start)")
                .y_desc(label)
                .draw()?;
            for (k, (name, pts)) in series(rows, value).into_iter().enumerate() {
                let c = series_color(k);
                chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, c.filled())))?;
                chart
                    .draw_series(LineSeries::new(means(&pts), c.stroke_width(2)))?
                    .label(name)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn means_average_the_values_at_each_ambiguity() {
        let m = means(&[(2.0, 1.0), (0.0, 4.0), (2.0, 0.0)]);
        assert_eq!(m, vec![(0.0, 4.0), (2.0, 0.5)]);
    }
}
