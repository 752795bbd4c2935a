//! Reference-against-actual figures as PNG and SVG (plotters), with the embedded DejaVu Sans font
//! (`fixtures/fonts/`, registered with plotters' ab_glyph backend, so no system font is needed).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};
use thiserror::Error;

use crate::analysis::{Bound, Figure, Panel};

/// DejaVu Sans (Bitstream Vera licence, see `fixtures/fonts/DejaVuSans-LICENSE.txt`).
const FONT: &[u8] = include_bytes!("../../fixtures/fonts/DejaVuSans.ttf");
/// Family name the figures ask for.
pub(crate) const FAMILY: &str = "sans-serif";
/// Width of a figure, px.
const WIDTH: u32 = 1000;
/// Height of one panel, px.
pub(crate) const PANEL_HEIGHT: u32 = 260;
/// Height of the caption band, px.
pub(crate) const CAPTION_HEIGHT: u32 = 40;

/// A figure could not be written.
#[derive(Debug, Error)]
pub enum PlotError {
    /// The embedded font failed to load (a corrupt `fixtures/fonts/DejaVuSans.ttf`).
    #[error("embedded font fixtures/fonts/DejaVuSans.ttf is not a valid TrueType font")]
    Font,
    /// Drawing or encoding failed.
    #[error("plot {path}: {message}")]
    Draw {
        /// The file being written.
        path: PathBuf,
        /// What the backend said.
        message: String,
    },
}

fn ensure_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    if ok { Ok(()) } else { Err(PlotError::Font) }
}

/// Something drawn the same on any plotters backend (PNG and SVG).
pub(crate) trait Drawing {
    /// Draws on `root`.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

/// Writes `<dir>/<name>.png` and `.svg` of `drawing`, `height` px high; returns both paths (PNG first).
pub(crate) fn write_png_and_svg(
    drawing: &impl Drawing,
    dir: &Path,
    name: &str,
    height: u32,
) -> Result<[PathBuf; 2], PlotError> {
    ensure_font()?;
    let png = dir.join(format!("{name}.png"));
    let svg = dir.join(format!("{name}.svg"));
    let err = |path: &Path| {
        let path = path.to_path_buf();
        move |message: String| PlotError::Draw { path, message }
    };
    {
        let root = BitMapBackend::new(&png, (WIDTH, height)).into_drawing_area();
        drawing.draw(&root).map_err(err(&png))?;
        root.present().map_err(|e| err(&png)(e.to_string()))?;
    }
    {
        let root = SVGBackend::new(&svg, (WIDTH, height)).into_drawing_area();
        drawing.draw(&root).map_err(err(&svg))?;
        root.present().map_err(|e| err(&svg)(e.to_string()))?;
    }
    Ok([png, svg])
}

/// Writes `<dir>/<figure.name>.png` and `.svg`; returns both paths (PNG first).
pub fn write_figure(figure: &Figure, dir: &Path) -> Result<[PathBuf; 2], PlotError> {
    let height = CAPTION_HEIGHT + PANEL_HEIGHT * figure.panels.len().max(1) as u32;
    write_png_and_svg(figure, dir, &figure.name, height)
}

impl Drawing for Figure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let area = root
            .titled(&self.title, (FAMILY, 22))
            .map_err(|e| e.to_string())?;
        let panels = area.split_evenly((self.panels.len().max(1), 1));
        for (panel, cell) in self.panels.iter().zip(&panels) {
            draw_panel(cell, panel).map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

/// Colour of a mark whose expectation held.
const HELD: RGBColor = RGBColor(30, 130, 50);
/// Colour of a mark whose expectation did not.
const MISSED: RGBColor = RGBColor(200, 30, 30);

/// Range of the values with a margin; never empty.
pub(crate) fn padded_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.1).max(1e-3);
    (lo - pad, hi + pad)
}

/// The bound's lines: each (t, value) series, and the legend's label.
fn bound_lines(panel: &Panel, [t0, t1]: [f64; 2]) -> (Vec<Vec<(f64, f64)>>, String) {
    match panel.bound {
        None => (Vec::new(), String::new()),
        Some(Bound::AroundReference(b)) => {
            let shifted = |by: f64| panel.reference.iter().map(|(t, v)| (*t, v + by)).collect();
            (
                vec![shifted(b), shifted(-b)],
                format!("bound ±{b} {}", panel.unit),
            )
        }
        Some(Bound::Below(b)) => (
            vec![vec![(t0, b), (t1, b)]],
            format!("bound ≤ {b} {}", panel.unit),
        ),
    }
}

/// The legend's name of the shaded scoring windows.
pub(crate) fn scoring_label(windows: &[[f64; 2]]) -> String {
    match windows {
        [] => String::new(),
        [[a, b]] => format!("scoring window {a:.1}–{b:.1} s"),
        more => format!("scoring windows ({})", more.len()),
    }
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let all = || panel.reference.iter().chain(&panel.actual);
    let (t0, t1) = padded_range(all().map(|(t, _)| *t));
    let (bounds, bound_label) = bound_lines(panel, [t0, t1]);
    let (y0, y1) = padded_range(all().chain(bounds.iter().flatten()).map(|(_, v)| *v));
    let mut chart = ChartBuilder::on(area)
        .margin(8)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(t0..t1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc("simulated time (s)")
        .y_desc(format!("{} ({})", panel.title, panel.unit))
        .label_style((FAMILY, 13))
        .light_line_style(RGBColor(235, 235, 235))
        .axis_desc_style((FAMILY, 14))
        .draw()?;
    if !panel.judged_s.is_empty() {
        let shade = RGBColor(230, 240, 255);
        chart
            .draw_series(
                panel
                    .judged_s
                    .iter()
                    .map(|[a, b]| Rectangle::new([(*a, y0), (*b, y1)], shade.filled())),
            )?
            .label(scoring_label(&panel.judged_s))
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], shade.filled()));
    }
    let bound = RGBColor(40, 140, 60);
    for (i, line) in bounds.iter().enumerate() {
        let series = chart.draw_series(DashedLineSeries::new(
            line.iter().copied(),
            3,
            3,
            bound.stroke_width(1),
        ))?;
        if i == 0 {
            series.label(bound_label.clone()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], bound.stroke_width(1))
            });
        }
    }
    let reference = RGBColor(200, 60, 40);
    if !panel.reference.is_empty() {
        chart
            .draw_series(DashedLineSeries::new(
                panel.reference.iter().copied(),
                6,
                4,
                reference.stroke_width(2),
            ))?
            .label("reference")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], reference.stroke_width(2))
            });
    }
    let actual = RGBColor(30, 90, 200);
    chart
        .draw_series(LineSeries::new(
            panel.actual.iter().copied(),
            actual.stroke_width(2),
        ))?
        .label(panel.actual_label.as_deref().unwrap_or("actual (truth)"))
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], actual.stroke_width(2)));
    let top = y1 - (y1 - y0) * 0.02;
    chart.draw_series(panel.marks.iter().map(|mark| {
        let colour: &'static RGBColor = if mark.pass { &HELD } else { &MISSED };
        Text::new(
            mark.text.clone(),
            (mark.t_s, top),
            TextStyle::from((FAMILY, 15).into_font()).color(colour),
        )
    }))?;
    chart
        .configure_series_labels()
        .label_font((FAMILY, 13))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::Mark;

    fn figure() -> Figure {
        let actual: Vec<(f64, f64)> = (0..200)
            .map(|i| {
                let t = f64::from(i) * 0.1;
                (t, 1.5 + 0.02 * (t * 2.0).sin())
            })
            .collect();
        Figure {
            name: "altitude".to_string(),
            title: "Altitude hold — test".to_string(),
            panels: vec![Panel {
                title: "altitude".to_string(),
                unit: "m".to_string(),
                reference: vec![(0.0, 1.5), (19.9, 1.5)],
                actual,
                judged_s: vec![[5.0, 19.9]],
                bound: Some(Bound::AroundReference(0.05)),
                ..Panel::default()
            }],
        }
    }

    #[test]
    fn writes_png_and_svg() {
        let dir = tempfile::tempdir().unwrap();
        let [png, svg] = write_figure(&figure(), dir.path()).unwrap();
        let png_bytes = std::fs::read(&png).unwrap();
        assert_eq!(&png_bytes[..8], b"\x89PNG\r\n\x1a\n");
        let svg_text = std::fs::read_to_string(&svg).unwrap();
        assert!(svg_text.starts_with("<svg"), "{}", &svg_text[..40]);
        assert!(svg_text.contains("simulated time"));
        assert!(
            svg_text.contains("scoring window 5.0–19.9 s"),
            "the window is named"
        );
        assert!(svg_text.contains("bound ±0.05 m"), "the bound is drawn");
        assert!(svg_text.contains("<polyline") || svg_text.contains("<path"));
    }

    #[test]
    fn empty_panels_still_render() {
        let dir = tempfile::tempdir().unwrap();
        let mut f = figure();
        f.panels[0].actual.clear();
        f.panels[0].reference.clear();
        write_figure(&f, dir.path()).unwrap();
    }

    #[test]
    fn a_bound_below_is_drawn_across_the_panel() {
        let dir = tempfile::tempdir().unwrap();
        let mut f = figure();
        f.panels[0].bound = Some(Bound::Below(10.0));
        f.panels[0].unit = "cm".to_string();
        f.panels[0].judged_s = vec![[1.0, 2.0], [3.0, 4.0]];
        let [_, svg] = write_figure(&f, dir.path()).unwrap();
        let svg_text = std::fs::read_to_string(&svg).unwrap();
        assert!(svg_text.contains("bound ≤ 10 cm"));
        assert!(svg_text.contains("scoring windows (2)"));
    }

    #[test]
    fn marks_and_the_actual_series_name_are_drawn() {
        let dir = tempfile::tempdir().unwrap();
        let mut f = figure();
        f.panels[0].reference.clear();
        f.panels[0].actual_label = Some("M1 command".to_string());
        f.panels[0].marks = vec![
            Mark {
                t_s: 2.0,
                text: "↑ up".to_string(),
                pass: true,
            },
            Mark {
                t_s: 8.0,
                text: "↓ down".to_string(),
                pass: false,
            },
        ];
        let [_, svg] = write_figure(&f, dir.path()).unwrap();
        let svg_text = std::fs::read_to_string(&svg).unwrap();
        assert!(svg_text.contains("M1 command"));
        assert!(svg_text.contains("↑ up") && svg_text.contains("↓ down"));
        assert!(
            !svg_text.contains(">reference<"),
            "no reference, none in the legend"
        );
    }

    #[test]
    fn range_is_padded_and_never_empty() {
        assert_eq!(padded_range(std::iter::empty()), (-1.0, 1.0));
        let (lo, hi) = padded_range([2.0, 2.0].into_iter());
        assert!(lo < 2.0 && hi > 2.0);
    }
}
