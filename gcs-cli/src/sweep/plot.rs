//! The sweep's figures: per experiment metric, the distribution over the runs with the bound drawn, and the
//! metric against each varied parameter (passing runs blue, failing red, the bound dashed). PNG and SVG
//! with the bench's embedded font (`crate::plot`).

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::record::{RunRecord, column_name};
use super::report::MetricStats;
use crate::plot::{
    CAPTION_HEIGHT, Drawing, FAMILY, PANEL_HEIGHT, PlotError, padded_range, write_png_and_svg,
};

/// Histogram bins.
const BINS: usize = 20;
const PASSED: RGBColor = RGBColor(30, 90, 200);
const FAILED: RGBColor = RGBColor(200, 60, 40);
const BOUND: RGBColor = RGBColor(40, 40, 40);

/// A run's point against a parameter: (passed the metric, parameter value, metric value).
type Point = (bool, f64, f64);

/// One metric's figure.
struct MetricFigure<'a> {
    stats: &'a MetricStats,
    /// (run passed this metric, value) of the runs with a value.
    values: Vec<(bool, f64)>,
    /// Per varied parameter: its key and the runs' points.
    against: Vec<(String, Vec<Point>)>,
}

/// Writes one figure per metric of `stats` into `dir` (named `<metric>.png` / `.svg`); `varied` are the
/// parameter keys that take more than one value. Returns the files written.
pub fn write_figures(
    dir: &Path,
    stats: &[MetricStats],
    runs: &[RunRecord],
    varied: &[String],
) -> Result<Vec<PathBuf>, PlotError> {
    let mut files = Vec::new();
    for m in stats {
        let rows: Vec<(&RunRecord, bool, f64)> = runs
            .iter()
            .filter_map(|r| {
                let metric = r.experiments.iter().find(|x| x.metric == m.metric)?;
                Some((r, metric.pass, metric.value?))
            })
            .collect();
        let figure = MetricFigure {
            stats: m,
            values: rows.iter().map(|(_, pass, v)| (*pass, *v)).collect(),
            against: varied
                .iter()
                .map(|key| {
                    let points = rows
                        .iter()
                        .filter_map(|(r, pass, v)| Some((*pass, *r.variations.get(key)?, *v)))
                        .collect();
                    (key.clone(), points)
                })
                .collect(),
        };
        let height = CAPTION_HEIGHT + PANEL_HEIGHT * (1 + figure.against.len()) as u32;
        files.extend(write_png_and_svg(
            &figure,
            dir,
            &column_name(&m.metric),
            height,
        )?);
    }
    Ok(files)
}

impl Drawing for MetricFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let m = self.stats;
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let title = format!(
            "{} — {}: {} of {} runs within {} {}",
            m.experiment, m.metric, m.passed, m.runs, m.bound, m.unit
        );
        let area = root
            .titled(&title, (FAMILY, 20))
            .map_err(|e| e.to_string())?;
        let panels = area.split_evenly((1 + self.against.len(), 1));
        histogram(&panels[0], self).map_err(|e| e.to_string())?;
        for ((key, points), cell) in self.against.iter().zip(&panels[1..]) {
            scatter(cell, m, key, points).map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

fn histogram<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    figure: &MetricFigure,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let m = figure.stats;
    let (lo, hi) = padded_range(figure.values.iter().map(|(_, v)| *v).chain([0.0, m.bound]));
    let width = (hi - lo) / BINS as f64;
    let mut counts = [[0_u32; 2]; BINS];
    for (pass, v) in &figure.values {
        let bin = (((v - lo) / width) as usize).min(BINS - 1);
        counts[bin][usize::from(!pass)] += 1;
    }
    let top = counts.iter().map(|[p, f]| p + f).max().unwrap_or(0).max(1);
    let mut chart = ChartBuilder::on(area)
        .margin(8)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(lo..hi, 0.0..f64::from(top) * 1.1)?;
    chart
        .configure_mesh()
        .x_desc(format!("{} ({})", m.metric, m.unit))
        .y_desc("runs")
        .label_style((FAMILY, 13))
        .axis_desc_style((FAMILY, 14))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    for (i, [passed, failed]) in counts.iter().enumerate() {
        let x0 = lo + width * i as f64;
        let (passed, failed) = (f64::from(*passed), f64::from(*failed));
        chart.draw_series([
            Rectangle::new([(x0, 0.0), (x0 + width * 0.95, passed)], PASSED.filled()),
            Rectangle::new(
                [(x0, passed), (x0 + width * 0.95, passed + failed)],
                FAILED.filled(),
            ),
        ])?;
    }
    chart.draw_series(DashedLineSeries::new(
        [(m.bound, 0.0), (m.bound, f64::from(top) * 1.1)],
        6,
        4,
        BOUND.stroke_width(2),
    ))?;
    Ok(())
}

fn scatter<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    m: &MetricStats,
    key: &str,
    points: &[Point],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (x0, x1) = padded_range(points.iter().map(|p| p.1));
    let (y0, y1) = padded_range(points.iter().map(|p| p.2).chain([0.0, m.bound]));
    let mut chart = ChartBuilder::on(area)
        .margin(8)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc(key.to_string())
        .y_desc(format!("{} ({})", m.metric, m.unit))
        .label_style((FAMILY, 13))
        .axis_desc_style((FAMILY, 14))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    chart.draw_series(DashedLineSeries::new(
        [(x0, m.bound), (x1, m.bound)],
        6,
        4,
        BOUND.stroke_width(2),
    ))?;
    chart.draw_series(points.iter().map(|&(pass, x, y)| {
        Circle::new((x, y), 3, if pass { PASSED } else { FAILED }.filled())
    }))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::plan::Criteria;
    use crate::sweep::record::tests::record;
    use crate::sweep::report::{PlanInfo, Report};

    #[test]
    fn one_figure_per_metric_with_a_panel_per_varied_parameter() {
        let dir = tempfile::tempdir().unwrap();
        let runs = vec![record(0, Some(4.0)), record(1, Some(14.0)), record(2, None)];
        let info = PlanInfo {
            path: "p.toml".into(),
            digest: "0".into(),
            description: String::new(),
            firmware: "reference".into(),
            airframe: "a.toml".into(),
            runs: 3,
            seeds: vec![0],
            checks: vec![],
            experiments: vec!["hover".into()],
            parameters: vec![],
            failures: vec![],
            bounds: Default::default(),
            criteria: Criteria {
                pass_rate: None,
                metric_percentile: None,
            },
        };
        let report = Report::of(info, None, &runs, None);
        let files = write_figures(
            dir.path(),
            &report.metrics,
            &runs,
            &["mass-percent".to_string()],
        )
        .unwrap();
        assert_eq!(files.len(), 2);
        assert_eq!(&std::fs::read(&files[0]).unwrap()[..4], b"\x89PNG");
        let svg = std::fs::read_to_string(&files[1]).unwrap();
        assert!(svg.contains("mass-percent") && svg.contains("hover_error_max"));
    }
}
