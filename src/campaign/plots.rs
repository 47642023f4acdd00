//! SVG charts of a campaign (plotters, SVG backend, no font files needed): per-pass feed,
//! predicted against measured contour error and torque with the credible band (the paper's
//! Figs. 10–15), and cycle time per pass and per part (Figs. 16–17).
//!
//! Every function returns the SVG text; the caller writes it (atomically). The legend has a
//! column of its own right of the plot area, so it never covers a line, the band or a bar.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// One line of a chart: label, colour index, (x, y) points.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// A shaded band between `lower` and `upper` over shared x values (e.g. the 3σ credible band).
#[derive(Debug, Clone)]
pub struct Shade {
    pub label: String,
    pub x: Vec<f64>,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
}

/// A line chart: series, an optional shaded band, horizontal limit lines (label, y).
#[derive(Debug, Clone, Default)]
pub struct LineChart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    pub shade: Option<Shade>,
    pub limits: Vec<(String, f64)>,
}

/// Grouped bars: one group per category, one bar per series within a group.
#[derive(Debug, Clone, Default)]
pub struct BarChart {
    pub title: String,
    /// What a category is (e.g. "pass", "part"), under the axis.
    pub x_label: String,
    pub y_label: String,
    pub categories: Vec<String>,
    /// (series label, one value per category).
    pub series: Vec<(String, Vec<f64>)>,
}

/// The whole chart, legend column included, px.
const SIZE_PX: (u32, u32) = (1000, 420);
/// The legend column at the right, px.
const LEGEND_PX: u32 = 210;

/// How a legend entry is drawn: a line of a width (px), or a filled box.
#[derive(Debug, Clone, Copy)]
enum Key {
    Line(RGBAColor, u32),
    Box(RGBAColor),
}

/// Draws the legend entries top-down in their own column, each key left of its label.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    entries: &[(String, Key)],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let style =
        TextStyle::from(("sans-serif", 13).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    for (k, (label, key)) in entries.iter().enumerate() {
        let y = 50 + 22 * k as i32;
        match *key {
            Key::Line(c, w) => {
                area.draw(&PathElement::new(vec![(8, y), (32, y)], c.stroke_width(w)))?
            }
            Key::Box(c) => area.draw(&Rectangle::new([(8, y - 6), (32, y + 6)], c.filled()))?,
        }
        area.draw(&Text::new(label.clone(), (40, y), style.clone()))?;
    }
    Ok(())
}

fn palette(i: usize) -> RGBColor {
    const COLOURS: [RGBColor; 6] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        RGBColor(23, 190, 207),
    ];
    COLOURS[i % COLOURS.len()]
}

/// The x and y ranges that hold every finite value, padded; a degenerate range is widened.
fn ranges(chart: &LineChart) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    for s in &chart.series {
        for &(x, y) in &s.points {
            xs.push(x);
            ys.push(y);
        }
    }
    if let Some(sh) = &chart.shade {
        xs.extend(&sh.x);
        ys.extend(&sh.lower);
        ys.extend(&sh.upper);
    }
    ys.extend(chart.limits.iter().map(|l| l.1));
    // A quantity that is never negative (a distance, a time) gets an axis from zero.
    let span = |v: &[f64], pad_low: bool| {
        let (mut lo, mut hi) = v
            .iter()
            .filter(|x| x.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        if !lo.is_finite() {
            (lo, hi) = (0.0, 1.0);
        }
        if hi - lo < 1e-12 {
            hi = lo + 1.0;
        }
        let pad = 0.05 * (hi - lo);
        let low = if !pad_low {
            lo
        } else if lo >= 0.0 {
            (lo - pad).max(0.0)
        } else {
            lo - pad
        };
        low..(hi + pad)
    };
    (span(&xs, false), span(&ys, true))
}

/// Renders a line chart as SVG text.
pub fn line_chart(chart: &LineChart) -> Result<String, String> {
    render(|root| draw_lines(root, chart))
}

type Svg<'a> = SVGBackend<'a>;
type SvgError = DrawingAreaErrorKind<<Svg<'static> as DrawingBackend>::ErrorType>;

/// Draws onto an SVG drawing area of [`SIZE_PX`] and returns the text.
fn render(
    draw: impl FnOnce(&DrawingArea<Svg<'_>, plotters::coord::Shift>) -> Result<(), SvgError>,
) -> Result<String, String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE_PX).into_drawing_area();
        draw(&root).map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(svg)
}

fn draw_lines<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    chart: &LineChart,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let (plot, legend) = root.split_horizontally(SIZE_PX.0 - LEGEND_PX);
    let mut keys = Vec::new();
    let (xr, yr) = ranges(chart);
    let mut c = ChartBuilder::on(&plot)
        .caption(&chart.title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(xr.clone(), yr)?;
    c.configure_mesh()
        .x_desc(chart.x_label.as_str())
        .y_desc(chart.y_label.as_str())
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    if let Some(sh) = &chart.shade {
        let mut polygon: Vec<(f64, f64)> =
            sh.x.iter().copied().zip(sh.upper.iter().copied()).collect();
        polygon.extend(sh.x.iter().copied().zip(sh.lower.iter().copied()).rev());
        let colour = palette(0).mix(0.2);
        c.draw_series(std::iter::once(Polygon::new(polygon, colour.filled())))?;
        keys.push((sh.label.clone(), Key::Box(colour)));
    }
    for (i, s) in chart.series.iter().enumerate() {
        let colour = palette(i);
        c.draw_series(LineSeries::new(
            s.points.iter().copied(),
            colour.stroke_width(2),
        ))?;
        keys.push((s.label.clone(), Key::Line(colour.to_rgba(), 2)));
    }
    for (label, y) in &chart.limits {
        let y = *y;
        c.draw_series(LineSeries::new(
            vec![(xr.start, y), (xr.end, y)],
            BLACK.stroke_width(1),
        ))?;
        keys.push((label.clone(), Key::Line(BLACK.to_rgba(), 1)));
    }
    draw_legend(&legend, &keys)
}

/// Renders grouped bars as SVG text.
pub fn bar_chart(chart: &BarChart) -> Result<String, String> {
    render(|root| draw_bars(root, chart))
}

fn draw_bars<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    chart: &BarChart,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let (plot, legend) = root.split_horizontally(SIZE_PX.0 - LEGEND_PX);
    let mut keys = Vec::new();
    let n_cat = chart.categories.len().max(1);
    let n_ser = chart.series.len().max(1);
    let y_max = chart
        .series
        .iter()
        .flat_map(|s| s.1.iter())
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0_f64, f64::max)
        .max(1e-9)
        * 1.1;
    let mut c = ChartBuilder::on(&plot)
        .caption(&chart.title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(50)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.5..n_cat as f64 - 0.5, 0.0..y_max)?;
    c.configure_mesh()
        .x_desc(chart.x_label.as_str())
        .y_desc(chart.y_label.as_str())
        .x_labels(0)
        .light_line_style(WHITE.mix(0.0))
        .disable_x_mesh()
        .draw()?;
    let width = 0.8 / n_ser as f64;
    for (k, (label, values)) in chart.series.iter().enumerate() {
        let colour = palette(k);
        c.draw_series(
            values
                .iter()
                .enumerate()
                .filter(|(_, v)| v.is_finite())
                .map(|(i, &v)| {
                    let x0 = i as f64 - 0.4 + k as f64 * width;
                    Rectangle::new([(x0, 0.0), (x0 + width * 0.9, v)], colour.filled())
                }),
        )?;
        keys.push((label.clone(), Key::Box(colour.to_rgba())));
    }
    // Category names under their groups, placed in pixels (plotters' tick labels sit on ticks).
    let style =
        TextStyle::from(("sans-serif", 14).into_font()).pos(Pos::new(HPos::Center, VPos::Top));
    for (i, name) in chart.categories.iter().enumerate() {
        let (px, py) = c.backend_coord(&(i as f64, 0.0));
        plot.draw(&Text::new(name.clone(), (px, py + 8), style.clone()))?;
    }
    draw_legend(&legend, &keys)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_chart_has_every_label_and_the_band() {
        let chart = LineChart {
            title: "pass 7".into(),
            x_label: "s (mm)".into(),
            y_label: "contour error (µm)".into(),
            series: vec![
                Series {
                    label: "measured".into(),
                    points: vec![(0.0, 3.0), (1.0, 5.0), (2.0, 4.0)],
                },
                Series {
                    label: "predicted".into(),
                    points: vec![(0.0, 2.5), (1.0, 4.5), (2.0, 4.2)],
                },
            ],
            shade: Some(Shade {
                label: "3σ band".into(),
                x: vec![0.0, 1.0, 2.0],
                lower: vec![1.0, 3.0, 3.0],
                upper: vec![4.0, 6.0, 5.5],
            }),
            limits: vec![("E_max".into(), 15.0)],
        };
        let svg = line_chart(&chart).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..60.min(svg.len())]);
        for label in [
            "pass 7",
            "measured",
            "predicted",
            "3σ band",
            "E_max",
            "s (mm)",
        ] {
            assert!(svg.contains(label), "missing {label}");
        }
        assert!(svg.contains("<polygon"));
    }

    #[test]
    fn degenerate_and_empty_charts_render() {
        let empty = LineChart {
            title: "nothing".into(),
            ..Default::default()
        };
        assert!(line_chart(&empty).unwrap().contains("nothing"));
        let flat = LineChart {
            series: vec![Series {
                label: "flat".into(),
                points: vec![(1.0, 2.0), (1.0, 2.0)],
            }],
            ..Default::default()
        };
        assert!(line_chart(&flat).is_ok());
        let bars = BarChart {
            title: "cycle time".into(),
            y_label: "s".into(),
            categories: vec!["airfoil".into(), "gear".into()],
            series: vec![
                ("pass-to-pass".into(), vec![10.0, 12.0]),
                ("level-to-level".into(), vec![11.0, f64::NAN]),
            ],
            ..Default::default()
        };
        let svg = bar_chart(&bars).unwrap();
        assert!(svg.contains("airfoil") && svg.contains("level-to-level"));
        assert!(svg.matches("<rect").count() >= 3);
    }

    /// Every `<text>` of an SVG: its x (px) and its content, trimmed.
    pub(crate) fn texts(svg: &str) -> Vec<(f64, String)> {
        svg.split("<text")
            .skip(1)
            .filter_map(|t| {
                let x = t.split("x=\"").nth(1)?.split('"').next()?.parse().ok()?;
                let body = t.split_once('>')?.1.split("</text>").next()?;
                Some((x, body.trim().to_string()))
            })
            .collect()
    }

    fn band_chart(lower: Vec<f64>) -> LineChart {
        LineChart {
            title: "gear: pass 5".into(),
            x_label: "s (mm)".into(),
            y_label: "contour error (µm)".into(),
            series: vec![Series {
                label: "measured".into(),
                points: vec![(0.0, 3.0), (1.0, 5.0), (2.0, 14.9)],
            }],
            shade: Some(Shade {
                label: "±3σ".into(),
                x: vec![0.0, 1.0, 2.0],
                lower,
                upper: vec![8.0, 9.0, 16.0],
            }),
            limits: vec![("limit".into(), 15.0)],
        }
    }

    #[test]
    fn the_legend_stands_right_of_the_plot_area() {
        let svg = line_chart(&band_chart(vec![0.0, 1.0, 2.0])).unwrap();
        let texts = texts(&svg);
        let plot_right_px = f64::from(SIZE_PX.0 - LEGEND_PX);
        for label in ["measured", "±3σ", "limit"] {
            let (x, _) = texts
                .iter()
                .find(|(_, t)| t == label)
                .unwrap_or_else(|| panic!("no legend entry {label}: {texts:?}"));
            assert!(*x > plot_right_px, "{label} at x = {x} px");
        }
        // The chart's own texts (title, ticks) stay in the plot area.
        assert!(
            texts
                .iter()
                .filter(|(_, t)| t == "gear: pass 5" || t == "10.0")
                .all(|(x, _)| *x < plot_right_px),
            "{texts:?}"
        );
        let bars = bar_chart(&BarChart {
            title: "t".into(),
            x_label: "pass".into(),
            y_label: "cycle time (s)".into(),
            categories: vec!["0".into(), "1".into()],
            series: vec![("caps".into(), vec![1.0, 2.0])],
        })
        .unwrap();
        let texts = super::tests::texts(&bars);
        assert!(texts.iter().any(|(_, t)| t == "pass"), "{texts:?}");
        let (x, _) = texts.iter().find(|(_, t)| t == "caps").unwrap();
        assert!(*x > plot_right_px);
    }

    #[test]
    fn a_quantity_never_negative_gets_an_axis_from_zero() {
        let negative_tick = |svg: &str| {
            texts(svg)
                .iter()
                .any(|(_, t)| t.starts_with('-') && t[1..].parse::<f64>().is_ok())
        };
        assert!(!negative_tick(
            &line_chart(&band_chart(vec![0.0, 1.0, 2.0])).unwrap()
        ));
        // A band that does go below zero shows it (the check above could fail).
        assert!(negative_tick(
            &line_chart(&band_chart(vec![-6.0, 1.0, 2.0])).unwrap()
        ));
    }
}
