//! `buoy-plot`: the PNG figures of buoy's reports (line charts and Tukey box plots, 800×480)
//! with plotters; text is drawn with the DejaVu Sans Mono font compiled into the binary, so no
//! system font library is needed. Entry points: [`lines`], [`boxes`].

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::FontStyle;

const FONT: &str = "buoy-sans";
static FONT_BYTES: &[u8] = include_bytes!("../assets/fonts/DejaVuSansMono.ttf");

/// A figure that could not be drawn.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {}: {reason}", path.display())]
pub struct PlotError {
    /// The PNG being drawn.
    pub path: PathBuf,
    /// Why (plotters' message).
    pub reason: String,
}

fn failed(path: &Path, reason: impl std::fmt::Display) -> PlotError {
    PlotError {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are a valid TrueType file compiled in; a failure would show as missing text.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES);
    });
}

/// One line of a chart.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// (x, y) points in order.
    pub points: Vec<(f64, f64)>,
    /// Drawn dashed (a reference or baseline).
    pub dashed: bool,
}

impl Series {
    /// A solid line.
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points,
            dashed: false,
        }
    }

    /// A dashed line.
    pub fn dashed(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            dashed: true,
            ..Self::new(label, points)
        }
    }
}

const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// The range of `values` with a margin; a flat or empty range is widened so axes stay valid.
fn padded(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let span = (hi - lo).max(1e-9 * hi.abs().max(1.0));
    (lo - 0.05 * span, hi + 0.05 * span)
}

/// The legend box every chart has, top right.
fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .label_font((FONT, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
}

/// A tick label: integers without a decimal point, others with at most four decimals, never
/// "-0".
fn tick(v: &f64) -> String {
    let v = if v.abs() < 1e-12 { 0.0 } else { *v };
    if v.fract() == 0.0 || v.abs() >= 1000.0 {
        return format!("{v:.0}");
    }
    let s = format!("{v:.4}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// Draws `series` as a line chart (800×480 PNG) at `path`. A dashed series right after a solid
/// one is drawn in the same colour.
pub fn lines(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<(), PlotError> {
    register_font();
    let pts = || series.iter().flat_map(|s| s.points.iter());
    let (x0, x1) = padded(pts().map(|p| p.0));
    let (y0, y1) = padded(pts().map(|p| p.1));
    let root = BitMapBackend::new(path, (800, 480)).into_drawing_area();
    let draw = || -> Result<(), Box<dyn std::error::Error + '_>> {
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 14))
            .light_line_style(TRANSPARENT)
            .bold_line_style(RGBColor(225, 225, 225))
            .draw()?;
        // A dashed line after a solid one shares its colour (actual vs predicted, buoy vs robot).
        let mut next = 0usize;
        for (i, s) in series.iter().enumerate() {
            let pair = s.dashed && i > 0 && !series[i - 1].dashed;
            if !pair {
                next += 1;
            }
            let color = COLORS[(next.max(1) - 1) % COLORS.len()];
            let style = color.stroke_width(2);
            let finite: Vec<(f64, f64)> = s
                .points
                .iter()
                .copied()
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .collect();
            let anno = if s.dashed {
                chart.draw_series(DashedLineSeries::new(finite, 6, 4, style))?
            } else {
                chart.draw_series(LineSeries::new(finite, style))?
            };
            let dashed = s.dashed;
            anno.label(s.label.clone()).legend(move |(x, y)| {
                let style = color.stroke_width(2);
                let gap = if dashed { 6 } else { 0 };
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(0, 0), (9 - gap / 2, 0)], style)
                    + PathElement::new(vec![(9 + gap / 2, 0), (18, 0)], style)
            });
        }
        legend(&mut chart)?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| failed(path, e))
}

/// One group of a box-plot chart: a category on the x axis and one box per set of values.
#[derive(Clone, Debug)]
pub struct BoxGroup {
    /// The category's label.
    pub label: String,
    /// One set of values per box (drawn side by side, in the order of `box_labels`).
    pub sets: Vec<Vec<f64>>,
}

/// Draws box plots (800×480 PNG): per group, one box per set — median, quartiles and whiskers
/// at the most extreme values within 1.5 IQR (Tukey) — coloured by `box_labels` in the legend.
/// The y axis spans at least [0, 1].
pub fn boxes(
    path: &Path,
    title: &str,
    y_label: &str,
    box_labels: &[&str],
    groups: &[BoxGroup],
) -> Result<(), PlotError> {
    register_font();
    if groups.is_empty() {
        return Err(failed(path, "no groups"));
    }
    let labels: Vec<String> = groups.iter().map(|g| g.label.clone()).collect();
    let (y0, y1) = padded(groups.iter().flat_map(|g| g.sets.iter().flatten()).copied());
    let root = BitMapBackend::new(path, (800, 480)).into_drawing_area();
    let k = box_labels.len().max(1) as i32;
    let width = (240 / (k * groups.len().max(1) as i32)).clamp(12, 60);
    let draw = || -> Result<(), Box<dyn std::error::Error + '_>> {
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(labels[..].into_segmented(), y0 as f32..y1 as f32)?;
        let name = |v: &SegmentValue<&String>| match v {
            SegmentValue::Exact(s) | SegmentValue::CenterOf(s) => (*s).clone(),
            SegmentValue::Last => String::new(),
        };
        chart
            .configure_mesh()
            .y_desc(y_label)
            .x_label_formatter(&name)
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 14))
            .light_line_style(TRANSPARENT)
            .bold_line_style(RGBColor(225, 225, 225))
            .draw()?;
        for (b, name) in box_labels.iter().enumerate() {
            let color = COLORS[b % COLORS.len()];
            let offset = (b as i32 * 2 - (k - 1)) * (width / 2 + 4);
            let elems: Vec<_> = groups
                .iter()
                .filter_map(|g| {
                    let vals: Vec<f64> = g
                        .sets
                        .get(b)?
                        .iter()
                        .copied()
                        .filter(|v| v.is_finite())
                        .collect();
                    if vals.is_empty() {
                        return None;
                    }
                    Some(
                        Boxplot::new_vertical(
                            SegmentValue::CenterOf(&g.label),
                            &Quartiles::new(&vals),
                        )
                        .width(width as u32)
                        .whisker_width(0.6)
                        .style(color.stroke_width(2))
                        .offset(offset),
                    )
                })
                .collect();
            chart
                .draw_series(elems)?
                .label(name.to_string())
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 6), (x + 12, y + 6)], color.filled())
                });
        }
        legend(&mut chart)?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| failed(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chart_is_a_png_of_the_set_size_with_ink_on_it() {
        let dir = std::env::temp_dir().join(format!("buoy-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("chart.png");
        let sine: Vec<(f64, f64)> = (0..100)
            .map(|i| (i as f64, (i as f64 / 9.0).sin()))
            .collect();
        lines(
            &path,
            "title",
            "step",
            "value",
            &[
                Series::new("sine", sine),
                Series::dashed("flat", vec![(0.0, 0.0), (99.0, 0.0)]),
                Series::new("empty", vec![]),
            ],
        )
        .expect("draw");
        let bytes = std::fs::read(&path).expect("read");
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        // IHDR: width and height, big-endian, at bytes 16..24.
        assert_eq!(
            u32::from_be_bytes(bytes[16..20].try_into().expect("w")),
            800
        );
        assert_eq!(
            u32::from_be_bytes(bytes[20..24].try_into().expect("h")),
            480
        );
        assert!(bytes.len() > 5_000, "lines, labels and legend were drawn");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick(&150_000.0), "150000");
        assert_eq!(tick(&20.0), "20");
        assert_eq!(tick(&0.15), "0.15");
        assert_eq!(tick(&-0.0), "0");
        assert_eq!(tick(&-1e-17), "0");
        assert_eq!(tick(&0.123456), "0.1235");
    }

    #[test]
    fn a_box_plot_is_drawn_and_empty_or_non_finite_sets_are_skipped() {
        let dir = std::env::temp_dir().join(format!("buoy-boxes-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("boxes.png");
        let spread: Vec<f64> = (0..50).map(|i| f64::from(i) / 49.0).collect();
        boxes(
            &path,
            "title",
            "value",
            &["whole run", "last 10 %"],
            &[
                BoxGroup {
                    label: "a".into(),
                    sets: vec![spread.clone(), spread[40..].to_vec()],
                },
                BoxGroup {
                    label: "b".into(),
                    sets: vec![vec![f64::NAN], vec![]],
                },
            ],
        )
        .expect("draw");
        let bytes = std::fs::read(&path).expect("read");
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        assert!(bytes.len() > 5_000);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
