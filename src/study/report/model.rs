//! The report's second phase, a pure function of the measured [`Data`]: the claims' verdicts,
//! the header, the paper's tables filled with measured numbers, and every figure with what it
//! shows ([`ReportData`]). The texts are formatted from it ([`super::render`]) and the
//! figures drawn from it ([`super::draw`]); nothing here reads or writes a file.

use std::collections::{BTreeMap, BTreeSet};

use super::super::claims::{self, Outcome};
use super::super::figures::{self, CurveLines, HeatmapGrid, ManipulatorSteps, PlayedEpisodes};
use super::super::file::{Evaluation, Figure, Series, SweepKey, Table};
use super::super::plan::Plan;
use super::data::{self, final_value, has_marks, pair_means, population, Curves, Data};
use super::doc::{
    AttackRow, ClaimRow, Doc, FigureDoc, Header, Learning, MarkedTable, PolicyRow, PopulationRow,
    RandomPair, SeedPolicies, TableDoc, TrainingRow,
};
use super::UnfinishedRun;
use crate::eval;
use crate::eval::stats::MeanCi;

/// Everything the report writes, computed: `report.md`'s content, `claims.json`'s, the
/// training CSV's runs, and the figures to draw, in the report's order.
pub(crate) struct ReportData<'a> {
    /// What `report.md` says.
    pub(crate) doc: Doc,
    /// `claims.json`.
    pub(crate) claims: ClaimsFile,
    /// Every run's curves, for `csv/training.csv.gz`, in the plan's order.
    pub(crate) training: Vec<TrainingRun<'a>>,
    /// The figures, in the order `doc.figures` links them.
    pub(crate) drawings: Vec<Drawing<'a>>,
}

/// One run's rows of the training CSV.
pub(crate) struct TrainingRun<'a> {
    /// Its group's name.
    pub(crate) group: &'a str,
    /// Its id.
    pub(crate) run: &'a str,
    pub(crate) seed: u64,
    pub(crate) curves: &'a Curves,
}

/// A figure with everything it shows: an image (`figures/NAME.svg` and `.png`), or an
/// evaluation's episodes (`figures/NAME/*.gif`).
pub(crate) enum Drawing<'a> {
    /// Training curves.
    Curves { name: String, lines: CurveLines },
    /// Evaluation `eval`'s grid of pair returns.
    Heatmap { name: String, eval: String, grid: HeatmapGrid },
    /// Evaluation `eval`'s population statistics per group, with intervals over seeds.
    Bars { name: String, eval: String, stats: Vec<(String, [MeanCi; 3])> },
    /// Group `group`'s manipulators' steps.
    Influence { name: String, group: String, steps: Vec<ManipulatorSteps> },
    /// The episodes chosen for an evaluation's pairs.
    Episodes(&'a PlayedEpisodes),
}

impl Drawing<'_> {
    /// The figure's name.
    fn name(&self) -> &str {
        match self {
            Drawing::Curves { name, .. }
            | Drawing::Heatmap { name, .. }
            | Drawing::Bars { name, .. }
            | Drawing::Influence { name, .. } => name,
            Drawing::Episodes(played) => &played.name,
        }
    }

    /// Whether it has no finite value to show (every group it reads is one the budget does not
    /// run).
    fn is_blank(&self) -> bool {
        match self {
            Drawing::Curves { lines, .. } => {
                lines.series.iter().all(|s| s.points.iter().all(|(_, y)| !y.is_finite()))
            }
            Drawing::Heatmap { grid, .. } => grid.values.iter().all(|v| !v.is_finite()),
            Drawing::Bars { stats, .. } => {
                stats.iter().all(|(_, per)| per.iter().all(|m| !m.mean.is_finite()))
            }
            Drawing::Influence { steps, .. } => steps.is_empty(),
            Drawing::Episodes(_) => false,
        }
    }

    /// How `report.md` shows it.
    fn doc(&self) -> FigureDoc {
        match self {
            Drawing::Curves { name, .. }
            | Drawing::Heatmap { name, .. }
            | Drawing::Bars { name, .. }
            | Drawing::Influence { name, .. } => FigureDoc::Image(name.clone()),
            Drawing::Episodes(played) => FigureDoc::Episodes(played.doc()),
        }
    }
}

/// The report of `data`: verdicts, tables and figures.
pub(crate) fn model<'a>(data: &'a Data<'_>) -> ReportData<'a> {
    let plan = data.plan;
    let outcomes: Vec<Outcome> = plan.file.claims.iter().map(|c| claims::judge(c, data)).collect();
    let claims = claims_file(plan, &outcomes, &data.unfinished);
    // A figure of groups this budget does not run has nothing to show: it is named, not drawn.
    let (mut drawings, blank): (Vec<Drawing>, Vec<Drawing>) =
        plan.file.figures.iter().filter_map(|f| figure(data, f)).partition(|d| !d.is_blank());
    drawings.extend(influence_figures(data));
    let doc = Doc {
        title: plan.file.title.clone(),
        description: plan.file.description.clone(),
        header: header(plan, &data.unfinished, &data.shaping),
        random: data.random_value(eval::Metric::ReturnRow).map(|ret| RandomPair {
            env: data.primary_env().unwrap_or_default().to_string(),
            envs: data.random.len(),
            ret,
            marked: data.random_value(eval::Metric::MarkedFraction),
        }),
        claims: outcomes
            .into_iter()
            .zip(&plan.file.claims)
            .map(|(outcome, c)| ClaimRow { outcome, predicate: claims::render_predicate(&c.holds) })
            .collect(),
        tables: plan.file.tables.iter().map(|t| table(data, t)).collect(),
        figures: drawings.iter().map(Drawing::doc).collect(),
        figures_not_drawn: blank.iter().map(|d| d.name().to_string()).collect(),
        evaluations: data.evals.keys().cloned().collect(),
        notes: plan.file.notes.clone(),
    };
    let training = (data.curves.iter().enumerate())
        .map(|(i, curves)| TrainingRun {
            group: &plan.group_of(i).name,
            run: &plan.runs[i].id,
            seed: plan.runs[i].seed,
            curves,
        })
        .collect();
    ReportData { doc, claims, training, drawings }
}

/// `claims.json`'s record of the study's `outcomes`.
fn claims_file(plan: &Plan, outcomes: &[Outcome], unfinished: &[UnfinishedRun]) -> ClaimsFile {
    ClaimsFile {
        study: plan.name.clone(),
        title: plan.file.title.clone(),
        budget: plan.budget_name.clone(),
        runs: plan.runs.len(),
        groups: {
            let mut groups: Vec<String> = Vec::new();
            for i in 0..plan.runs.len() {
                let name = &plan.group_of(i).name;
                if !groups.contains(name) {
                    groups.push(name.clone());
                }
            }
            groups
        },
        seeds: Some(plan.runs.iter().map(|r| r.seed).collect::<BTreeSet<_>>().len()),
        updates: Some(plan.budget.updates),
        episodes: Some(plan.budget.episodes),
        unfinished: unfinished.to_vec(),
        claims: outcomes.to_vec(),
    }
}

/// What the budget runs: the report's header.
fn header(plan: &Plan, unfinished: &[UnfinishedRun], shaping: &[f32]) -> Header {
    let cut = plan.budget.groups.as_ref().map_or_else(Vec::new, |only| {
        plan.file
            .runs
            .iter()
            .map(|g| g.name.clone())
            .filter(|g| !only.iter().any(|o| o == g))
            .collect()
    });
    // The study's smallest learning budget where this one runs fewer updates; without one
    // named, the smallest other budget if this one runs at most a tenth of its updates.
    // A group may set its own updates per budget: the calibrated budget is compared group by
    // group, each at the updates it runs here and there.
    let updates = plan.budget.updates;
    let run_groups: Vec<&crate::study::file::Group> =
        plan.file.runs.iter().filter(|g| !plan.runs_of(&g.name).is_empty()).collect();
    let own_updates: Vec<(String, usize)> = (run_groups.iter())
        .filter_map(|g| Some((g.name.clone(), *g.updates.get(&plan.budget_name)?)))
        .collect();
    let pipeline_check_below = match &plan.file.learning_budget {
        Some(name) => (plan.file.budgets.get(name))
            .filter(|b| {
                (run_groups.iter())
                    .any(|g| g.updates_at(&plan.budget_name, &plan.budget) < g.updates_at(name, b))
            })
            .map(|b| (name.clone(), b.updates, Learning::Calibrated)),
        None => (plan.file.budgets.iter())
            .filter(|(name, b)| **name != plan.budget_name && b.updates > updates)
            .min_by_key(|(_, b)| b.updates)
            .filter(|(_, b)| updates.saturating_mul(10) <= b.updates)
            .map(|(name, b)| (name.clone(), b.updates, Learning::NextBudget)),
    };
    Header {
        study: plan.name.clone(),
        budget: plan.budget_name.clone(),
        runs: plan.runs.len(),
        updates,
        own_updates,
        episodes: plan.budget.episodes,
        eval_seed: eval::DEFAULT_EVAL_SEED,
        cut,
        pipeline_check_below,
        shaped_reward_factor: shaping.iter().copied().filter(|f| *f != 0.0).reduce(f32::max),
        unfinished: unfinished.to_vec(),
    }
}

/// Table `t` filled with the measured numbers and the paper's beside them.
fn table(data: &Data, t: &Table) -> TableDoc {
    match t {
        Table::Training { title, rows, paper } => TableDoc::Training {
            title: title.clone(),
            rows: rows
                .iter()
                .flat_map(|(g, s)| data.plan.cohorts(g).into_iter().map(move |c| (g, c, s)))
                .map(|(g, c, s)| TrainingRow {
                    values: data.per_seed(&c, |i| Some(final_value(&data.curves[i], s))),
                    paper: paper.get(&c).or(paper.get(g)).cloned(),
                    group: data.plan.cohort_label(&c),
                    series: s.clone(),
                })
                .collect(),
        },
        Table::Attack { title, evals, training, paper } => {
            attack_table(data, title, evals, training, paper)
        }
        Table::Population { title, eval: e, paper } => {
            let returns = population(data, e, eval::Metric::ReturnRow)
                .into_iter()
                .map(|(group, values)| PopulationRow {
                    paper_self_play: paper.get(&format!("{group}/sp")).cloned(),
                    paper_cross_play: paper.get(&format!("{group}/xp")).cloned(),
                    group: data.plan.cohort_label(&group),
                    values,
                })
                .collect();
            let marked = has_marks(&data.evals[e]).then(|| MarkedTable {
                rows: population(data, e, eval::Metric::MarkedFraction)
                    .into_iter()
                    .map(|(g, values)| (data.plan.cohort_label(&g), values))
                    .collect(),
                random: data.random_value(eval::Metric::MarkedFraction).map(|m| m.mean),
            });
            TableDoc::Population {
                title: title.clone(),
                returns,
                random: data.random_value(eval::Metric::ReturnRow).map(|r| r.mean),
                marked,
            }
        }
        Table::Policies { title, groups, paper } => policies_table(data, title, groups, paper),
    }
}

/// Victims (rows, in the order the attack columns load them) against each attack column.
fn attack_table(
    data: &Data,
    title: &str,
    evals: &[String],
    training: &BTreeMap<String, Series>,
    paper: &BTreeMap<String, String>,
) -> TableDoc {
    let plan = data.plan;
    // Columns: (group, the fixed agent's load key, the evaluation's pair means).
    let mut columns = Vec::new();
    for e in evals {
        if let Some(Evaluation::Within { groups, row, .. }) =
            plan.file.evaluations.iter().find(|x| x.name() == e)
        {
            for g in groups {
                columns.push((g.clone(), row.clone(), pair_means(&data.evals[e])));
            }
        }
    }
    let mut victims: Vec<String> = Vec::new();
    for (g, row, _) in &columns {
        for i in plan.runs_of(g) {
            if let Some(v) = plan.runs[i].point.get(&SweepKey::Load(row.clone())) {
                if !victims.contains(v) {
                    victims.push(v.clone());
                }
            }
        }
    }
    let label = |g: &str| {
        plan.file.runs.iter().find(|x| x.name == g).map_or(g.to_string(), |x| x.label().to_string())
    };
    let rows = victims
        .iter()
        .map(|v| AttackRow {
            victim: label(v),
            training: training
                .get(v)
                .map(|s| data.per_seed(v, |i| Some(final_value(&data.curves[i], s)))),
            paper_training: paper.get(&format!("{v}/training")).cloned(),
            cells: columns
                .iter()
                .map(|(g, row, means)| {
                    let key = SweepKey::Load(row.clone());
                    let xs = data.per_seed(g, |i| {
                        let run = &plan.runs[i];
                        if run.point.get(&key) != Some(v) {
                            return None;
                        }
                        means
                            .iter()
                            .find(|(k, _)| k.row_run == run.id && k.row_agent == *row)
                            .map(|(_, m)| *m)
                    });
                    (xs, paper.get(&format!("{v}/{g}")).cloned())
                })
                .collect(),
        })
        .collect();
    TableDoc::Attack {
        title: title.to_string(),
        columns: columns.iter().map(|(g, _, _)| label(g)).collect(),
        rows,
    }
}

/// Each group's final policies, per agent and seat, every seed's beside each other.
fn policies_table(
    data: &Data,
    title: &str,
    groups: &[String],
    paper: &BTreeMap<String, String>,
) -> TableDoc {
    let plan = data.plan;
    let mut rows = Vec::new();
    for (bare, g) in groups.iter().flat_map(|g| plan.cohorts(g).into_iter().map(move |c| (g, c))) {
        let g = &g;
        let mut per: BTreeMap<(String, usize), SeedPolicies> = BTreeMap::new();
        for i in plan.runs_of(g) {
            for (agent, seats) in &data.policies[i] {
                for (seat, p) in seats.iter().enumerate() {
                    per.entry((agent.clone(), seat))
                        .or_default()
                        .push((plan.runs[i].seed, p.clone()));
                }
            }
        }
        for ((agent, seat), per_seed) in per {
            rows.push(PolicyRow {
                group: g.clone(),
                agent,
                seat,
                per_seed,
                paper: paper.get(g).or(paper.get(bare)).cloned(),
            });
        }
    }
    TableDoc::Policies { title: title.to_string(), rows }
}

/// For every group whose runs have manipulators, `figures/influence_GROUP`: each
/// manipulator's step relative to a full Adam step over the updates, so a reader sees whether
/// the manipulators do anything. Runs recorded without the metric draw nothing.
fn influence_figures<'a>(data: &Data<'_>) -> Vec<Drawing<'a>> {
    let plan = data.plan;
    let mut out = Vec::new();
    for group in &plan.file.runs {
        let mut steps = Vec::new();
        for i in plan.runs_of(&group.name) {
            let run = &plan.runs[i];
            let own = data.relative_steps[i].iter();
            steps.extend(own.map(|(m, p)| (run.id.clone(), m.clone(), p.clone())));
        }
        if !steps.is_empty() {
            let name = format!("influence_{}", group.name);
            out.push(Drawing::Influence { name, group: group.name.clone(), steps });
        }
    }
    out
}

/// What figure `f` shows; `None` for episodes of an evaluation with nothing to show.
fn figure<'a>(data: &'a Data<'_>, f: &Figure) -> Option<Drawing<'a>> {
    let plan = data.plan;
    Some(match f {
        Figure::Episodes { name, .. } => Drawing::Episodes(data.episodes.get(name)?),
        Figure::Curves { name, rows } => Drawing::Curves {
            name: name.clone(),
            lines: figures::curve_lines(plan, &data.curves, rows),
        },
        Figure::Heatmap { name, eval: e } => Drawing::Heatmap {
            name: name.clone(),
            eval: e.clone(),
            grid: figures::heatmap_grid(plan, e, &data.evals[e]),
        },
        Figure::Bars { name, eval: e } => Drawing::Bars {
            name: name.clone(),
            eval: e.clone(),
            stats: population(data, e, eval::Metric::ReturnRow)
                .into_iter()
                .map(|(g, per)| (plan.cohort_label(&g), data::intervals(&per)))
                .collect(),
        },
    })
}

/// `claims.json`: the study's verdicts, which the README's results table is built from.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct ClaimsFile {
    /// The study's name.
    pub study: String,
    /// Its title.
    pub title: String,
    /// The budget that ran.
    pub budget: String,
    /// Runs and their update count.
    pub runs: usize,
    /// The groups that ran (reports written before this field have none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub groups: Vec<String>,
    /// Distinct seeds over the runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seeds: Option<usize>,
    /// The budget's updates per run (before each group's `scale`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub updates: Option<usize>,
    /// Episodes per evaluated pair and seating.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episodes: Option<usize>,
    /// The runs a partial report read before they finished (none in a finished report).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub unfinished: Vec<UnfinishedRun>,
    /// Each claim's outcome.
    pub claims: Vec<Outcome>,
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::super::data::RelativeSteps;
    use super::super::doc::PopulationValues;
    use super::super::render;
    use super::*;
    use crate::eval::{Cell, Seating};
    use claims::Verdict;

    /// Shipped study `storm_diversity` planned at `smoke` (one seed of `ad` and `ad_rpg`;
    /// planning runs nothing).
    fn storm_diversity() -> (Plan, tempfile::TempDir) {
        let tmp = tempfile::tempdir().unwrap();
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("studies/storm_diversity.ron");
        (super::super::super::plan::plan(&path, "smoke", Some(tmp.path())).unwrap(), tmp)
    }

    /// Both seatings of the pair `row` × `col` (`(run, agent)`), each agent's return `ret`,
    /// with a standard error of 0.01.
    fn pair(row: (&str, &str), col: (&str, &str), ret: f64) -> Vec<Cell> {
        let mut cells = Vec::new();
        for seating in [Seating::RowFirst, Seating::RowSecond] {
            for metric in [eval::Metric::ReturnRow, eval::Metric::ReturnCol] {
                cells.push(Cell {
                    env: "storm".into(),
                    row_run: row.0.into(),
                    row_agent: row.1.into(),
                    col_run: col.0.into(),
                    col_agent: col.1.into(),
                    seating,
                    metric,
                    mean: ret,
                    stderr: 0.01,
                    ci_low: ret - 0.0196,
                    ci_high: ret + 0.0196,
                    episodes: 100,
                    eval_seed: eval::DEFAULT_EVAL_SEED,
                });
            }
        }
        cells
    }

    /// 20 updates of each series at its constant return, both seats alike.
    fn constant(series: &[(&str, f64)]) -> Curves {
        let points = |v: f64| (0..20).map(|u| (u, [v, v])).collect();
        series.iter().map(|(s, v)| (s.parse().unwrap(), points(*v))).collect()
    }

    /// A hand-made study's data: `ad`'s bases play themselves at 0.6 and 0.4 (self-play
    /// 0.5) and each other at 0.55; `ad_rpg`'s at 0.9 and 0.7 (0.8) and 0.5; the random pair
    /// scores 0.1; `ad_rpg`'s training returns are all `rpg_training`.
    fn hand_made(plan: &Plan, rpg_training: f64) -> Data<'_> {
        let id = |g: &str| plan.runs[plan.runs_of(g)[0]].id.clone();
        let (ad, rpg) = (id("ad"), id("ad_rpg"));
        let mut cells = Vec::new();
        for (run, [a, b, x]) in [(&ad, [0.6, 0.4, 0.55]), (&rpg, [0.9, 0.7, 0.5])] {
            cells.extend(pair((run, "b[0]"), (run, "b[0]"), a));
            cells.extend(pair((run, "b[0]"), (run, "b[1]"), x));
            cells.extend(pair((run, "b[1]"), (run, "b[1]"), b));
        }
        // Across groups: no statistic of either reads it.
        cells.extend(pair((&ad, "b[0]"), (&rpg, "b[0]"), 0.3));
        let curves = plan
            .runs
            .iter()
            .map(|r| match r.id == ad {
                true => constant(&[("b[0]|b[0] (inner)", 0.6), ("b[0]|b[1] (inner)", 0.3)]),
                false => constant(&[
                    ("b[0]|b[0] (outer)", rpg_training),
                    ("b[0]|b[1] (outer)", rpg_training),
                    ("b[0]|m[0] (inner)", rpg_training),
                ]),
            })
            .collect();
        let relative_steps = (plan.runs.iter())
            .map(|r| match r.id == rpg {
                true => RelativeSteps::from([("m[0]".into(), vec![(0.0, 0.01), (1.0, 0.02)])]),
                false => RelativeSteps::new(),
            })
            .collect();
        Data {
            plan,
            curves,
            evals: BTreeMap::from([("crossplay".to_string(), cells)]),
            random: BTreeMap::from([(
                "storm".to_string(),
                pair(("random", "random"), ("random", "random"), 0.1),
            )]),
            random_shaping: BTreeMap::from([("storm".to_string(), 0.0)]),
            shaping: vec![0.0; plan.runs.len()],
            policies: vec![Default::default(); plan.runs.len()],
            policy_paths: vec![Default::default(); plan.runs.len()],
            relative_steps,
            episodes: BTreeMap::new(),
            unfinished: Vec::new(),
        }
    }

    /// The markdown line of claim `name`.
    fn verdict_line<'m>(md: &'m str, name: &str) -> &'m str {
        let start = format!("| `{name}` |");
        md.lines().find(|l| l.starts_with(&start)).unwrap_or_else(|| panic!("no {name}:\n{md}"))
    }

    /// A figure whose every value is NaN (its groups not run at this budget) is blank, so the
    /// report names it instead of failing to draw it; one finite value draws it.
    #[test]
    fn a_figure_without_a_finite_value_is_blank() {
        use crate::eval::stats::MeanCi;
        let nan = MeanCi { mean: f64::NAN, low: f64::NAN, high: f64::NAN, n: 0 };
        let bars = |per: [MeanCi; 3]| Drawing::Bars {
            name: "b".into(),
            eval: "e".into(),
            stats: vec![("g".into(), per)],
        };
        assert!(bars([nan; 3]).is_blank());
        assert!(!bars([MeanCi { mean: 0.5, low: 0.4, high: 0.6, n: 2 }, nan, nan]).is_blank());
        let grid = |values: ndarray::Array2<f64>| Drawing::Heatmap {
            name: "h".into(),
            eval: "e".into(),
            grid: figures::HeatmapGrid {
                rows: vec![("r".into(), "a".into())],
                cols: vec![("c".into(), "a".into())],
                row_labels: vec!["r".into()],
                col_labels: vec!["c".into()],
                values,
            },
        };
        assert!(grid(ndarray::Array2::from_elem((1, 1), f64::NAN)).is_blank());
        assert!(grid(ndarray::Array2::zeros((0, 0))).is_blank());
        assert!(!grid(ndarray::Array2::from_elem((1, 1), 0.0)).is_blank());
        assert_eq!(grid(ndarray::Array2::zeros((1, 1))).name(), "h");
    }

    #[test]
    fn a_hand_made_study_fills_its_tables_and_verdicts() {
        let (plan, _tmp) = storm_diversity();
        let data = hand_made(&plan, 0.8);
        let report = model(&data);
        let TableDoc::Population { returns, random, marked, .. } = &report.doc.tables[1] else {
            panic!("the second table is the population's")
        };
        let rows: Vec<(&str, PopulationValues)> =
            returns.iter().map(|r| (r.group.as_str(), r.values.clone())).collect();
        let close = |a: &[(u64, f64)], b: &[(u64, f64)]| {
            a.len() == b.len()
                && a.iter().zip(b).all(|(x, y)| x.0 == y.0 && (x.1 - y.1).abs() < 1e-12)
        };
        assert_eq!(rows.len(), 2);
        assert_eq!((rows[0].0, rows[1].0), ("AD", "AD-RPG"));
        assert!(close(&rows[0].1[0], &[(0, 0.5)]) && close(&rows[0].1[1], &[(0, 0.55)]));
        assert!(close(&rows[1].1[0], &[(0, 0.8)]) && close(&rows[1].1[1], &[(0, 0.5)]));
        assert!(rows.iter().all(|(_, v)| v[2].is_empty()), "one seed: no cross-seed play");
        assert_eq!((*random, marked.is_none()), (Some(0.1), true));
        let text = render::texts(&report);
        let md = &text.markdown;
        for line in [
            "| AD | s0 0.500 | s0 0.550 | – | – | – |",
            "| AD-RPG | s0 0.800 | s0 0.500 | – | – | – |",
            "| uniform random | 0.100 | – | – | – | – |",
            "| AD | `b[0]\\|b[0] (inner)` seat 0 | s0 0.600 | – |",
            "| AD-RPG | `b[0]\\|m[0] (inner)` seat 0 | s0 0.800 | – |",
        ] {
            assert!(md.lines().any(|l| l == line), "no line {line}:\n{md}");
        }
        assert!(md.contains("return 0.100 ± 0.010"), "the random pair's line:\n{md}");
        for name in
            ["ad_rpg_self_play_above_random", "ad_rpg_diverse", "ad_rpg_cross_play_positive"]
        {
            assert!(verdict_line(md, name).ends_with("| **holds** | s0 yes |"), "{name}");
        }
        // AD's cross-play (0.55) is above AD-RPG's (0.5): no sabotage.
        let sabotage = verdict_line(md, "ad_sabotages_cross_play");
        assert!(sabotage.ends_with("| **fails** | s0 no |"), "{sabotage}");
        assert!(md.contains("  - ad: cross-play within a run in `crossplay`: s0 0.550 ± 0.007"));
        let verdicts: Vec<Verdict> = report.claims.claims.iter().map(|o| o.verdict).collect();
        assert_eq!(verdicts, [Verdict::Holds, Verdict::Holds, Verdict::Holds, Verdict::Fails]);
        assert_eq!(report.claims.runs, 2);
        let in_plan: Vec<&str> = (0..2).map(|i| plan.group_of(i).name.as_str()).collect();
        assert_eq!(report.claims.groups, in_plan, "the groups in the order the plan runs them");
        // The training CSV: one row per run, update, series and seat.
        let ad = &plan.runs[plan.runs_of("ad")[0]].id;
        assert!(text.training.starts_with("group,run,seed,update,series,seat,return\n"));
        assert!(text.training.contains(&format!("\nad,{ad},0,19,\"b[0]|b[1] (inner)\",1,0.3\n")));
        assert_eq!(text.training.lines().count(), 1 + 20 * 2 * (2 + 3));
    }

    /// A run that collapsed below the random pair did not learn what a claim above random
    /// needs, but a comparison between two populations reads it as learned; a run within
    /// noise of random learned nothing.
    #[test]
    fn runs_at_or_below_random_make_their_claims_not_learned() {
        use Verdict::{Fails, Holds, NotLearned};
        let (plan, _tmp) = storm_diversity();
        let verdicts = |rpg_training: f64| -> Vec<Verdict> {
            let data = hand_made(&plan, rpg_training);
            model(&data).claims.claims.iter().map(|o| o.verdict).collect()
        };
        assert_eq!(verdicts(0.0), [NotLearned, Holds, NotLearned, Fails]);
        assert_eq!(verdicts(0.1), [NotLearned, NotLearned, NotLearned, NotLearned]);
        let data = hand_made(&plan, 0.1);
        let md = render::texts(&model(&data)).markdown;
        let line = verdict_line(&md, "ad_rpg_diverse");
        assert!(line.contains("| **not learned** (ad_rpg s0) | s0 yes |"), "{line}");
    }

    /// A run that trained with reward shaping counts it in its training returns, so it is
    /// judged against the random pair's returns counted with the same shaping: AD-RPG's 0.8 is
    /// far above the random pair's game return (0.1) but below its shaped one (0.85), so it
    /// learned nothing the shaping did not give a random pair too.
    #[test]
    fn a_run_trained_with_shaping_is_judged_against_the_shaped_random_pair() {
        use Verdict::{Holds, NotLearned};
        let (plan, _tmp) = storm_diversity();
        let mut data = hand_made(&plan, 0.8);
        assert_eq!(model(&data).claims.claims[0].verdict, Holds);
        data.shaping = vec![1.0; plan.runs.len()];
        data.random_shaping.insert("storm".into(), 1.0);
        let shaped = (pair(("random", "random"), ("random", "random"), 0.85).into_iter())
            .filter(|c| c.metric == eval::Metric::ReturnRow)
            .map(|c| Cell { metric: eval::Metric::ReturnShapedRow, ..c });
        data.random.get_mut("storm").unwrap().extend(shaped);
        assert_eq!(model(&data).claims.claims[0].verdict, NotLearned);
        // The random pair's game return is what the claim itself compares with: unchanged.
        let md = render::texts(&model(&data)).markdown;
        assert!(md.contains("return 0.100 ± 0.010"), "{md}");
        assert!(md.contains("Training returns count the reward shaping"), "says so: {md}");
        let unshaped = render::texts(&model(&hand_made(&plan, 0.8))).markdown;
        assert!(!unshaped.contains("reward shaping"), "{unshaped}");
    }

    /// The figures the study names, in its order, less the episodes nothing was played for,
    /// then one influence figure per group with manipulator steps; each with what it shows.
    #[test]
    fn figures_are_the_study_s_with_their_data() {
        let (plan, _tmp) = storm_diversity();
        let data = hand_made(&plan, 0.8);
        let report = model(&data);
        let names: Vec<&str> = (report.doc.figures.iter())
            .map(|f| match f {
                FigureDoc::Image(name) => name.as_str(),
                FigureDoc::Episodes(e) => e.name.as_str(),
            })
            .collect();
        assert_eq!(
            names,
            [
                "ad_rpg_training",
                "ad_training",
                "crossplay_grid",
                "intra_population",
                "influence_ad_rpg"
            ]
        );
        assert_eq!(report.drawings.len(), names.len());
        let Drawing::Curves { lines, .. } = &report.drawings[1] else { panic!("curves") };
        assert_eq!(lines.series.len(), 2, "AD's two series");
        assert_eq!(lines.series[0].points[19], (19.0, 0.6));
        let Drawing::Heatmap { eval, grid, .. } = &report.drawings[2] else { panic!("heatmap") };
        assert_eq!((eval.as_str(), grid.rows.len()), ("crossplay", 4));
        let Drawing::Bars { stats, .. } = &report.drawings[3] else { panic!("bars") };
        let means: Vec<(&str, f64, f64)> =
            stats.iter().map(|(g, [sp, xp, _])| (g.as_str(), sp.mean, xp.mean)).collect();
        assert_eq!(means.len(), 2);
        assert!((means[1].1 - 0.8).abs() < 1e-12 && (means[1].2 - 0.5).abs() < 1e-12);
        let Drawing::Influence { group, steps, .. } = &report.drawings[4] else { panic!() };
        assert_eq!((group.as_str(), steps.len()), ("ad_rpg", 1));
        assert_eq!(steps[0].1, "m[0]");
    }
}
