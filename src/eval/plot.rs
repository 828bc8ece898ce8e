//! Plots as files a person can open: training curves ([`line_plot`]) and cross-play grids
//! ([`heatmap`]), as SVG or PNG chosen by the file extension.
//!
//! Text in PNGs is rasterised from a font compiled into the binary (an ASCII, Latin-1 and Greek
//! subset of DejaVu Sans, see `DejaVuSans-LICENSE.txt` beside this file), so plotting works on a
//! machine with no fonts installed. Every file is written atomically: the picture goes to a
//! temporary file in the target's directory and is renamed into place only once it is complete,
//! so a failure never leaves a half-written plot behind.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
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
    /// Writing, or renaming the finished file into place, failed.
    #[error("{path}: {action}: {source}")]
    Io {
        /// The file the operation was on.
        path: PathBuf,
        /// What was being done.
        action: &'static str,
        /// The operating system's error.
        source: io::Error,
    },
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
    let format = format_of(path)?;
    if series.is_empty() {
        return Err(PlotError::NoSeries { path: path.to_path_buf() });
    }
    let finite: Vec<Vec<(f64, f64)>> = series
        .iter()
        .map(|s| s.points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite()).collect())
        .collect();
    let bounds = Bounds::of(finite.iter().flatten())
        .ok_or_else(|| PlotError::NoFinitePoints { path: path.to_path_buf() })?;
    ensure_font(path)?;
    let plot = LinePlot { title, x_label, y_label, series, finite: &finite, bounds };
    render(path, format, LINE_PLOT_SIZE, |root| plot.draw(root))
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
    let grid = Heatmap { title, row_labels, col_labels, values, scale: ColourScale::of(values) };
    render(path, format, layout.size, |root| grid.draw(root, &layout))
}

/// Renders with the backend `format` asks for into a temporary file beside `path`, then
/// renames it into place; any failure removes the temporary file.
fn render<F>(path: &Path, format: Format, size: (u32, u32), draw: F) -> Result<(), PlotError>
where
    F: FnOnce(&dyn AnyArea) -> Result<(), String>,
{
    let temporary = temporary_path(path, format);
    let written = match format {
        Format::Svg => {
            let mut svg = String::new();
            let drawn = {
                let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
                draw(&root).and_then(|()| root.present().map_err(|e| e.to_string()))
            };
            drawn.map_err(|message| PlotError::Draw { path: path.to_path_buf(), message }).and_then(
                |()| {
                    fs::write(&temporary, svg.as_bytes()).map_err(|source| PlotError::Io {
                        path: path.to_path_buf(),
                        action: "writing the plot",
                        source,
                    })
                },
            )
        }
        Format::Png => {
            let root = BitMapBackend::new(&temporary, size).into_drawing_area();
            let drawn = draw(&root).and_then(|()| root.present().map_err(|e| e.to_string()));
            // The backend saves again when dropped; drop it before the rename.
            drop(root);
            drawn.map_err(|message| PlotError::Draw { path: path.to_path_buf(), message })
        }
    };
    let io_error =
        |action| move |source| PlotError::Io { path: path.to_path_buf(), action, source };
    // Flush the contents to disk before the rename publishes them, so even a crash right
    // after leaves either the old file or the whole new one.
    let renamed = written
        .and_then(|()| {
            fs::File::open(&temporary)
                .and_then(|file| file.sync_all())
                .map_err(io_error("flushing the plot to disk"))
        })
        .and_then(|()| {
            fs::rename(&temporary, path).map_err(io_error("moving the finished plot into place"))
        });
    if renamed.is_err() {
        // Best effort: the temporary may never have been created.
        let _ = fs::remove_file(&temporary);
    }
    renamed
}

/// A hidden name in `path`'s directory (so the rename stays on one file system), unique per
/// process and call, ending in the format's extension because the PNG encoder picks the
/// encoding from it.
fn temporary_path(path: &Path, format: Format) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("plot");
    let extension = match format {
        Format::Svg => "svg",
        Format::Png => "png",
    };
    let unique = COUNTER.fetch_add(1, Ordering::Relaxed);
    let name = format!(".{stem}.{}.{unique}.tmp.{extension}", std::process::id());
    path.with_file_name(name)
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

/// Everything a line plot draws.
struct LinePlot<'a> {
    title: &'a str,
    x_label: &'a str,
    y_label: &'a str,
    series: &'a [Series],
    finite: &'a [Vec<(f64, f64)>],
    bounds: Bounds,
}

/// Series with at most this many finite points also get a dot per point, so a short or
/// single-point curve stays visible.
const MARKER_LIMIT: usize = 40;

/// A corner of the plotting area, where the legend may go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Corner {
    UpperLeft,
    UpperRight,
    LowerLeft,
    LowerRight,
}

impl Corner {
    /// In order of preference when several are equally empty.
    const ALL: [Corner; 4] =
        [Corner::UpperLeft, Corner::UpperRight, Corner::LowerRight, Corner::LowerLeft];

    fn position(self) -> SeriesLabelPosition {
        match self {
            Corner::UpperLeft => SeriesLabelPosition::UpperLeft,
            Corner::UpperRight => SeriesLabelPosition::UpperRight,
            Corner::LowerLeft => SeriesLabelPosition::LowerLeft,
            Corner::LowerRight => SeriesLabelPosition::LowerRight,
        }
    }

    /// Whether the point at fractions `(u, v)` of the axes' ranges (0 = left/bottom) lies in
    /// the part of the plot a legend in this corner would cover.
    fn covers(self, u: f64, v: f64) -> bool {
        const REACH_X: f64 = 0.4;
        const REACH_Y: f64 = 0.3;
        let left = u <= REACH_X;
        let right = u >= 1.0 - REACH_X;
        let top = v >= 1.0 - REACH_Y;
        let bottom = v <= REACH_Y;
        match self {
            Corner::UpperLeft => left && top,
            Corner::UpperRight => right && top,
            Corner::LowerLeft => left && bottom,
            Corner::LowerRight => right && bottom,
        }
    }
}

impl LinePlot<'_> {
    /// The corner whose legend would hide the fewest points, so rising curves (training
    /// returns) and falling ones (losses) both stay visible.
    fn legend_corner(&self) -> Corner {
        let (x, y) = (self.bounds.x, self.bounds.y);
        let hidden = |corner: Corner| {
            let points = self.finite.iter().flatten();
            points
                .filter(|(px, py)| {
                    corner.covers((px - x.0) / (x.1 - x.0), (py - y.0) / (y.1 - y.0))
                })
                .count()
        };
        // `min_by_key` keeps the first of equals, so ties go to the preferred corner.
        Corner::ALL.into_iter().min_by_key(|&corner| hidden(corner)).unwrap_or(Corner::UpperLeft)
    }

    fn draw(&self, root: &dyn AnyArea) -> Result<(), String> {
        root.fill_all(&WHITE)?;
        root.line_chart(self, 20)
    }

    fn chart<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        margin: u32,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, font(26.0))
            .margin(margin)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(
                self.bounds.x.0..self.bounds.x.1,
                self.bounds.y.0..self.bounds.y.1,
            )?;
        chart
            .configure_mesh()
            .x_desc(self.x_label)
            .y_desc(self.y_label)
            .axis_desc_style(font(18.0))
            .label_style(font(15.0))
            .x_label_formatter(&|v| tick_label(*v))
            .y_label_formatter(&|v| tick_label(*v))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(210, 210, 210))
            .draw()?;
        for (index, (series, points)) in self.series.iter().zip(self.finite).enumerate() {
            let colour = PALETTE[index % PALETTE.len()];
            let line = ShapeStyle::from(&colour).stroke_width(2);
            chart
                .draw_series(LineSeries::new(points.iter().copied(), line))?
                .label(series.name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3))
                });
            if points.len() <= MARKER_LIMIT {
                chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled())))?;
            }
        }
        chart
            .configure_series_labels()
            .position(self.legend_corner().position())
            .label_font(font(15.0))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .draw()
    }
}

/// An axis tick: large magnitudes with an SI suffix (training steps read as `2.5M`, not
/// `2500000.0`), tiny ones in scientific notation, the rest with at most 3 decimals and no
/// trailing zeros.
fn tick_label(value: f64) -> String {
    let magnitude = value.abs();
    let trimmed = |text: String| {
        if text.contains('.') {
            text.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            text
        }
    };
    let suffixed = [(1.0e9, "G"), (1.0e6, "M"), (1.0e3, "k")]
        .into_iter()
        .find(|&(scale, _)| magnitude >= 10.0 * scale || (scale > 1.0e3 && magnitude >= scale));
    let text = match suffixed {
        Some((scale, suffix)) => format!("{}{suffix}", trimmed(format!("{:.2}", value / scale))),
        None if magnitude != 0.0 && magnitude < 1.0e-3 => format!("{value:.1e}"),
        None => trimmed(format!("{value:.3}")),
    };
    // `-0.0` rounds to "-0"; a tick at zero reads as plain 0.
    if text == "-0" {
        "0".to_string()
    } else {
        text
    }
}

/// Maps finite values to viridis colours over their range.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ColourScale {
    low: f64,
    high: f64,
}

impl ColourScale {
    fn of(values: &Array2<f64>) -> ColourScale {
        let finite = values.iter().copied().filter(|v| v.is_finite());
        let range = finite.fold(None, |range: Option<(f64, f64)>, v| {
            Some(range.map_or((v, v), |(low, high)| (low.min(v), high.max(v))))
        });
        match range {
            Some((low, high)) if high > low => ColourScale { low, high },
            Some((value, _)) => ColourScale { low: value - 0.5, high: value + 0.5 },
            None => ColourScale { low: 0.0, high: 1.0 },
        }
    }

    /// Position of `value` on the scale, clamped to `[0, 1]`.
    fn fraction(&self, value: f64) -> f64 {
        ((value - self.low) / (self.high - self.low)).clamp(0.0, 1.0)
    }

    fn colour(&self, value: f64) -> RGBColor {
        if value.is_finite() {
            viridis(self.fraction(value))
        } else {
            NON_FINITE_CELL
        }
    }
}

/// The viridis colour at `t` in `[0, 1]`.
fn viridis(t: f64) -> RGBColor {
    let scaled = t.clamp(0.0, 1.0) * (VIRIDIS.len() - 1) as f64;
    let index = (scaled.floor() as usize).min(VIRIDIS.len() - 2);
    let weight = scaled - index as f64;
    let (a, b) = (VIRIDIS[index], VIRIDIS[index + 1]);
    let mix = |p: u8, q: u8| (f64::from(p) + (f64::from(q) - f64::from(p)) * weight).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Black on light cells, white on dark ones (by relative luminance), so annotations stay
/// legible across the whole scale.
fn annotation_colour(cell: RGBColor) -> &'static RGBColor {
    let luminance =
        0.2126 * f64::from(cell.0) + 0.7152 * f64::from(cell.1) + 0.0722 * f64::from(cell.2);
    if luminance > 140.0 {
        &BLACK
    } else {
        &WHITE
    }
}

/// Pixel geometry of a heatmap, decided before drawing from the labels' lengths.
#[derive(Debug, Clone, PartialEq)]
struct HeatmapLayout {
    size: (u32, u32),
    cell: i32,
    /// Top-left pixel of the grid.
    origin: (i32, i32),
    /// Column labels are drawn vertically when they would not fit under their cell.
    vertical_column_labels: bool,
    column_label_height: i32,
}

/// Font sizes of the heatmap's text.
const LABEL_SIZE: f64 = 15.0;
const TITLE_SIZE: f64 = 24.0;
const TITLE_HEIGHT: i32 = 60;
const AXIS_TITLE_SPACE: i32 = 34;
const COLOUR_BAR_SPACE: i32 = 130;
/// Most colour steps the colour bar is drawn in.
const COLOUR_BAR_STRIPS: i32 = 128;

/// Pixel width of `text` in the embedded font at `size`, measured on a scratch SVG surface
/// (the layout is the font's, whichever backend draws later).
fn text_width(text: &str, size: f64) -> Result<i32, String> {
    let mut scratch = String::new();
    let area = SVGBackend::with_string(&mut scratch, (1, 1)).into_drawing_area();
    let (width, _) = area.estimate_text_size(text, &font(size)).map_err(|e| e.to_string())?;
    Ok(i32::try_from(width).unwrap_or(i32::MAX))
}

impl HeatmapLayout {
    fn new(
        title: &str,
        row_labels: &[String],
        col_labels: &[String],
        rows: usize,
        cols: usize,
    ) -> Result<Self, String> {
        let widest = |labels: &[String]| {
            labels.iter().try_fold(0, |widest, label| {
                Ok::<i32, String>(text_width(label, LABEL_SIZE)?.max(widest))
            })
        };
        let row_label_width = widest(row_labels)? + 16;
        let col_label_width = widest(col_labels)?;
        let cells = rows.max(cols) as i32;
        let cell = (800 / cells).clamp(44, 96);
        let vertical_column_labels = col_label_width > cell - 6;
        let column_label_height = if vertical_column_labels { col_label_width + 16 } else { 28 };
        let origin = (20 + AXIS_TITLE_SPACE + row_label_width, TITLE_HEIGHT);
        let width = (origin.0 + cell * cols as i32 + COLOUR_BAR_SPACE)
            .max(text_width(title, TITLE_SIZE)? + 40)
            .max(480);
        let height = origin.1 + cell * rows as i32 + column_label_height + AXIS_TITLE_SPACE + 20;
        Ok(HeatmapLayout {
            size: (width as u32, height.max(360) as u32),
            cell,
            origin,
            vertical_column_labels,
            column_label_height,
        })
    }
}

/// Everything a heatmap draws.
struct Heatmap<'a> {
    title: &'a str,
    row_labels: &'a [String],
    col_labels: &'a [String],
    values: &'a Array2<f64>,
    scale: ColourScale,
}

impl Heatmap<'_> {
    fn draw(&self, root: &dyn AnyArea, layout: &HeatmapLayout) -> Result<(), String> {
        root.fill_all(&WHITE)?;
        let (width, _) = root.size();
        let centred = Pos::new(HPos::Center, VPos::Center);
        root.text(
            self.title,
            (width as i32 / 2, TITLE_HEIGHT / 2),
            &font(TITLE_SIZE).pos(centred),
        )?;
        self.draw_cells(root, layout)?;
        self.draw_labels(root, layout)?;
        self.draw_colour_bar(root, layout)
    }

    fn draw_cells(&self, root: &dyn AnyArea, layout: &HeatmapLayout) -> Result<(), String> {
        let cell = layout.cell;
        let value_size = (f64::from(cell) * 0.22).clamp(11.0, 18.0);
        let centred = Pos::new(HPos::Center, VPos::Center);
        for ((row, col), &value) in self.values.indexed_iter() {
            let left = layout.origin.0 + col as i32 * cell;
            let top = layout.origin.1 + row as i32 * cell;
            let colour = self.scale.colour(value);
            root.rectangle([(left, top), (left + cell, top + cell)], colour.filled())?;
            root.rectangle([(left, top), (left + cell, top + cell)], WHITE.stroke_width(1))?;
            let text = if value.is_finite() { format!("{value:.2}") } else { format!("{value}") };
            let style = font(value_size).color(annotation_colour(colour)).pos(centred);
            root.text(&text, (left + cell / 2, top + cell / 2), &style)?;
        }
        Ok(())
    }

    fn draw_labels(&self, root: &dyn AnyArea, layout: &HeatmapLayout) -> Result<(), String> {
        let cell = layout.cell;
        let (rows, cols) = self.values.dim();
        let (grid_left, grid_top) = layout.origin;
        let grid_bottom = grid_top + cell * rows as i32;
        let grid_width = cell * cols as i32;
        let label = font(LABEL_SIZE);
        for (row, name) in self.row_labels.iter().enumerate() {
            let at = (grid_left - 8, grid_top + row as i32 * cell + cell / 2);
            root.text(name, at, &label.pos(Pos::new(HPos::Right, VPos::Center)))?;
        }
        for (col, name) in self.col_labels.iter().enumerate() {
            let x = grid_left + col as i32 * cell + cell / 2;
            if layout.vertical_column_labels {
                // Rotated a quarter turn anticlockwise, read bottom to top, ending at the grid.
                let (text_width, _) = root.text_size(name, &label)?;
                let style = label
                    .transform(FontTransform::Rotate270)
                    .pos(Pos::new(HPos::Left, VPos::Center));
                root.text(name, (x, grid_bottom + 8 + text_width as i32), &style)?;
            } else {
                let style = label.pos(Pos::new(HPos::Center, VPos::Top));
                root.text(name, (x, grid_bottom + 8), &style)?;
            }
        }
        let axis = font(17.0);
        let x_title_at =
            (grid_left + grid_width / 2, grid_bottom + layout.column_label_height + 14);
        root.text("seat-1 agent", x_title_at, &axis.pos(Pos::new(HPos::Center, VPos::Center)))?;
        let y_title = "seat-0 agent";
        let (title_width, _) = root.text_size(y_title, &axis)?;
        let y_title_at = (20 + 8, grid_top + cell * rows as i32 / 2 + title_width as i32 / 2);
        let rotated = axis.transform(FontTransform::Rotate270).pos(Pos::new(HPos::Left, VPos::Top));
        root.text(y_title, y_title_at, &rotated)
    }

    fn draw_colour_bar(&self, root: &dyn AnyArea, layout: &HeatmapLayout) -> Result<(), String> {
        let (rows, cols) = self.values.dim();
        let left = layout.origin.0 + layout.cell * cols as i32 + 30;
        let top = layout.origin.1;
        let height = layout.cell * rows as i32;
        let bar_width = 22;
        // Uniform strips, highest value on top; 128 are smooth to the eye and keep the SVG
        // small (one rectangle each).
        let strips = height.min(COLOUR_BAR_STRIPS);
        for strip in 0..strips {
            let t = 1.0 - f64::from(strip) / f64::from((strips - 1).max(1));
            let (from, to) = (top + height * strip / strips, top + height * (strip + 1) / strips);
            root.rectangle([(left, from), (left + bar_width, to)], viridis(t).filled())?;
        }
        root.rectangle([(left, top), (left + bar_width, top + height)], BLACK.stroke_width(1))?;
        const TICKS: i32 = 5;
        let label = font(15.0).pos(Pos::new(HPos::Left, VPos::Center));
        for tick in 0..TICKS {
            let t = f64::from(tick) / f64::from(TICKS - 1);
            let value = self.scale.low + (self.scale.high - self.scale.low) * t;
            let y = top + height - 1 - (t * f64::from(height - 1)).round() as i32;
            root.rectangle([(left + bar_width, y), (left + bar_width + 5, y + 1)], BLACK.filled())?;
            root.text(&format!("{value:.2}"), (left + bar_width + 8, y), &label)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;
    use std::io::Read;

    fn curves() -> Vec<Series> {
        vec![
            Series {
                name: "self-play".into(),
                points: (0..50).map(|i| (f64::from(i), (f64::from(i) / 8.0).sin())).collect(),
            },
            Series {
                name: "RPG adversary".into(),
                points: vec![(0.0, -0.5), (10.0, f64::NAN), (20.0, 0.25), (f64::INFINITY, 1.0)],
            },
        ]
    }

    /// The text content of every `<text>` element, trimmed.
    fn svg_texts(svg: &str) -> Vec<String> {
        svg.split("<text")
            .skip(1)
            .filter_map(|element| {
                let body = &element[element.find('>')? + 1..];
                Some(body[..body.find("</text>")?].trim().to_string())
            })
            .collect()
    }

    fn agents(prefix: &str, n: usize) -> Vec<String> {
        (0..n).map(|i| format!("{prefix}{i}")).collect()
    }

    fn grid() -> Array2<f64> {
        array![[1.0, 0.25, -0.5], [0.126, 0.874, 0.3333], [f64::NAN, 0.0, 1.5]]
    }

    /// A decoded 8-bit RGB picture.
    struct Picture {
        width: usize,
        height: usize,
        rgb: Vec<u8>,
    }

    impl Picture {
        fn pixel(&self, x: usize, y: usize) -> RGBColor {
            let at = (y * self.width + x) * 3;
            RGBColor(self.rgb[at], self.rgb[at + 1], self.rgb[at + 2])
        }

        fn distinct_colours(&self) -> usize {
            let mut colours: Vec<&[u8]> = self.rgb.chunks(3).collect();
            colours.sort_unstable();
            colours.dedup();
            colours.len()
        }
    }

    /// Decodes a PNG here, independently of the encoder's crate: checks the signature and
    /// IHDR, inflates the IDAT chunks and undoes the per-row filters (PNG spec, section 9).
    fn decode_png(bytes: &[u8]) -> Picture {
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
        assert_eq!(&bytes[12..16], b"IHDR");
        let be = |at: usize| {
            u32::from_be_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
        };
        let (width, height) = (be(16) as usize, be(20) as usize);
        assert_eq!((bytes[24], bytes[25], bytes[28]), (8, 2, 0), "8-bit RGB, not interlaced");
        let mut compressed = Vec::new();
        let mut at = 8;
        while at + 8 <= bytes.len() {
            let length = be(at) as usize;
            if &bytes[at + 4..at + 8] == b"IDAT" {
                compressed.extend_from_slice(&bytes[at + 8..at + 8 + length]);
            }
            at += 12 + length;
        }
        let mut raw = Vec::new();
        flate2::read::ZlibDecoder::new(compressed.as_slice()).read_to_end(&mut raw).unwrap();
        let stride = width * 3;
        assert_eq!(raw.len(), height * (1 + stride), "scanline bytes");
        let mut rgb = vec![0u8; height * stride];
        for y in 0..height {
            let filter = raw[y * (1 + stride)];
            let line = &raw[y * (1 + stride) + 1..(y + 1) * (1 + stride)];
            for i in 0..stride {
                let left = if i >= 3 { i32::from(rgb[y * stride + i - 3]) } else { 0 };
                let up = if y > 0 { i32::from(rgb[(y - 1) * stride + i]) } else { 0 };
                let up_left =
                    if y > 0 && i >= 3 { i32::from(rgb[(y - 1) * stride + i - 3]) } else { 0 };
                let predictor = match filter {
                    0 => 0,
                    1 => left,
                    2 => up,
                    3 => (left + up) / 2,
                    4 => {
                        let estimate = left + up - up_left;
                        let (a, b, c) = (
                            (estimate - left).abs(),
                            (estimate - up).abs(),
                            (estimate - up_left).abs(),
                        );
                        if a <= b && a <= c {
                            left
                        } else if b <= c {
                            up
                        } else {
                            up_left
                        }
                    }
                    other => panic!("unknown PNG filter {other}"),
                };
                rgb[y * stride + i] = (i32::from(line[i]) + predictor) as u8;
            }
        }
        Picture { width, height, rgb }
    }

    #[test]
    fn line_plot_svg_has_title_series_names_and_axis_labels() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curves.svg");
        line_plot(&path, "Training return", "environment steps", "mean return", &curves()).unwrap();
        let svg = fs::read_to_string(&path).unwrap();
        let texts = svg_texts(&svg);
        for text in
            ["Training return", "environment steps", "mean return", "self-play", "RPG adversary"]
        {
            assert!(texts.iter().any(|t| t == text), "SVG lacks {text:?} in {texts:?}");
        }
        assert!(
            !svg.contains("NaN") && !svg.contains("inf"),
            "non-finite points leaked into the SVG"
        );
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1, "temporary file left behind");
    }

    #[test]
    fn line_plot_png_decodes_and_is_not_blank() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curves.png");
        line_plot(&path, "Training return", "steps", "return", &curves()).unwrap();
        let picture = decode_png(&fs::read(&path).unwrap());
        assert_eq!((picture.width as u32, picture.height as u32), LINE_PLOT_SIZE);
        assert_eq!(picture.pixel(0, 0), WHITE, "background");
        assert!(picture.distinct_colours() > 20, "the picture looks blank");
        // The series colours were drawn (the legend and lines use them unblended somewhere).
        for colour in &PALETTE[..2] {
            assert!(
                picture.rgb.chunks(3).any(|p| p == [colour.0, colour.1, colour.2]),
                "{colour:?}"
            );
        }
    }

    #[test]
    fn heatmap_svg_has_title_labels_and_two_decimal_values() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("crossplay.svg");
        heatmap(&path, "Cross-play", &agents("rpg-", 3), &agents("sp-", 3), &grid()).unwrap();
        let texts = svg_texts(&fs::read_to_string(&path).unwrap());
        for text in ["Cross-play", "rpg-0", "rpg-2", "sp-1", "seat-0 agent", "seat-1 agent"] {
            assert!(texts.iter().any(|t| t == text), "SVG lacks {text:?} in {texts:?}");
        }
        // The title comes first, then one annotation per cell, row by row.
        let cells = ["1.00", "0.25", "-0.50", "0.13", "0.87", "0.33", "NaN", "0.00", "1.50"];
        assert_eq!(texts[1..10], cells, "cell annotations in {texts:?}");
        // The colour bar is labelled with the value range's ends.
        assert!(
            texts[10..].iter().any(|t| t == "-0.50") && texts.last().is_some_and(|t| t == "1.50")
        );
    }

    #[test]
    fn heatmap_png_decodes_at_the_layout_size_and_is_not_blank() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("crossplay.png");
        let (rows, cols) = (agents("seat0-agent-", 3), agents("a", 3));
        heatmap(&path, "Cross-play", &rows, &cols, &grid()).unwrap();
        let picture = decode_png(&fs::read(&path).unwrap());
        let layout = HeatmapLayout::new("Cross-play", &rows, &cols, 3, 3).unwrap();
        assert_eq!((picture.width as u32, picture.height as u32), layout.size);
        assert!(picture.distinct_colours() > 20, "the picture looks blank");
        // Each cell, sampled near its corner (clear of the annotation), has its value's colour.
        let values = grid();
        let scale = ColourScale::of(&values);
        for ((row, col), &value) in values.indexed_iter() {
            let x = layout.origin.0 + col as i32 * layout.cell + 4;
            let y = layout.origin.1 + row as i32 * layout.cell + 4;
            let expected = scale.colour(value);
            assert_eq!(picture.pixel(x as usize, y as usize), expected, "cell ({row}, {col})");
        }
    }

    #[test]
    fn unsupported_extensions_are_rejected_naming_the_path() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["plot.jpg", "plot", "plot.svg.txt"] {
            let path = dir.path().join(name);
            let error = line_plot(&path, "t", "x", "y", &curves()).unwrap_err();
            assert!(matches!(error, PlotError::UnsupportedFormat { .. }), "{error}");
            assert!(error.to_string().contains(name), "{error}");
            let error = heatmap(&path, "t", &agents("r", 3), &agents("c", 3), &grid()).unwrap_err();
            assert!(matches!(error, PlotError::UnsupportedFormat { .. }), "{error}");
        }
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn upper_case_extensions_are_accepted() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curves.SVG");
        line_plot(&path, "t", "x", "y", &curves()).unwrap();
        assert!(path.exists());
    }

    #[test]
    fn empty_or_wholly_non_finite_series_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curves.svg");
        let error = line_plot(&path, "t", "x", "y", &[]).unwrap_err();
        assert!(matches!(error, PlotError::NoSeries { .. }), "{error}");
        assert!(error.to_string().contains("curves.svg"), "{error}");
        let hollow = [Series {
            name: "nan".into(),
            points: vec![(f64::NAN, 1.0), (0.0, f64::NEG_INFINITY)],
        }];
        let error = line_plot(&path, "t", "x", "y", &hollow).unwrap_err();
        assert!(matches!(error, PlotError::NoFinitePoints { .. }), "{error}");
        assert!(!path.exists());
    }

    #[test]
    fn single_point_and_constant_series_still_plot() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("flat.png");
        let flat = [
            Series { name: "one point".into(), points: vec![(3.0, 2.0)] },
            Series { name: "constant".into(), points: vec![(3.0, 2.0), (3.0, 2.0)] },
        ];
        line_plot(&path, "flat", "x", "y", &flat).unwrap();
        assert!(decode_png(&fs::read(&path).unwrap()).distinct_colours() > 20);
    }

    #[test]
    fn heatmap_label_and_shape_mismatches_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("grid.svg");
        let error = heatmap(&path, "t", &agents("r", 2), &agents("c", 3), &grid()).unwrap_err();
        assert!(matches!(error, PlotError::Shape { expected: 3, found: 2, .. }), "{error}");
        assert!(error.to_string().contains("row labels") && error.to_string().contains("grid.svg"));
        let error = heatmap(&path, "t", &agents("r", 3), &agents("c", 4), &grid()).unwrap_err();
        assert!(matches!(error, PlotError::Shape { expected: 3, found: 4, .. }), "{error}");
        assert!(error.to_string().contains("column labels"));
        let empty = Array2::<f64>::zeros((0, 2));
        let error = heatmap(&path, "t", &[], &agents("c", 2), &empty).unwrap_err();
        assert!(matches!(error, PlotError::EmptyGrid { rows: 0, cols: 2, .. }), "{error}");
        assert!(!path.exists());
    }

    #[test]
    fn a_failed_write_leaves_no_file_behind() {
        let dir = tempfile::tempdir().unwrap();
        // The target is a non-empty directory, so the final rename must fail after the
        // picture has been fully rendered into the temporary file.
        for name in ["blocked.svg", "blocked.png"] {
            let target = dir.path().join(name);
            fs::create_dir(&target).unwrap();
            fs::write(target.join("keep"), b"x").unwrap();
            let error = line_plot(&target, "t", "x", "y", &curves()).unwrap_err();
            assert!(matches!(error, PlotError::Io { .. }), "{error}");
            assert!(error.to_string().contains(name), "{error}");
            let error =
                heatmap(&target, "t", &agents("r", 3), &agents("c", 3), &grid()).unwrap_err();
            assert!(matches!(error, PlotError::Io { .. }), "{error}");
        }
        let mut left: Vec<String> = fs::read_dir(dir.path())
            .unwrap()
            .map(|entry| entry.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, ["blocked.png", "blocked.svg"], "a temporary file was left behind");
        // A missing directory fails before anything is created.
        for name in ["plot.png", "plot.svg"] {
            let missing = dir.path().join("no-such-dir").join(name);
            let error = line_plot(&missing, "t", "x", "y", &curves()).unwrap_err();
            assert!(error.to_string().contains(&missing.display().to_string()), "{error}");
        }
    }

    #[test]
    fn an_existing_plot_is_replaced_whole() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("grid.svg");
        fs::write(&path, "old contents").unwrap();
        heatmap(&path, "Fresh", &agents("r", 3), &agents("c", 3), &grid()).unwrap();
        let svg = fs::read_to_string(&path).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("Fresh"), "{}", &svg[..40.min(svg.len())]);
    }

    #[test]
    fn colour_scale_maps_range_ends_to_viridis_ends() {
        let scale = ColourScale::of(&grid());
        assert_eq!(scale, ColourScale { low: -0.5, high: 1.5 });
        assert_eq!(scale.colour(-0.5), RGBColor(68, 1, 84));
        assert_eq!(scale.colour(1.5), RGBColor(253, 231, 37));
        assert_eq!(scale.colour(f64::NAN), NON_FINITE_CELL);
        // Halfway is the middle anchor exactly (8 intervals, the 4th anchor).
        assert_eq!(scale.colour(0.5), RGBColor(33, 144, 141));
        // Halfway between the first two anchors, rounded.
        assert_eq!(viridis(0.0625), RGBColor(70, 23, 103));
        let flat = ColourScale::of(&array![[2.0, 2.0]]);
        assert_eq!(flat, ColourScale { low: 1.5, high: 2.5 });
        assert_eq!(annotation_colour(RGBColor(68, 1, 84)), &WHITE);
        assert_eq!(annotation_colour(RGBColor(253, 231, 37)), &BLACK);
    }

    #[test]
    fn markup_and_non_ascii_text_are_safe() {
        let dir = tempfile::tempdir().unwrap();
        // Greek is in the embedded subset; the CJK character is not and draws as a box.
        let title = "return <α & β> für 中";
        let labels = vec!["σ-agent".to_string(), "ü".to_string()];
        let values = array![[0.5, 1.0], [f64::INFINITY, -2.0]];
        for name in ["odd.svg", "odd.png"] {
            let path = dir.path().join(name);
            heatmap(&path, title, &labels, &labels, &values).unwrap();
            line_plot(
                &path,
                title,
                "α",
                "β",
                &[Series { name: title.into(), points: vec![(0.0, 1.0)] }],
            )
            .unwrap();
        }
        let svg = fs::read_to_string(dir.path().join("odd.svg")).unwrap();
        assert!(svg.contains("return &lt;α &amp; β&gt; für 中"), "title not escaped");
    }

    #[test]
    fn the_legend_goes_where_the_curves_are_not() {
        let plot_of = |points: Vec<(f64, f64)>| {
            let finite = vec![points.clone()];
            let bounds = Bounds::of(points.iter()).unwrap();
            LinePlot { title: "", x_label: "", y_label: "", series: &[], finite: &finite, bounds }
                .legend_corner()
        };
        let rising: Vec<(f64, f64)> = (0..100).map(|i| (f64::from(i), f64::from(i))).collect();
        let falling: Vec<(f64, f64)> = (0..100).map(|i| (f64::from(i), -f64::from(i))).collect();
        // High, a dip on the right, high again: only the lower left is clear.
        let high_then_low: Vec<(f64, f64)> = (0..100)
            .map(|i| (f64::from(i), if (50..80).contains(&i) { 0.0 } else { 1.0 }))
            .collect();
        assert_eq!(plot_of(rising), Corner::UpperLeft);
        assert_eq!(plot_of(falling), Corner::UpperRight);
        assert_eq!(plot_of(high_then_low), Corner::LowerLeft);
    }

    #[test]
    fn tick_labels_are_short() {
        let cases = [
            (0.0, "0"),
            (-0.0, "0"),
            (0.45, "0.45"),
            (0.05, "0.05"),
            (12.5, "12.5"),
            (2500.0, "2500"),
            (25_000.0, "25k"),
            (1.0e6, "1M"),
            (2.5e6, "2.5M"),
            (-3.25e9, "-3.25G"),
            (0.0002, "2.0e-4"),
        ];
        for (value, expected) in cases {
            assert_eq!(tick_label(value), expected, "tick at {value}");
        }
    }

    #[test]
    fn bounds_cover_the_finite_points_with_padding() {
        let points = [(0.0, 1.0), (10.0, 3.0)];
        let bounds = Bounds::of(points.iter()).unwrap();
        assert_eq!(bounds.x, (0.0, 10.0));
        assert!((bounds.y.0 - 0.9).abs() < 1e-12 && (bounds.y.1 - 3.1).abs() < 1e-12);
        let single = Bounds::of([(4.0, -20.0)].iter()).unwrap();
        assert_eq!(single, Bounds { x: (3.5, 4.5), y: (-21.0, -19.0) });
        assert_eq!(Bounds::of([].iter()), None);
    }
}
