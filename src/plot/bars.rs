//! The grouped bar chart: one cluster per group, one bar per kind, each with its error bar.

use super::*;

/// Everything a bar chart draws.
pub(super) struct BarChart<'a> {
    pub(super) title: &'a str,
    pub(super) y_label: &'a str,
    pub(super) groups: &'a [String],
    pub(super) kinds: &'a [Bars],
    /// The value axis' range (zero included, so bars start from it).
    pub(super) y: (f64, f64),
    /// The legend goes in the lower corner (the bars hang down from zero).
    pub(super) legend_low: bool,
}

/// Share of a cluster's unit width its bars take; the rest separates clusters.
const CLUSTER_WIDTH: f64 = 0.8;

impl BarChart<'_> {
    pub(super) fn draw(&self, root: &dyn AnyArea) -> Result<(), String> {
        root.fill_all(&WHITE)?;
        root.bar_chart(self, 20)
    }

    /// The `[left, right]` x range of bar `kind` in cluster `group` (cluster centres at
    /// integers).
    pub(super) fn bar_span(&self, group: usize, kind: usize) -> (f64, f64) {
        let width = CLUSTER_WIDTH / self.kinds.len() as f64;
        let left = group as f64 - CLUSTER_WIDTH / 2.0 + kind as f64 * width;
        (left + 0.05 * width, left + 0.95 * width)
    }

    pub(super) fn chart<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        margin: u32,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let n = self.groups.len().max(1);
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, font(26.0))
            .margin(margin)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(-0.5..(n as f64 - 0.5), self.y.0..self.y.1)?;
        let groups = self.groups;
        // Ticks fall on the cluster centres (integers); any other tick stays unlabelled.
        let group_label = |v: &f64| {
            let i = v.round();
            if (v - i).abs() < 1e-9 && i >= 0.0 && (i as usize) < groups.len() {
                groups[i as usize].clone()
            } else {
                String::new()
            }
        };
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n)
            .x_label_formatter(&group_label)
            .y_desc(self.y_label)
            .y_label_formatter(&|v| tick_label(*v))
            .axis_desc_style(font(18.0))
            .label_style(font(15.0))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(210, 210, 210))
            .draw()?;
        for (k, kind) in self.kinds.iter().enumerate() {
            let colour = PALETTE[k % PALETTE.len()];
            let bars = kind.values.iter().enumerate().filter(|(_, v)| v.0.is_finite()).map(
                |(g, &(value, _, _))| {
                    let (left, right) = self.bar_span(g, k);
                    Rectangle::new([(left, 0.0), (right, value)], colour.filled())
                },
            );
            chart.draw_series(bars)?.label(kind.name.as_str()).legend(move |(x, y)| {
                Rectangle::new([(x, y - 6), (x + 18, y + 6)], colour.filled())
            });
            for (g, &(_, low, high)) in kind.values.iter().enumerate() {
                if !(low.is_finite() && high.is_finite()) {
                    continue;
                }
                let (left, right) = self.bar_span(g, k);
                let (mid, cap) = ((left + right) / 2.0, (right - left) / 4.0);
                let whisker = BLACK.stroke_width(2);
                chart.draw_series([
                    PathElement::new(vec![(mid, low), (mid, high)], whisker),
                    PathElement::new(vec![(mid - cap, low), (mid + cap, low)], whisker),
                    PathElement::new(vec![(mid - cap, high), (mid + cap, high)], whisker),
                ])?;
            }
        }
        chart
            .configure_series_labels()
            .position(if self.legend_low {
                SeriesLabelPosition::LowerRight
            } else {
                SeriesLabelPosition::UpperRight
            })
            .label_font(font(15.0))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .draw()
    }
}
