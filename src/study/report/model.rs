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
    AttackRow, ClaimRow, Doc, FigureDoc, Header, MarkedTable, PolicyRow, PopulationRow, RandomPair,
    SeedPolicies, TableDoc, TrainingRow,
};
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
    let claims = claims_file(plan, &outcomes);
    let mut drawings: Vec<Drawing> =
        plan.file.figures.iter().filter_map(|f| figure(data, f)).collect();
    drawings.extend(influence_figures(data));
    let doc = Doc {
        title: plan.file.title.clone(),
        description: plan.file.description.clone(),
        header: header(plan),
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
fn claims_file(plan: &Plan, outcomes: &[Outcome]) -> ClaimsFile {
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
        claims: outcomes.to_vec(),
    }
}

/// What the budget runs: the report's header.
fn header(plan: &Plan) -> Header {
    let cut = plan.budget.groups.as_ref().map_or_else(Vec::new, |only| {
        plan.file
            .runs
            .iter()
            .map(|g| g.name.clone())
            .filter(|g| !only.iter().any(|o| o == g))
            .collect()
    });
    // The smallest other budget, if this one runs at most a tenth of its updates.
    let updates = plan.budget.updates;
    let pipeline_check_below = (plan.file.budgets.iter())
        .filter(|(name, b)| **name != plan.budget_name && b.updates > updates)
        .min_by_key(|(_, b)| b.updates)
        .filter(|(_, b)| updates.saturating_mul(10) <= b.updates)
        .map(|(name, b)| (name.clone(), b.updates));
    Header {
        study: plan.name.clone(),
        budget: plan.budget_name.clone(),
        runs: plan.runs.len(),
        updates,
        episodes: plan.budget.episodes,
        eval_seed: eval::DEFAULT_EVAL_SEED,
        cut,
        pipeline_check_below,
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
    /// Each claim's outcome.
    pub claims: Vec<Outcome>,
}
