//! The line plot of training curves: axes, series, markers and the legend in the emptiest corner.

use super::*;

/// Everything a line plot draws.
pub(super) struct LinePlot<'a> {
    pub(super) title: &'a str,
    pub(super) x_label: &'a str,
    pub(super) y_label: &'a str,
    pub(super) series: &'a [Series],
    pub(super) finite: &'a [Vec<(f64, f64)>],
    /// The bands, with their finite points only.
    pub(super) bands: &'a [Band],
    /// The traces, with their finite points only.
    pub(super) traces: &'a [Trace],
    pub(super) bounds: Bounds,
}

/// Opacity of a band's fill: light enough that overlapping bands and the lines stay readable.
const BAND_OPACITY: f64 = 0.18;

/// Opacity of a trace: a thin line lighter than its series' own.
const TRACE_OPACITY: f64 = 0.55;

/// Series with at most this many finite points also get a dot per point, so a short or
/// single-point curve stays visible.
pub(super) const MARKER_LIMIT: usize = 40;

/// A corner of the plotting area, where the legend may go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Corner {
    UpperLeft,
    UpperRight,
    LowerLeft,
    LowerRight,
}

impl Corner {
    /// In order of preference when several are equally empty.
    const ALL: [Corner; 4] =
        [Corner::UpperLeft, Corner::UpperRight, Corner::LowerRight, Corner::LowerLeft];

    pub(super) fn position(self) -> SeriesLabelPosition {
        match self {
            Corner::UpperLeft => SeriesLabelPosition::UpperLeft,
            Corner::UpperRight => SeriesLabelPosition::UpperRight,
            Corner::LowerLeft => SeriesLabelPosition::LowerLeft,
            Corner::LowerRight => SeriesLabelPosition::LowerRight,
        }
    }

    /// Whether the point at fractions `(u, v)` of the axes' ranges (0 = left/bottom) lies in
    /// the part of the plot a legend in this corner would cover.
    pub(super) fn covers(self, u: f64, v: f64) -> bool {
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
    pub(super) fn legend_corner(&self) -> Corner {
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

    pub(super) fn draw(&self, root: &dyn AnyArea) -> Result<(), String> {
        root.fill_all(&WHITE)?;
        root.line_chart(self, 20)
    }

    pub(super) fn chart<DB: DrawingBackend>(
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
        // Bands first, so every line is drawn over them.
        for Band { series: index, points } in self.bands {
            let colour = PALETTE[index % PALETTE.len()];
            let outline: Vec<(f64, f64)> = points
                .iter()
                .map(|&(x, _, hi)| (x, hi))
                .chain(points.iter().rev().map(|&(x, lo, _)| (x, lo)))
                .collect();
            if outline.len() >= 2 {
                chart.draw_series(std::iter::once(Polygon::new(
                    outline,
                    colour.mix(BAND_OPACITY).filled(),
                )))?;
            }
        }
        for Trace { series: index, points } in self.traces {
            let colour = PALETTE[index % PALETTE.len()];
            let thin = ShapeStyle::from(&colour.mix(TRACE_OPACITY)).stroke_width(1);
            chart.draw_series(LineSeries::new(points.iter().copied(), thin))?;
        }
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
pub(super) fn tick_label(value: f64) -> String {
    let magnitude = value.abs();
    // A tick at zero often comes out of the axis arithmetic as ±1e-17 or so: read it as 0.
    if magnitude < 1.0e-15 {
        return "0".to_string();
    }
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
