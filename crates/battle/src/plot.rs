//! Line plots for run dirs: a few labelled series, each with an optional shaded band (mean ± std),
//! axes with labels and a legend, rendered as PNG bytes or SVG text (the caller writes them
//! atomically with [`crate::RunDir::write_atomic`]). `battle pbrl` draws the paper's Figure 9 with
//! it (learned vs true reward along an episode); curves of success rate against steps use the
//! same function.
//!
//! Text is drawn with the embedded DejaVu Sans (the `dejavu` crate, via plotters' `ab_glyph`
//! backend), so rendering needs no system font; PNGs are encoded with the `png` crate.

use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;

/// The font family name the plots use (registered once from the embedded DejaVu Sans).
const FONT: &str = "sans-serif";

/// Matplotlib's first colours, as in the paper's figures: blue (learned reward), orange (true
/// reward), then green and red.
pub const PALETTE: [[u8; 3]; 4] = [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40]];

/// One line of a [`LinePlot`].
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// The legend entry.
    pub label: String,
    /// RGB colour of the line (and, lighter, of its band).
    pub color: [u8; 3],
    /// (x, y) points, drawn in order.
    pub points: Vec<(f64, f64)>,
    /// Optional shaded band, (x, low, high) per point (e.g. mean ± std).
    pub band: Option<Vec<(f64, f64, f64)>>,
}

/// A plot of [`Series`] against a common x axis.
#[derive(Clone, Debug, PartialEq)]
pub struct LinePlot {
    /// Title above the plot.
    pub title: String,
    /// Label of the x axis.
    pub x_label: String,
    /// Label of the y axis.
    pub y_label: String,
    /// The lines, drawn in order (later ones on top, each narrower than the one below it, so
    /// lines that coincide stay visible), with a marker of the series' own shape at each point.
    pub series: Vec<Series>,
    /// A fixed y range (e.g. `(0, 1)` for rates): bands are clipped to it and the axis spans it
    /// (padded by 2 %) whatever the data; `None` fits the axis to the data.
    pub y_bounds: Option<(f64, f64)>,
}

impl LinePlot {
    /// A plot with its y axis fitted to the data.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        LinePlot {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
            y_bounds: None,
        }
    }

    /// The same plot with the y axis fixed to `[lo, hi]` (rates: `(0.0, 1.0)`).
    pub fn with_y_bounds(mut self, lo: f64, hi: f64) -> Self {
        self.y_bounds = Some((lo, hi));
        self
    }
}

/// Why a plot could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Nothing to draw.
    #[error("plot `{title}` has no points to draw")]
    Empty {
        /// The plot's title.
        title: String,
    },
    /// A coordinate is NaN or infinite.
    #[error("series `{series}` of plot `{title}` has a non-finite coordinate")]
    NonFinite {
        /// The plot's title.
        title: String,
        /// The offending series.
        series: String,
    },
    /// The drawing backend or the PNG encoder failed.
    #[error("cannot render plot `{title}`: {message}")]
    Render {
        /// The plot's title.
        title: String,
        /// The backend's or encoder's message.
        message: String,
    },
}

impl LinePlot {
    /// The plot as a `width` × `height` RGB PNG file's bytes.
    pub fn to_png(&self, width: u32, height: u32) -> Result<Vec<u8>, PlotError> {
        self.check()?;
        let mut rgb = vec![0u8; width as usize * height as usize * 3];
        {
            let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
            self.draw(&root)?;
            root.present().map_err(|e| self.render_error(e))?;
        }
        let mut bytes = Vec::new();
        let mut encoder = png::Encoder::new(&mut bytes, width, height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        encoder
            .write_header()
            .and_then(|mut w| w.write_image_data(&rgb).and_then(|()| w.finish()))
            .map_err(|e| self.render_error(e))?;
        Ok(bytes)
    }

    /// The plot as a `width` × `height` SVG document.
    pub fn to_svg(&self, width: u32, height: u32) -> Result<String, PlotError> {
        self.check()?;
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
            self.draw(&root)?;
            root.present().map_err(|e| self.render_error(e))?;
        }
        Ok(svg)
    }

    /// Refuses empty plots and non-finite coordinates (plotters would draw garbage).
    fn check(&self) -> Result<(), PlotError> {
        if self.series.iter().all(|s| s.points.is_empty()) {
            return Err(PlotError::Empty {
                title: self.title.clone(),
            });
        }
        for s in &self.series {
            let band = s.band.iter().flatten().flat_map(|&(x, lo, hi)| [x, lo, hi]);
            if !s
                .points
                .iter()
                .flat_map(|&(x, y)| [x, y])
                .chain(band)
                .all(f64::is_finite)
            {
                return Err(PlotError::NonFinite {
                    title: self.title.clone(),
                    series: s.label.clone(),
                });
            }
        }
        Ok(())
    }

    fn render_error(&self, e: impl std::fmt::Display) -> PlotError {
        PlotError::Render {
            title: self.title.clone(),
            message: e.to_string(),
        }
    }

    /// The x and y ranges covering every point and band, y padded by 5%.
    fn ranges(&self) -> ((f64, f64), (f64, f64)) {
        let (mut x, mut y) = ((f64::MAX, f64::MIN), (f64::MAX, f64::MIN));
        let mut cover = |px: f64, py: f64| {
            x = (x.0.min(px), x.1.max(px));
            y = (y.0.min(py), y.1.max(py));
        };
        for s in &self.series {
            s.points.iter().for_each(|&(px, py)| cover(px, py));
            for &(px, lo, hi) in s.band.iter().flatten() {
                cover(px, lo);
                cover(px, hi);
            }
        }
        let widen = |(lo, hi): (f64, f64), pad: f64| {
            if hi - lo > f64::EPSILON * lo.abs().max(1.0) {
                (lo - pad * (hi - lo), hi + pad * (hi - lo))
            } else {
                (lo - 1.0, hi + 1.0)
            }
        };
        let y = match self.y_bounds {
            Some(b) => widen(b, 0.02),
            None => widen(y, 0.05),
        };
        (widen(x, 0.0), y)
    }

    /// A band's (low, high), clipped to [`LinePlot::y_bounds`].
    fn clip(&self, lo: f64, hi: f64) -> (f64, f64) {
        match self.y_bounds {
            Some((a, b)) => (lo.clamp(a, b), hi.clamp(a, b)),
            None => (lo, hi),
        }
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError> {
        register_font().map_err(|m| self.render_error(m))?;
        let err = |e: DrawingAreaErrorKind<DB::ErrorType>| self.render_error(e);
        root.fill(&WHITE).map_err(err)?;
        let ((x0, x1), (y0, y1)) = self.ranges();
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FONT, 22))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(self.x_label.as_str())
            .y_desc(self.y_label.as_str())
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .light_line_style(RGBColor(235, 235, 235))
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .draw()
            .map_err(err)?;
        let n = self.series.len() as u32;
        for (k, s) in self.series.iter().enumerate() {
            let color = RGBColor(s.color[0], s.color[1], s.color[2]);
            let width = 2 + 2 * (n - 1 - k as u32);
            if let Some(band) = &s.band {
                // The band as one polygon: the upper edge forwards, the lower edge backwards.
                let outline: Vec<(f64, f64)> = band
                    .iter()
                    .map(|&(x, lo, hi)| (x, self.clip(lo, hi).1))
                    .chain(
                        band.iter()
                            .rev()
                            .map(|&(x, lo, hi)| (x, self.clip(lo, hi).0)),
                    )
                    .collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        outline,
                        color.mix(0.25).filled(),
                    )))
                    .map_err(err)?;
            }
            chart
                .draw_series(LineSeries::new(
                    s.points.iter().copied(),
                    color.stroke_width(width),
                ))
                .map_err(err)?
                .label(s.label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(width))
                });
            let size = 3 + width as i32;
            match k % 3 {
                0 => chart.draw_series(
                    s.points
                        .iter()
                        .map(|&p| Circle::new(p, size, color.filled())),
                ),
                1 => chart.draw_series(
                    s.points
                        .iter()
                        .map(|&p| TriangleMarker::new(p, size + 1, color.filled())),
                ),
                _ => chart.draw_series(
                    s.points
                        .iter()
                        .map(|&p| Cross::new(p, size, color.stroke_width(2))),
                ),
            }
            .map_err(err)?;
        }
        chart
            .configure_series_labels()
            .label_font((FONT, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(err)?;
        Ok(())
    }
}

/// A tick label: integers without decimals (steps), other values with at most 3 decimals.
fn tick(v: &f64) -> String {
    if (v - v.round()).abs() < 1e-9 * v.abs().max(1.0) {
        format!("{:.0}", v.round() + 0.0)
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    }
}

/// Registers the embedded DejaVu Sans under [`FONT`] (once per process).
fn register_font() -> Result<(), String> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
                .map_err(|_| "the embedded DejaVu Sans font does not parse".to_owned())
        })
        .clone()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plot() -> LinePlot {
        let xs: Vec<f64> = (0..100).map(f64::from).collect();
        LinePlot {
            title: "demo".into(),
            x_label: "step".into(),
            y_label: "reward".into(),
            y_bounds: None,
            series: vec![
                Series {
                    label: "learned".into(),
                    color: PALETTE[0],
                    points: xs.iter().map(|&x| (x, (x / 10.0).sin())).collect(),
                    band: Some(
                        xs.iter()
                            .map(|&x| (x, (x / 10.0).sin() - 0.2, (x / 10.0).sin() + 0.2))
                            .collect(),
                    ),
                },
                Series {
                    label: "true".into(),
                    color: PALETTE[1],
                    points: xs.iter().map(|&x| (x, (x / 10.0).cos())).collect(),
                    band: None,
                },
            ],
        }
    }

    /// Decodes an RGB PNG: (width, height, pixels).
    fn decode(bytes: &[u8]) -> (u32, u32, Vec<u8>) {
        let reader = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = reader.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgb);
        buf.truncate(info.buffer_size());
        (info.width, info.height, buf)
    }

    #[test]
    fn png_decodes_with_the_size_the_lines_and_the_band() {
        let bytes = plot().to_png(640, 400).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let (w, h, px) = decode(&bytes);
        assert_eq!((w, h), (640, 400));
        let count = |c: [u8; 3]| px.chunks_exact(3).filter(|p| *p == c).count();
        // Mostly white background, both line colours drawn exactly, text and axes in black.
        assert!(count([255, 255, 255]) > (w * h / 2) as usize);
        assert!(count(PALETTE[0]) > 200, "blue line: {}", count(PALETTE[0]));
        assert!(
            count(PALETTE[1]) > 200,
            "orange line: {}",
            count(PALETTE[1])
        );
        assert!(count([0, 0, 0]) > 100, "axes, ticks and text");
        // The band: blue at 25% over white.
        let band = |p: &[u8]| p[2] > 200 && p[0] > 170 && p[0] < 215 && p[1] > 200 && p[1] < 235;
        let tinted = px.chunks_exact(3).filter(|p| band(p)).count();
        assert!(tinted > 2000, "band pixels: {tinted}");
        // Without the band there are no tinted pixels.
        let mut bare = plot();
        bare.series[0].band = None;
        let (_, _, px) = decode(&bare.to_png(640, 400).unwrap());
        assert!(px.chunks_exact(3).filter(|p| band(p)).count() < tinted / 10);
    }

    #[test]
    fn svg_holds_the_labels_and_the_legend() {
        let svg = plot().to_svg(640, 400).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..80.min(svg.len())]);
        for text in ["demo", "step", "reward", "learned", "true"] {
            assert!(
                svg.contains(&format!(">\n{text}\n</text>")),
                "missing text `{text}`"
            );
        }
        assert!(svg.contains("polyline") || svg.contains("path"), "no line");
        assert!(svg.contains("polygon"), "no band");
    }

    #[test]
    fn tick_labels_drop_needless_decimals() {
        let labels: Vec<String> = [0.0, 20.0, -0.0, 0.5, -1.25, 0.1 + 0.2, 1e6]
            .iter()
            .map(tick)
            .collect();
        assert_eq!(labels, ["0", "20", "0", "0.5", "-1.25", "0.3", "1000000"]);
    }

    #[test]
    fn empty_and_non_finite_plots_are_refused() {
        let mut p = plot();
        p.series.iter_mut().for_each(|s| s.points.clear());
        assert!(matches!(p.to_png(100, 100), Err(PlotError::Empty { .. })));
        let mut p = plot();
        p.series[1].points[3].1 = f64::NAN;
        let err = p.to_svg(100, 100).unwrap_err();
        assert!(matches!(err, PlotError::NonFinite { .. }), "{err}");
        assert!(err.to_string().contains("`true`"), "{err}");
    }

    #[test]
    fn rates_keep_their_unit_axis_and_bands_are_clipped_to_it() {
        let zero = |label: &str, color| Series {
            label: label.into(),
            color,
            points: vec![(0.0, 0.0), (10.0, 0.0)],
            band: Some(vec![(0.0, -0.4, 0.4), (10.0, -0.4, 0.4)]),
        };
        let p = LinePlot::new("all zero", "step", "success rate").with_y_bounds(0.0, 1.0);
        let p = LinePlot {
            series: vec![zero("a", PALETTE[0]), zero("b", PALETTE[1])],
            ..p
        };
        let (_, (y0, y1)) = p.ranges();
        assert!(
            (y0 + 0.02).abs() < 1e-12 && (y1 - 1.02).abs() < 1e-12,
            "{y0} {y1}"
        );
        assert_eq!(p.clip(-0.4, 0.4), (0.0, 0.4));
        // Both coinciding lines show: the lower one is drawn wider than the one on top of it.
        let png = p.to_png(400, 300).unwrap();
        let (_, _, px) = decode(&png);
        let count = |c: [u8; 3]| px.chunks_exact(3).filter(|p| *p == c).count();
        assert!(
            count(PALETTE[0]) > 100,
            "first series hidden: {}",
            count(PALETTE[0])
        );
        assert!(
            count(PALETTE[1]) > 100,
            "second series: {}",
            count(PALETTE[1])
        );
    }

    #[test]
    fn a_constant_series_still_gets_a_y_range() {
        let p = LinePlot {
            title: "flat".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            y_bounds: None,
            series: vec![Series {
                label: "c".into(),
                color: PALETTE[2],
                points: vec![(0.0, 2.0), (1.0, 2.0)],
                band: None,
            }],
        };
        assert_eq!(p.ranges(), ((0.0, 1.0), (1.0, 3.0)));
        assert!(p.to_png(200, 150).is_ok());
    }
}
