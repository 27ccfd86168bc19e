//! Line charts on the unit square as PNG files, for the PR and F1-versus-threshold curves.
//!
//! Lines, grid and frame are drawn by `plotters` on its bitmap backend into an RGB buffer,
//! which the `png` crate encodes. `plotters` is built without its text features (`ttf` needs
//! the system's fonts through font-kit/fontconfig, `ab_glyph` a font file), and its built-in
//! fallback cannot draw text (it panics), so no text goes through `plotters`: the title, axis
//! labels, tick labels and legend are stamped onto the buffer afterwards from the
//! public-domain `font8x8` bitmap font. Nothing is read from the system.

use std::path::Path;

use plotters::prelude::*;

use crate::error::{EvalError, Result};
use crate::text::text_width;

/// One line of a chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// `(x, y)` points in `[0, 1]²`, drawn in order.
    pub points: Vec<(f64, f64)>,
    /// Drawn thick and black (e.g. the all-classes curve).
    pub emphasis: bool,
}

/// A chart of lines over `[0, 1] x [0, 1]`.
#[derive(Debug, Clone, PartialEq)]
pub struct LineChart {
    /// Title, above the plot.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// The lines, drawn in order, listed in the legend.
    pub series: Vec<Series>,
}

/// Chart size, px.
pub const CHART_SIZE: (u32, u32) = (800, 600);

const LEFT: u32 = 64;
const RIGHT: u32 = 210;
const TOP: u32 = 40;
const BOTTOM: u32 = 56;

/// The tab10 colours.
const PALETTE: [(u8, u8, u8); 10] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
];

/// The colour of series `i`: black when emphasised, else the palette in order of the
/// non-emphasised series (so a class keeps its colour whether or not an "all" line leads).
fn series_color(series: &[Series], i: usize) -> (u8, u8, u8) {
    match series.get(i) {
        Some(s) if !s.emphasis => {
            let k = series[..i].iter().filter(|s| !s.emphasis).count();
            PALETTE[k % PALETTE.len()]
        }
        _ => (0, 0, 0),
    }
}

/// An RGB buffer with text stamping.
struct Canvas<'a> {
    buf: &'a mut [u8],
    width: u32,
    height: u32,
}

impl Canvas<'_> {
    fn put(&mut self, x: i64, y: i64, c: (u8, u8, u8)) {
        if x < 0 || y < 0 || x >= i64::from(self.width) || y >= i64::from(self.height) {
            return;
        }
        let i = ((y as usize) * self.width as usize + x as usize) * 3;
        if let Some(px) = self.buf.get_mut(i..i + 3) {
            px.copy_from_slice(&[c.0, c.1, c.2]);
        }
    }

    /// Text with its top-left corner at (x, y), `scale` px per font pixel; `vertical` turns
    /// it 90° counter-clockwise (reading upwards from (x, y) as its bottom-left).
    fn text(&mut self, x: i64, y: i64, text: &str, scale: i64, vertical: bool, c: (u8, u8, u8)) {
        crate::text::rasterize(text, scale, |u, v, on| match (on, vertical) {
            (false, _) => {}
            (true, true) => self.put(x + v, y - u, c),
            (true, false) => self.put(x + u, y + v, c),
        });
    }
}

fn plot_err(path: &Path, e: impl std::fmt::Display) -> EvalError {
    EvalError::Plot {
        path: path.into(),
        message: e.to_string(),
    }
}

/// Renders `chart` into an RGB8 buffer of [`CHART_SIZE`]. `path` names the file in errors.
pub fn render_line_chart(chart: &LineChart, path: &Path) -> Result<Vec<u8>> {
    let (w, h) = CHART_SIZE;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let (pw, ph) = (w - LEFT - RIGHT, h - TOP - BOTTOM);
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let area = root.margin(TOP, BOTTOM, LEFT, RIGHT);
        let mut cc = ChartBuilder::on(&area)
            .build_cartesian_2d(0f64..1f64, 0f64..1f64)
            .map_err(|e| plot_err(path, e))?;
        let grid = RGBColor(225, 225, 225);
        for i in 0..=10 {
            let v = f64::from(i) / 10.0;
            for line in [vec![(v, 0.0), (v, 1.0)], vec![(0.0, v), (1.0, v)]] {
                cc.draw_series(LineSeries::new(line, grid))
                    .map_err(|e| plot_err(path, e))?;
            }
        }
        for (i, s) in chart.series.iter().enumerate() {
            let (r, g, b) = series_color(&chart.series, i);
            let style = RGBColor(r, g, b).stroke_width(if s.emphasis { 3 } else { 2 });
            let pts = s
                .points
                .iter()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .map(|&(x, y)| (x.clamp(0.0, 1.0), y.clamp(0.0, 1.0)));
            cc.draw_series(LineSeries::new(pts, style))
                .map_err(|e| plot_err(path, e))?;
        }
        area.draw(&Rectangle::new(
            [(0, 0), (pw as i32 - 1, ph as i32 - 1)],
            BLACK.stroke_width(1),
        ))
        .map_err(|e| plot_err(path, e))?;
        // Legend swatches.
        let legend = root.margin(TOP + 4, BOTTOM, w - RIGHT + 12, 0);
        for (i, s) in chart.series.iter().take(legend_rows()).enumerate() {
            let (r, g, b) = series_color(&chart.series, i);
            let y = i as i32 * 14 + 4;
            legend
                .draw(&PathElement::new(
                    vec![(0, y), (18, y)],
                    RGBColor(r, g, b).stroke_width(if s.emphasis { 3 } else { 2 }),
                ))
                .map_err(|e| plot_err(path, e))?;
        }
        root.present().map_err(|e| plot_err(path, e))?;
    }
    let mut canvas = Canvas {
        buf: &mut buf,
        width: w,
        height: h,
    };
    let black = (0, 0, 0);
    let (l, t, b) = (i64::from(LEFT), i64::from(TOP), i64::from(h - BOTTOM));
    let (pw, ph) = (i64::from(pw), i64::from(ph));
    let title_x = l + (pw - text_width(&chart.title, 2)) / 2;
    canvas.text(title_x.max(2), 12, &chart.title, 2, false, black);
    for i in 0..=10 {
        let label = format!("{:.1}", f64::from(i) / 10.0);
        let lw = text_width(&label, 1);
        let x = l + pw * i64::from(i) / 10;
        canvas.text(x - lw / 2, b + 6, &label, 1, false, black);
        let y = b - 1 - (ph - 1) * i64::from(i) / 10;
        canvas.text(l - lw - 6, y - 4, &label, 1, false, black);
    }
    let xw = text_width(&chart.x_label, 2);
    canvas.text(l + (pw - xw) / 2, b + 24, &chart.x_label, 2, false, black);
    let yw = text_width(&chart.y_label, 2);
    canvas.text(8, t + (ph + yw) / 2, &chart.y_label, 2, true, black);
    let lx = i64::from(w - RIGHT + 12) + 24;
    let max_chars = ((i64::from(RIGHT) - 40) / 8) as usize;
    let rows = legend_rows();
    for (i, s) in chart.series.iter().take(rows).enumerate() {
        let mut label: String = s.label.chars().take(max_chars).collect();
        if i + 1 == rows && chart.series.len() > rows {
            label = format!("+{} more", chart.series.len() - rows + 1);
        }
        canvas.text(lx, t + 4 + i as i64 * 14, &label, 1, false, black);
    }
    Ok(buf)
}

fn legend_rows() -> usize {
    ((CHART_SIZE.1 - TOP - BOTTOM) / 14) as usize
}

/// Encodes an RGB8 buffer as a PNG file.
pub fn write_png(path: &Path, rgb: &[u8], (width, height): (u32, u32)) -> Result<()> {
    let io = |source| EvalError::Io {
        path: path.into(),
        source,
    };
    let file = std::fs::File::create(path).map_err(io)?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(|e| plot_err(path, e))?;
    writer
        .write_image_data(rgb)
        .map_err(|e| plot_err(path, e))?;
    writer.finish().map_err(|e| plot_err(path, e))
}

/// Renders `chart` and writes it to `path` as PNG.
pub fn write_line_chart(path: &Path, chart: &LineChart) -> Result<()> {
    let rgb = render_line_chart(chart, path)?;
    write_png(path, &rgb, CHART_SIZE)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_lines_text_and_a_png() {
        let chart = LineChart {
            title: "PR curve".into(),
            x_label: "recall".into(),
            y_label: "precision".into(),
            series: vec![
                Series {
                    label: "face".into(),
                    points: vec![(0.0, 1.0), (0.5, 0.8), (1.0, 0.2)],
                    emphasis: false,
                },
                Series {
                    label: "all".into(),
                    points: vec![(0.0, 0.0), (1.0, 1.0)],
                    emphasis: true,
                },
            ],
        };
        let path =
            std::env::temp_dir().join(format!("lifebuoy-eval-plot-{}.png", std::process::id()));
        let rgb = render_line_chart(&chart, &path).unwrap();
        let (w, h) = CHART_SIZE;
        assert_eq!(rgb.len(), (w * h * 3) as usize);
        let px = |x: u32, y: u32| {
            let i = ((y * w + x) * 3) as usize;
            (rgb[i], rgb[i + 1], rgb[i + 2])
        };
        // The diagonal "all" line passes through the plot's centre, black.
        let (cx, cy) = (LEFT + (w - LEFT - RIGHT) / 2, TOP + (h - TOP - BOTTOM) / 2);
        let near_black = (cx - 2..=cx + 2)
            .flat_map(|x| (cy - 2..=cy + 2).map(move |y| (x, y)))
            .any(|(x, y)| px(x, y) == (0, 0, 0));
        assert!(near_black);
        // The first series' colour appears; the title row has black text pixels.
        assert!(rgb.chunks(3).any(|p| p == [31, 119, 180]));
        assert!((0..w).any(|x| (12..28).any(|y| px(x, y) == (0, 0, 0))));
        write_line_chart(&path, &chart).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        std::fs::remove_file(&path).unwrap();
        let bad = Path::new("/nonexistent-dir/x.png");
        assert!(matches!(
            write_line_chart(bad, &chart),
            Err(EvalError::Io { .. })
        ));
    }
}
