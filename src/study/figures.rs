//! The report's figures, drawn through `crate::plot` (the only module that draws): training
//! curves as the mean over seeds in a shaded 95% interval band, cross-play heatmaps labelled
//! by algorithm block, and per-group self-play / cross-play bars with their intervals.

use std::collections::BTreeMap;
use std::path::Path;

use super::file::Series;
use super::plan::Plan;
use crate::eval::stats::{bootstrap_ci, MeanCi};
use crate::eval::{Cell, METRIC_ROW};
use crate::plot::{self, PlotError};

type Curves = BTreeMap<String, Vec<(usize, [f64; 2])>>;

/// The mean per (group, series) over the group's runs by update, in a band of its 95%
/// bootstrap interval (no band for a single run).
pub fn curves(
    path: &Path,
    plan: &Plan,
    curves: &[Curves],
    rows: &[(String, Series)],
) -> Result<(), PlotError> {
    let mut series = Vec::new();
    let mut bands = Vec::new();
    for (g, s) in rows {
        let runs = plan.runs_of(g);
        let mut by_update: BTreeMap<usize, Vec<f64>> = BTreeMap::new();
        for &i in &runs {
            for (u, r) in curves[i].get(&s.group).map(Vec::as_slice).unwrap_or_default() {
                by_update.entry(*u).or_default().push(r[s.seat.min(1)]);
            }
        }
        let cis: Vec<(f64, MeanCi)> =
            by_update.iter().map(|(u, v)| (*u as f64, bootstrap_ci(v))).collect();
        if runs.len() > 1 {
            bands.push(plot::Band {
                series: series.len(),
                points: cis.iter().map(|(x, c)| (*x, c.low, c.high)).collect(),
            });
        }
        series.push(plot::Series {
            name: format!("{g}: {} seat {} (n={})", s.group, s.seat, runs.len()),
            points: cis.iter().map(|(x, c)| (*x, c.mean)).collect(),
        });
    }
    plot::line_plot_with_bands(
        path,
        "training returns (mean over seeds, 95% bootstrap band)",
        "update",
        "return",
        &series,
        &bands,
    )
}

/// The row agent's return (both seatings averaged) of every pair of evaluation `name`;
/// labels are `group s<seed>/agent`, so each algorithm's agents form a labelled block.
pub fn heatmap(path: &Path, plan: &Plan, name: &str, cells: &[Cell]) -> Result<(), PlotError> {
    let label = |run: &str, agent: &str| {
        let r = plan.runs.iter().position(|r| r.id == run);
        match r {
            Some(i) => format!("{} s{}/{agent}", plan.group_of(i).label(), plan.runs[i].seed),
            None => format!("{run}/{agent}"),
        }
    };
    let mut rows: Vec<String> = Vec::new();
    let mut cols: Vec<String> = Vec::new();
    let mut sums: BTreeMap<(String, String), (f64, usize)> = BTreeMap::new();
    let symmetric = cells.iter().any(|c| c.row_run == c.col_run && c.row_agent == c.col_agent);
    for c in cells.iter().filter(|c| c.metric == METRIC_ROW) {
        let (r, k) = (label(&c.row_run, &c.row_agent), label(&c.col_run, &c.col_agent));
        for x in [&r, &k] {
            if symmetric && !rows.contains(x) {
                rows.push(x.clone());
            }
        }
        if !symmetric && !rows.contains(&r) {
            rows.push(r.clone());
        }
        if !symmetric && !cols.contains(&k) {
            cols.push(k.clone());
        }
        let e = sums.entry((r, k)).or_insert((0.0, 0));
        e.0 += c.mean;
        e.1 += 1;
    }
    if symmetric {
        cols = rows.clone();
        // A population evaluation plays each unordered pair once; fill the mirror cell with the
        // column agent's side of the same games.
        for c in cells.iter().filter(|c| c.metric != METRIC_ROW) {
            let (r, k) = (label(&c.col_run, &c.col_agent), label(&c.row_run, &c.row_agent));
            if r != k {
                let e = sums.entry((r, k)).or_insert((0.0, 0));
                e.0 += c.mean;
                e.1 += 1;
            }
        }
    }
    let values = ndarray::Array2::from_shape_fn((rows.len(), cols.len()), |(i, j)| {
        sums.get(&(rows[i].clone(), cols[j].clone())).map_or(f64::NAN, |(s, n)| s / *n as f64)
    });
    plot::heatmap(
        path,
        &format!("{name}: row agent's return (seatings averaged)"),
        &rows,
        &cols,
        &values,
    )
}

/// Per group: self-play, within-run and across-seed cross-play bars, each with its 95%
/// interval over seeds.
pub fn bars(path: &Path, name: &str, stats: &[(String, [MeanCi; 3])]) -> Result<(), PlotError> {
    let kinds = ["self-play", "cross-play within a run", "cross-play across seeds"];
    let bars: Vec<plot::Bars> = kinds
        .iter()
        .enumerate()
        .map(|(k, kind)| plot::Bars {
            name: (*kind).into(),
            values: stats.iter().map(|(_, s)| (s[k].mean, s[k].low, s[k].high)).collect(),
        })
        .collect();
    let groups: Vec<String> = stats.iter().map(|(g, _)| g.clone()).collect();
    plot::bar_chart(
        path,
        &format!("{name}: self-play and cross-play per group (95% interval over seeds)"),
        "return",
        &groups,
        &bars,
    )
}
