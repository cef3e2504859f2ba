//! PNG line charts for benchmark reports (plotters, bitmap backend, the DejaVu Sans font
//! embedded by the `dejavu` crate so no system font is needed). Written atomically.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::error::{Error, Result};
use crate::io::atomic::write_bytes_atomic;

/// One curve.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
    /// Dashed reference curve (a bound, a target) rather than a measurement.
    pub dashed: bool,
}

/// A chart.
#[derive(Clone, Debug)]
pub struct Chart {
    /// Title.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// Logarithmic x axis.
    pub log_x: bool,
    /// Logarithmic y axis.
    pub log_y: bool,
    /// Curves.
    pub series: Vec<Series>,
}

const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(80, 80, 80),
    RGBColor(23, 190, 207),
    RGBColor(188, 189, 34),
];

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is a static asset of a published crate: it parses.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

fn range(values: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && (!log || *v > 0.0)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (if log { 0.1 } else { 0.0 }, 1.0);
    }
    if log {
        (lo / 1.3, hi * 1.3)
    } else {
        let pad = ((hi - lo) * 0.08).max(1e-9 + lo.abs() * 1e-3);
        (lo - pad, hi + pad)
    }
}

/// Draws `chart` into an 900×600 PNG at `path`.
pub fn write_chart(path: &Path, chart: &Chart) -> Result<()> {
    register_font();
    let (w, h) = (900u32, 600u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let err = |e: String| Error::Format {
        path: path.to_owned(),
        message: e,
    };
    let pts = || chart.series.iter().flat_map(|s| s.points.iter());
    let (x0, x1) = range(pts().map(|p| p.0), chart.log_x);
    let (y0, y1) = range(pts().map(|p| p.1), chart.log_y);
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        macro_rules! draw {
            ($xr:expr, $yr:expr) => {{
                let mut c = ChartBuilder::on(&root)
                    .caption(&chart.title, ("sans-serif", 22))
                    .margin(12)
                    .x_label_area_size(44)
                    .y_label_area_size(70)
                    .build_cartesian_2d($xr, $yr)
                    .map_err(|e| err(e.to_string()))?;
                c.configure_mesh()
                    .x_desc(chart.x_label.as_str())
                    .y_desc(chart.y_label.as_str())
                    .label_style(("sans-serif", 14))
                    .draw()
                    .map_err(|e| err(e.to_string()))?;
                for (i, s) in chart.series.iter().enumerate() {
                    let color = PALETTE[i % PALETTE.len()];
                    let style = ShapeStyle::from(&color).stroke_width(2);
                    let points: Vec<(f64, f64)> = s
                        .points
                        .iter()
                        .copied()
                        .filter(|p| p.0.is_finite() && p.1.is_finite())
                        .filter(|p| !chart.log_y || p.1 > 0.0)
                        .collect();
                    let series = if s.dashed {
                        c.draw_series(DashedLineSeries::new(points.clone(), 8, 5, style))
                            .map_err(|e| err(e.to_string()))?
                    } else {
                        c.draw_series(LineSeries::new(points.clone(), style))
                            .map_err(|e| err(e.to_string()))?;
                        c.draw_series(points.iter().map(|&p| Circle::new(p, 3, color.filled())))
                            .map_err(|e| err(e.to_string()))?
                    };
                    series
                        .label(s.label.as_str())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
                }
                c.configure_series_labels()
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .label_font(("sans-serif", 14))
                    .draw()
                    .map_err(|e| err(e.to_string()))?;
            }};
        }
        match (chart.log_x, chart.log_y) {
            (true, true) => draw!((x0..x1).log_scale(), (y0..y1).log_scale()),
            (true, false) => draw!((x0..x1).log_scale(), y0..y1),
            (false, true) => draw!(x0..x1, (y0..y1).log_scale()),
            (false, false) => draw!(x0..x1, y0..y1),
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    write_png_rgb(path, &buf, w, h)
}

use image::ImageEncoder;

/// Encodes an RGB8 buffer as PNG and writes it atomically.
fn write_png_rgb(path: &Path, buf: &[u8], w: u32, h: u32) -> Result<()> {
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(buf, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| Error::Format {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
    write_bytes_atomic(path, &png)
}

/// A diverging blue–white–red colour for t ∈ [−1, 1].
fn diverging(t: f64) -> RGBColor {
    let t = t.clamp(-1.0, 1.0);
    let lerp = |a: f64, b: f64, s: f64| (a + (b - a) * s).round() as u8;
    if t < 0.0 {
        let s = -t;
        RGBColor(
            lerp(255.0, 33.0, s),
            lerp(255.0, 102.0, s),
            lerp(255.0, 172.0, s),
        )
    } else {
        RGBColor(
            lerp(255.0, 178.0, t),
            lerp(255.0, 24.0, t),
            lerp(255.0, 43.0, t),
        )
    }
}

/// Draws an n × n map (row 0 at the top; NaN: outside, grey) with a symmetric diverging
/// colour scale and its range in the caption, as a 700 × 760 PNG at `path`.
pub fn write_map(path: &Path, title: &str, values: &[f64], n: usize) -> Result<()> {
    register_font();
    let (w, h) = (700u32, 760u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let err = |e: String| Error::Format {
        path: path.to_owned(),
        message: e,
    };
    let finite = || values.iter().copied().filter(|v| v.is_finite());
    let lo = finite().fold(f64::INFINITY, f64::min);
    let hi = finite().fold(f64::NEG_INFINITY, f64::max);
    let scale = lo.abs().max(hi.abs()).max(1e-300);
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let caption = format!("{title}\nmin {lo:.4}, max {hi:.4}, PV {:.4}", hi - lo);
        for (i, line) in caption.lines().enumerate() {
            root.draw(&Text::new(
                line.to_owned(),
                (20, 12 + 26 * i as i32),
                ("sans-serif", 20).into_font(),
            ))
            .map_err(|e| err(e.to_string()))?;
        }
        let (x0, y0, side) = (30i32, 80i32, 640i32);
        let cell = side as f64 / n as f64;
        for (i, &v) in values.iter().enumerate() {
            let (r, c) = ((i / n) as f64, (i % n) as f64);
            let color = if v.is_finite() {
                diverging(v / scale)
            } else {
                RGBColor(200, 200, 200)
            };
            let a = (x0 + (c * cell) as i32, y0 + (r * cell) as i32);
            let b = (
                x0 + ((c + 1.0) * cell).ceil() as i32,
                y0 + ((r + 1.0) * cell).ceil() as i32,
            );
            root.draw(&Rectangle::new([a, b], color.filled()))
                .map_err(|e| err(e.to_string()))?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    write_png_rgb(path, &buf, w, h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chart_renders_to_a_png_with_ink() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.png");
        let chart = Chart {
            title: "test".into(),
            x_label: "SNR".into(),
            y_label: "rms [px]".into(),
            log_x: true,
            log_y: true,
            series: vec![
                Series {
                    label: "a".into(),
                    points: vec![(10.0, 0.1), (100.0, 0.01)],
                    dashed: false,
                },
                Series {
                    label: "bound".into(),
                    points: vec![(10.0, 0.08), (100.0, 0.008)],
                    dashed: true,
                },
            ],
        };
        write_chart(&p, &chart).unwrap();
        let img = image::open(&p).unwrap().into_rgb8();
        assert_eq!(img.dimensions(), (900, 600));
        // Some pixels carry the first series' colour: the curve was drawn, not just the frame.
        let blue = img.pixels().filter(|p| p.0 == [31, 119, 180]).count();
        assert!(blue > 100, "{blue} curve pixels");
    }
}
