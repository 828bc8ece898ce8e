//! The cross-play heatmap: one cell per (row, column) agent pair, annotated, with a colour bar.

use super::*;

/// Maps finite values to viridis colours over their range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct ColourScale {
    pub(super) low: f64,
    pub(super) high: f64,
}

impl ColourScale {
    pub(super) fn of(values: &Array2<f64>) -> ColourScale {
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
    pub(super) fn fraction(&self, value: f64) -> f64 {
        ((value - self.low) / (self.high - self.low)).clamp(0.0, 1.0)
    }

    pub(super) fn colour(&self, value: f64) -> RGBColor {
        if value.is_finite() {
            viridis(self.fraction(value))
        } else {
            NON_FINITE_CELL
        }
    }
}

/// The viridis colour at `t` in `[0, 1]`.
pub(super) fn viridis(t: f64) -> RGBColor {
    let scaled = t.clamp(0.0, 1.0) * (VIRIDIS.len() - 1) as f64;
    let index = (scaled.floor() as usize).min(VIRIDIS.len() - 2);
    let weight = scaled - index as f64;
    let (a, b) = (VIRIDIS[index], VIRIDIS[index + 1]);
    let mix = |p: u8, q: u8| (f64::from(p) + (f64::from(q) - f64::from(p)) * weight).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Black on light cells, white on dark ones (by relative luminance), so annotations stay
/// legible across the whole scale.
pub(super) fn annotation_colour(cell: RGBColor) -> &'static RGBColor {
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
pub(super) struct HeatmapLayout {
    pub(super) size: (u32, u32),
    pub(super) cell: i32,
    /// Top-left pixel of the grid.
    pub(super) origin: (i32, i32),
    /// Column labels are drawn vertically when they would not fit under their cell.
    pub(super) vertical_column_labels: bool,
    pub(super) column_label_height: i32,
}

/// Font sizes of the heatmap's text.
pub(super) const LABEL_SIZE: f64 = 15.0;
pub(super) const TITLE_SIZE: f64 = 24.0;
pub(super) const TITLE_HEIGHT: i32 = 60;
pub(super) const AXIS_TITLE_SPACE: i32 = 34;
pub(super) const COLOUR_BAR_SPACE: i32 = 130;
/// Most colour steps the colour bar is drawn in.
pub(super) const COLOUR_BAR_STRIPS: i32 = 128;

/// Pixel width of `text` in the embedded font at `size`, measured on a scratch SVG surface
/// (the layout is the font's, whichever backend draws later).
pub(super) fn text_width(text: &str, size: f64) -> Result<i32, String> {
    let mut scratch = String::new();
    let area = SVGBackend::with_string(&mut scratch, (1, 1)).into_drawing_area();
    let (width, _) = area.estimate_text_size(text, &font(size)).map_err(|e| e.to_string())?;
    Ok(i32::try_from(width).unwrap_or(i32::MAX))
}

impl HeatmapLayout {
    pub(super) fn new(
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
pub(super) struct Heatmap<'a> {
    pub(super) title: &'a str,
    /// The axes' titles: rows, columns.
    pub(super) axes: [&'a str; 2],
    pub(super) row_labels: &'a [String],
    pub(super) col_labels: &'a [String],
    pub(super) values: &'a Array2<f64>,
    pub(super) scale: ColourScale,
}

impl Heatmap<'_> {
    pub(super) fn draw(&self, root: &dyn AnyArea, layout: &HeatmapLayout) -> Result<(), String> {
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

    pub(super) fn draw_cells(
        &self,
        root: &dyn AnyArea,
        layout: &HeatmapLayout,
    ) -> Result<(), String> {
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

    pub(super) fn draw_labels(
        &self,
        root: &dyn AnyArea,
        layout: &HeatmapLayout,
    ) -> Result<(), String> {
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
        root.text(self.axes[1], x_title_at, &axis.pos(Pos::new(HPos::Center, VPos::Center)))?;
        let y_title = self.axes[0];
        let (title_width, _) = root.text_size(y_title, &axis)?;
        let y_title_at = (20 + 8, grid_top + cell * rows as i32 / 2 + title_width as i32 / 2);
        let rotated = axis.transform(FontTransform::Rotate270).pos(Pos::new(HPos::Left, VPos::Top));
        root.text(y_title, y_title_at, &rotated)
    }

    pub(super) fn draw_colour_bar(
        &self,
        root: &dyn AnyArea,
        layout: &HeatmapLayout,
    ) -> Result<(), String> {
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
