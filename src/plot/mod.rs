//! Plots as files a person can open: training curves ([`line_plot`], with confidence bands
//! [`line_plot_with_bands`]), grouped bars with error bars ([`bar_chart`]) and cross-play grids
//! ([`heatmap`]), as SVG or PNG chosen by the file extension.
//!
//! Text in PNGs is rasterised from a font compiled into the binary (an ASCII, Latin-1 and Greek
//! subset of DejaVu Sans, see `DejaVuSans-LICENSE.txt` beside this file), so plotting works on a
//! machine with no fonts installed. Every file is drawn and encoded in memory and then written
//! with [`crate::io::write_atomic`], so a failure never leaves a half-written plot behind.

use std::io;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ndarray::Array2;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::FontTransform;

/// DejaVu Sans restricted to the characters plots use (about 35 KB instead of 760 KB).
const FONT_BYTES: &[u8] = include_bytes!("DejaVuSans-subset.ttf");

/// The family every text element asks for; the embedded font is registered under it.
const FONT_FAMILY: &str = "sans-serif";

/// Pixel size of line plots.
const LINE_PLOT_SIZE: (u32, u32) = (960, 600);

/// Series colours (Tableau 10): distinguishable, and readable on white.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Anchors of the viridis colour map (perceptually uniform, readable in grey scale and by
/// colour-blind readers), interpolated linearly between.
const VIRIDIS: [(u8, u8, u8); 9] = [
    (68, 1, 84),
    (71, 44, 122),
    (59, 81, 139),
    (44, 113, 142),
    (33, 144, 141),
    (39, 173, 129),
    (92, 200, 99),
    (170, 220, 50),
    (253, 231, 37),
];

/// Cells whose value is NaN or infinite: neutral grey, outside the colour scale.
const NON_FINITE_CELL: RGBColor = RGBColor(200, 200, 200);

/// One named curve of a line plot.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Shown in the legend.
    pub name: String,
    /// `(x, y)` points in drawing order; points with a NaN or infinite coordinate are skipped.
    pub points: Vec<(f64, f64)>,
}

/// A shaded interval around one series of a line plot, in that series' colour.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    /// Index of the series it belongs to.
    pub series: usize,
    /// `(x, low, high)` in drawing order; non-finite points are skipped.
    pub points: Vec<(f64, f64, f64)>,
}

/// A thin line in one series' colour behind it (e.g. one seed's curve behind the mean over
/// seeds), without a legend entry of its own.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// Index of the series it belongs to.
    pub series: usize,
    /// `(x, y)` points in drawing order; non-finite points are skipped.
    pub points: Vec<(f64, f64)>,
}

/// One kind of bar of a grouped bar chart (e.g. "self-play"), with a value per group.
#[derive(Debug, Clone, PartialEq)]
pub struct Bars {
    /// Shown in the legend.
    pub name: String,
    /// Per group: `(value, low, high)`; a NaN value draws no bar, a NaN bound no error bar.
    pub values: Vec<(f64, f64, f64)>,
}

/// Why a plot could not be written; every variant names the file.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum PlotError {
    /// The extension picks the format and was neither `.svg` nor `.png`.
    #[error("{path}: unsupported plot format (the file name must end in .svg or .png)")]
    UnsupportedFormat {
        /// The requested output file.
        path: PathBuf,
    },
    /// A line plot was asked for with no series at all.
    #[error("{path}: a line plot needs at least one series, got none")]
    NoSeries {
        /// The requested output file.
        path: PathBuf,
    },
    /// Every point of every series had a NaN or infinite coordinate.
    #[error("{path}: no series has a finite point to plot")]
    NoFinitePoints {
        /// The requested output file.
        path: PathBuf,
    },
    /// A heatmap's labels do not match its value grid.
    #[error("{path}: {what}: expected {expected}, got {found}")]
    Shape {
        /// The requested output file.
        path: PathBuf,
        /// Which dimension disagrees.
        what: &'static str,
        /// The size the value grid implies.
        expected: usize,
        /// The size given.
        found: usize,
    },
    /// A heatmap with no rows or no columns has nothing to show.
    #[error("{path}: the cross-play grid is empty ({rows} rows x {cols} columns)")]
    EmptyGrid {
        /// The requested output file.
        path: PathBuf,
        /// Rows of the value grid.
        rows: usize,
        /// Columns of the value grid.
        cols: usize,
    },
    /// The embedded font could not be loaded (a corrupt build).
    #[error("{path}: the embedded plot font could not be loaded")]
    Font {
        /// The requested output file.
        path: PathBuf,
    },
    /// The drawing library failed while rendering or encoding the picture.
    #[error("{path}: drawing failed: {message}")]
    Draw {
        /// The requested output file.
        path: PathBuf,
        /// The drawing library's description.
        message: String,
    },
    /// The finished file could not be written into place.
    #[error(transparent)]
    Write(#[from] crate::io::WriteError),
}

/// Output formats, chosen by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Svg,
    Png,
}

fn format_of(path: &Path) -> Result<Format, PlotError> {
    let extension = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    match extension.as_deref() {
        Some("svg") => Ok(Format::Svg),
        Some("png") => Ok(Format::Png),
        _ => Err(PlotError::UnsupportedFormat { path: path.to_path_buf() }),
    }
}

/// Registers the embedded font once per process; plotters needs it for both text layout (SVG
/// too) and rasterisation (PNG).
fn ensure_font(path: &Path) -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT_BYTES).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::Font { path: path.to_path_buf() })
    }
}

/// Draws a line plot of `series` (one coloured line each, named in a legend) to `path`, an
/// `.svg` or `.png` file. Points with a NaN or infinite coordinate are skipped.
///
/// # Errors
/// An unsupported extension, an empty `series`, no finite point at all, or a failure to
/// render or write the file; each names `path`.
pub fn line_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<(), PlotError> {
    line_plot_with_bands(path, title, x_label, y_label, series, &[])
}

/// [`line_plot`] with shaded intervals (e.g. 95% confidence over seeds) behind the lines;
/// the axes cover the bands too.
///
/// # Errors
/// As [`line_plot`].
pub fn line_plot_with_bands(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    bands: &[Band],
) -> Result<(), PlotError> {
    line_plot_with_traces(path, title, x_label, y_label, series, bands, &[])
}

/// [`line_plot_with_bands`] with thin [`Trace`]s behind the lines (e.g. each seed's curve
/// where too few seeds make an interval meaningless); the axes cover them too.
///
/// # Errors
/// As [`line_plot`].
pub fn line_plot_with_traces(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    bands: &[Band],
    traces: &[Trace],
) -> Result<(), PlotError> {
    let format = format_of(path)?;
    if series.is_empty() {
        return Err(PlotError::NoSeries { path: path.to_path_buf() });
    }
    let finite: Vec<Vec<(f64, f64)>> = series
        .iter()
        .map(|s| s.points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite()).collect())
        .collect();
    let finite_bands: Vec<Band> = bands
        .iter()
        .filter(|b| b.series < series.len())
        .map(|b| {
            let ok =
                |&(x, lo, hi): &(f64, f64, f64)| x.is_finite() && lo.is_finite() && hi.is_finite();
            Band { series: b.series, points: b.points.iter().copied().filter(ok).collect() }
        })
        .collect();
    let band_edges: Vec<(f64, f64)> = finite_bands
        .iter()
        .flat_map(|b| b.points.iter().flat_map(|&(x, lo, hi)| [(x, lo), (x, hi)]))
        .collect();
    let finite_traces: Vec<Trace> = traces
        .iter()
        .filter(|t| t.series < series.len())
        .map(|t| Trace {
            series: t.series,
            points: t
                .points
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect(),
        })
        .collect();
    let trace_points = finite_traces.iter().flat_map(|t| &t.points);
    let bounds = Bounds::of(finite.iter().flatten().chain(&band_edges).chain(trace_points))
        .ok_or_else(|| PlotError::NoFinitePoints { path: path.to_path_buf() })?;
    ensure_font(path)?;
    let plot = LinePlot {
        title,
        x_label,
        y_label,
        series,
        finite: &finite,
        bands: &finite_bands,
        traces: &finite_traces,
        bounds,
    };
    render(path, format, LINE_PLOT_SIZE, |root| plot.draw(root))
}

/// Draws grouped bars to `path` (`.svg` or `.png`): one cluster per group (labelled on the x
/// axis), one bar per kind in each (named in a legend), each with its error bar.
///
/// # Errors
/// An unsupported extension, no kinds, a kind whose values do not match the groups, no
/// finite value, or a failure to render or write the file; each names `path`.
pub fn bar_chart(
    path: &Path,
    title: &str,
    y_label: &str,
    groups: &[String],
    kinds: &[Bars],
) -> Result<(), PlotError> {
    let format = format_of(path)?;
    if kinds.is_empty() {
        return Err(PlotError::NoSeries { path: path.to_path_buf() });
    }
    if let Some(k) = kinds.iter().find(|k| k.values.len() != groups.len()) {
        return Err(PlotError::Shape {
            path: path.to_path_buf(),
            what: "values of a bar kind (one per group)",
            expected: groups.len(),
            found: k.values.len(),
        });
    }
    let ys: Vec<(f64, f64)> = kinds
        .iter()
        .flat_map(|k| k.values.iter().flat_map(|&(v, lo, hi)| [(0.0, v), (0.0, lo), (0.0, hi)]))
        .filter(|(_, y)| y.is_finite())
        .chain([(0.0, 0.0)])
        .collect();
    if !kinds.iter().any(|k| k.values.iter().any(|v| v.0.is_finite())) {
        return Err(PlotError::NoFinitePoints { path: path.to_path_buf() });
    }
    let (low, high) = Bounds::of(ys.iter()).map_or((0.0, 1.0), |b| b.y);
    // Room for the legend on the side away from the bars: above positive bars, below
    // negative ones.
    let positive = ys.iter().any(|(_, v)| *v > 0.0);
    let room = 0.3 * (high - low);
    let y = if positive { (low, high + room) } else { (low - room, high) };
    ensure_font(path)?;
    let chart = BarChart { title, y_label, groups, kinds, y, legend_low: !positive };
    render(path, format, LINE_PLOT_SIZE, |root| chart.draw(root))
}

/// Draws a cross-play grid to `path` (`.svg` or `.png`): cell `(i, j)` is `values[[i, j]]`,
/// the score of the agent `row_labels[i]` in seat 0 with `col_labels[j]` in seat 1, coloured
/// on a scale shown in a colour bar and annotated with its value to 2 decimals. Non-finite
/// values are drawn grey and left out of the scale.
///
/// # Errors
/// An unsupported extension, labels that do not match the grid's shape, an empty grid, or a
/// failure to render or write the file; each names `path`.
pub fn heatmap(
    path: &Path,
    title: &str,
    row_labels: &[String],
    col_labels: &[String],
    values: &Array2<f64>,
) -> Result<(), PlotError> {
    heatmap_with_axes(path, title, ["seat-0 agent", "seat-1 agent"], row_labels, col_labels, values)
}

/// [`heatmap`] with its axes titled `axes` (rows, columns): for a grid whose cells are not
/// one seating, as a study's mean over both seatings.
///
/// # Errors
/// As [`heatmap`].
pub fn heatmap_with_axes(
    path: &Path,
    title: &str,
    axes: [&str; 2],
    row_labels: &[String],
    col_labels: &[String],
    values: &Array2<f64>,
) -> Result<(), PlotError> {
    let format = format_of(path)?;
    let (rows, cols) = values.dim();
    let shape_error = |what, expected, found| PlotError::Shape {
        path: path.to_path_buf(),
        what,
        expected,
        found,
    };
    if row_labels.len() != rows {
        return Err(shape_error("row labels (seat-0 agents)", rows, row_labels.len()));
    }
    if col_labels.len() != cols {
        return Err(shape_error("column labels (seat-1 agents)", cols, col_labels.len()));
    }
    if rows == 0 || cols == 0 {
        return Err(PlotError::EmptyGrid { path: path.to_path_buf(), rows, cols });
    }
    ensure_font(path)?;
    let layout = HeatmapLayout::new(title, row_labels, col_labels, rows, cols)
        .map_err(|message| PlotError::Draw { path: path.to_path_buf(), message })?;
    let scale = ColourScale::of(values);
    let grid = Heatmap { title, axes, row_labels, col_labels, values, scale };
    render(path, format, layout.size, |root| grid.draw(root, &layout))
}

/// Renders with the backend `format` asks for into memory, encodes it, and writes the file
/// with [`crate::io::write_atomic`], the one atomic writer: a failure never leaves a
/// half-written plot, and nothing is written through a link. A PNG is encoded exactly as the
/// drawing library's file backend encodes it (the `image` crate's PNG encoder at its
/// defaults), so the bytes are the ones it would write.
fn render<F>(path: &Path, format: Format, size: (u32, u32), draw: F) -> Result<(), PlotError>
where
    F: FnOnce(&dyn AnyArea) -> Result<(), String>,
{
    let drawing_failed = |message| PlotError::Draw { path: path.to_path_buf(), message };
    let bytes = match format {
        Format::Svg => {
            let mut svg = String::new();
            {
                let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
                draw(&root).and_then(|()| root.present().map_err(|e| e.to_string()))
            }
            .map_err(drawing_failed)?;
            svg.into_bytes()
        }
        Format::Png => {
            let (width, height) = size;
            let mut pixels = vec![0u8; width as usize * height as usize * 3];
            {
                let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
                draw(&root).and_then(|()| root.present().map_err(|e| e.to_string()))
            }
            .map_err(drawing_failed)?;
            let mut png = io::Cursor::new(Vec::new());
            image::write_buffer_with_format(
                &mut png,
                &pixels,
                width,
                height,
                image::ColorType::Rgb8,
                image::ImageFormat::Png,
            )
            .map_err(|e| drawing_failed(e.to_string()))?;
            png.into_inner()
        }
    };
    Ok(crate::io::write_atomic(path, &bytes)?)
}

/// The operations both drawing areas offer, so one drawing routine serves SVG and PNG.
trait AnyArea {
    /// Fills the whole picture.
    fn fill_all(&self, colour: &RGBColor) -> Result<(), String>;
    /// Pixel size of the picture.
    fn size(&self) -> (u32, u32);
    /// Draws a rectangle between two pixel corners.
    fn rectangle(&self, corners: [(i32, i32); 2], style: ShapeStyle) -> Result<(), String>;
    /// Draws text anchored at a pixel.
    fn text(&self, text: &str, at: (i32, i32), style: &TextStyle) -> Result<(), String>;
    /// Pixel width and height of `text` in `style`.
    fn text_size(&self, text: &str, style: &TextStyle) -> Result<(u32, u32), String>;
    /// Draws the line plot's chart (axes, lines, legend) inside `margin`.
    fn line_chart(&self, plot: &LinePlot, margin: u32) -> Result<(), String>;
    /// Draws the bar chart (axes, bars, error bars, legend) inside `margin`.
    fn bar_chart(&self, chart: &BarChart, margin: u32) -> Result<(), String>;
}

impl<DB: DrawingBackend> AnyArea for DrawingArea<DB, Shift> {
    fn fill_all(&self, colour: &RGBColor) -> Result<(), String> {
        self.fill(colour).map_err(|e| e.to_string())
    }

    fn size(&self) -> (u32, u32) {
        self.dim_in_pixel()
    }

    fn rectangle(&self, corners: [(i32, i32); 2], style: ShapeStyle) -> Result<(), String> {
        self.draw(&Rectangle::new(corners, style)).map_err(|e| e.to_string())
    }

    fn text(&self, text: &str, at: (i32, i32), style: &TextStyle) -> Result<(), String> {
        self.draw_text(text, style, at).map_err(|e| e.to_string())
    }

    fn text_size(&self, text: &str, style: &TextStyle) -> Result<(u32, u32), String> {
        self.estimate_text_size(text, style).map_err(|e| e.to_string())
    }

    fn line_chart(&self, plot: &LinePlot, margin: u32) -> Result<(), String> {
        plot.chart(self, margin).map_err(|e| e.to_string())
    }

    fn bar_chart(&self, chart: &BarChart, margin: u32) -> Result<(), String> {
        chart.chart(self, margin).map_err(|e| e.to_string())
    }
}

fn font(size: f64) -> TextStyle<'static> {
    TextStyle::from((FONT_FAMILY, size).into_font()).color(&BLACK)
}

/// Smallest and largest finite coordinates, padded so a flat curve still gets a range.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Bounds {
    x: (f64, f64),
    y: (f64, f64),
}

impl Bounds {
    fn of<'a>(points: impl Iterator<Item = &'a (f64, f64)>) -> Option<Bounds> {
        let mut bounds: Option<Bounds> = None;
        for &(x, y) in points {
            bounds = Some(match bounds {
                None => Bounds { x: (x, x), y: (y, y) },
                Some(b) => {
                    Bounds { x: (b.x.0.min(x), b.x.1.max(x)), y: (b.y.0.min(y), b.y.1.max(y)) }
                }
            });
        }
        bounds.map(|b| Bounds { x: widen(b.x, 0.0), y: widen(b.y, 0.05) })
    }
}

/// Pads `(low, high)` by `fraction` of its span on each side, or by a unit-scaled amount when
/// the span is zero (a single point or a constant curve).
fn widen((low, high): (f64, f64), fraction: f64) -> (f64, f64) {
    let span = high - low;
    if span > 0.0 && span.is_finite() {
        (low - span * fraction, high + span * fraction)
    } else {
        let pad = (low.abs() * 0.05).max(0.5);
        (low - pad, high + pad)
    }
}

mod bars;
mod heatmap;
mod line;
#[cfg(test)]
mod tests;

use bars::*;
use heatmap::*;
use line::*;
