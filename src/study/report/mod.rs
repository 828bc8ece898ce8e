//! The report of a study: its evaluations (cached as long CSVs under `eval/`, each under a
//! hash of its inputs), a uniform-random pair evaluated the same way, the verdict of each of
//! the paper's claims the study states ([`super::claims`], also as `claims.json`),
//! `report.md` with the paper's tables filled with measured numbers beside the paper's (each
//! seed's value below five seeds, the mean with its 95% bootstrap interval over seeds from
//! five), `csv/training.csv.gz`, and figures as SVG and PNG. The report is computed here as
//! data (`doc::Doc`) and formatted apart (`render`).

pub(crate) mod doc;
mod render;

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use self::doc::{
    AttackRow, ClaimRow, Doc, FigureDoc, Header, MarkedTable, PolicyRow, PopulationRow,
    PopulationValues, RandomPair, SeedPolicies, TableDoc, TrainingRow,
};
use super::claims::{self, Estimate, Measurements, Metric, Outcome, PopulationStat, Quantity};
use super::file::{Evaluation, Figure, Series, SweepKey, Table};
use super::plan::Plan;
use super::{write_output, StudyError};
use crate::eval::stats::{bootstrap_ci, MeanCi, MeanSe};
use crate::eval::{self, AgentRef, Cell, RunAgents};
use crate::run::{Dir as RunDir, PolicyPaths, ReturnCurves};

/// One run's training record: per update, the returns of each rollout group.
type Curves = ReturnCurves;

/// The final value of a series: the mean over the last tenth of the updates (at least one).
fn final_value(curves: &Curves, s: &Series) -> f64 {
    let Some(points) = curves.get(&s.group) else { return f64::NAN };
    let tail = last_tenth(points);
    tail.iter().map(|(_, r)| r[s.seat.min(1)]).sum::<f64>() / tail.len().max(1) as f64
}

/// [`final_value`] with the standard error of the mean over those updates, by batch means
/// (consecutive updates are correlated).
fn final_estimate(curves: &Curves, s: &Series) -> Estimate {
    let mean = final_value(curves, s);
    let Some(points) = curves.get(&s.group) else { return Estimate { mean, stderr: f64::NAN } };
    let tail: Vec<f64> = last_tenth(points).iter().map(|(_, r)| r[s.seat.min(1)]).collect();
    Estimate { mean, stderr: MeanSe::of_series(&tail).stderr }
}

/// The last tenth of a series' points (at least one): what its final value is the mean of.
fn last_tenth<T>(points: &[T]) -> &[T] {
    let k = (points.len() / 10).max(1);
    &points[points.len().saturating_sub(k)..]
}

/// Everything the report is built from.
struct Data<'a> {
    plan: &'a Plan,
    curves: Vec<Curves>,
    evals: BTreeMap<String, Vec<Cell>>,
    /// The uniform-random pair's cells of each env the study's runs play.
    random: BTreeMap<String, Vec<Cell>>,

    /// Each run's final policies (matrix games; empty elsewhere), read once.
    policies: Vec<Policies>,
    /// Each run's policies over training (runs with `record_policies`; empty elsewhere).
    policy_paths: Vec<PolicyPaths>,
}

/// A run's final policies: agent → seat → action probabilities.
type Policies = BTreeMap<String, [Vec<f64>; 2]>;

/// The name of the random pair's evaluation (`eval/random.csv`) and of its agent.
const RANDOM: &str = "random";

impl Data<'_> {
    /// The random pair's `metric`: the mean over seatings, with its standard error (the
    /// seatings of a pair that plays itself are the same episodes: one sample, not two).
    fn random_value(&self, metric: eval::Metric) -> Option<Estimate> {
        random_estimate(self.random.get(self.primary_env()?)?, metric)
    }

    /// The env a claim's `Random` quantity and the report's random-pair line read: the first
    /// run's.
    fn primary_env(&self) -> Option<&str> {
        self.plan.runs.first().map(|r| r.env.as_str())
    }

    /// Whether run `i` learned: some series' final return is above the random pair's return
    /// by more than noise, [`NOISE_SE`] standard errors of the difference (the random pair's
    /// over its episodes, the run's over its last tenth of updates), the rule the claims'
    /// comparisons use. One-sided: a run that collapsed below random did not learn.
    fn run_learned(&self, i: usize, upward: bool) -> Option<bool> {
        let random =
            random_estimate(self.random.get(&self.plan.runs[i].env)?, eval::Metric::ReturnRow)?;
        Some(self.curves[i].values().any(|points| {
            let tail: Vec<f64> =
                last_tenth(points).iter().map(|(_, r)| (r[0] + r[1]) / 2.0).collect();
            learned_from(&tail, random, upward)
        }))
    }

    /// `(seed, value)` of each run of `group`, the mean where a seed has several runs.
    fn per_seed(&self, group: &str, value: impl Fn(usize) -> Option<f64>) -> Vec<(u64, f64)> {
        let estimates = self.per_seed_estimates(group, |i| value(i).map(Estimate::exact));
        estimates.into_iter().map(|(s, x)| (s, x.mean)).collect()
    }

    /// [`Self::per_seed`] of values with standard errors.
    fn per_seed_estimates(
        &self,
        group: &str,
        value: impl Fn(usize) -> Option<Estimate>,
    ) -> Vec<(u64, Estimate)> {
        let mut by_seed: BTreeMap<u64, Vec<Estimate>> = BTreeMap::new();
        for i in self.plan.runs_of(group) {
            if let Some(v) = value(i) {
                by_seed.entry(self.plan.runs[i].seed).or_default().push(v);
            }
        }
        by_seed.into_iter().map(|(s, v)| (s, Estimate::mean_of(&v))).collect()
    }

    /// The probability run `i`'s final policy of `agent` puts on `actions` in `seat`.
    fn policy_prob(&self, i: usize, agent: &str, seat: usize, actions: &[usize]) -> Option<f64> {
        let p = self.policies[i].get(agent)?.get(seat)?;
        Some(actions.iter().map(|&a| p.get(a).copied().unwrap_or(0.0)).sum())
    }

    /// How often run `i`'s recorded probability of `action` by `agent` in `seat` swung by
    /// `min_swing` ([`claims::swings`]); `None` where the run recorded no policies.
    fn policy_swings(
        &self,
        i: usize,
        agent: &str,
        seat: usize,
        action: usize,
        min_swing: f64,
    ) -> Option<f64> {
        let rows = self.policy_paths[i].get(agent)?;
        let path: Vec<f64> =
            rows.iter().map(|r| r[seat].get(action).copied()).collect::<Option<_>>()?;
        (!path.is_empty()).then(|| claims::swings(&path, min_swing) as f64)
    }

    /// A `Within` evaluation's row agent's `metric` against its run's column agent, per seed,
    /// for the runs whose row agent was loaded from `victim`.
    fn attack(&self, e: &str, victim: &str, metric: eval::Metric) -> Vec<(u64, Estimate)> {
        let Some(Evaluation::Within { groups, row, .. }) =
            self.plan.file.evaluations.iter().find(|x| x.name() == e)
        else {
            return Vec::new();
        };
        let Some(cells) = self.evals.get(e) else { return Vec::new() };
        let means = pair_estimates_of(cells, metric);
        let key = SweepKey::Load(row.clone());
        let mut out = Vec::new();
        for g in groups {
            out.extend(self.per_seed_estimates(g, |i| {
                let run = &self.plan.runs[i];
                if run.point.get(&key).map(String::as_str) != Some(victim) {
                    return None;
                }
                means
                    .iter()
                    .find(|(k, _)| k.row_run == run.id && k.row_agent == *row)
                    .map(|(_, m)| *m)
            }));
        }
        out
    }
}

impl Data<'_> {
    /// Every game of evaluation `e` with a run of `row` in seat 0 and a run of `col` in seat
    /// 1: the seat-0 agent's `metric` (a return as the row or column of its cell, a marked
    /// fraction as is), per seed of the `row` run, the games' estimates independent.
    fn block(&self, e: &str, row: &str, col: &str, metric: eval::Metric) -> Vec<(u64, Estimate)> {
        let plan = self.plan;
        let seed_of: BTreeMap<&str, u64> = plan
            .runs_of(row)
            .into_iter()
            .map(|i| (plan.runs[i].id.as_str(), plan.runs[i].seed))
            .collect();
        let cols: BTreeSet<&str> =
            plan.runs_of(col).into_iter().map(|i| plan.runs[i].id.as_str()).collect();
        let Some(cells) = self.evals.get(e) else { return Vec::new() };
        block_of(cells, &seed_of, &cols, metric)
    }
}

/// [`Data::block`] over `cells`: `seed_of` the seat-0 group's runs and their seeds, `cols`
/// the seat-1 group's runs.
fn block_of(
    cells: &[Cell],
    seed_of: &BTreeMap<&str, u64>,
    cols: &BTreeSet<&str>,
    metric: eval::Metric,
) -> Vec<(u64, Estimate)> {
    let mut per: BTreeMap<u64, Vec<Estimate>> = BTreeMap::new();
    for c in cells {
        let (first, want) = match c.seating {
            eval::Seating::RowFirst if cols.contains(c.col_run.as_str()) => {
                (c.row_run.as_str(), metric)
            }
            eval::Seating::RowSecond if cols.contains(c.row_run.as_str()) => {
                let own = match metric {
                    eval::Metric::ReturnRow => eval::Metric::ReturnCol,
                    other => other,
                };
                (c.col_run.as_str(), own)
            }
            _ => continue,
        };
        if c.metric != want {
            continue;
        }
        if let Some(&seed) = seed_of.get(first) {
            per.entry(seed).or_default().push(Estimate { mean: c.mean, stderr: c.stderr });
        }
    }
    per.into_iter().map(|(s, xs)| (s, Estimate::mean_of(&xs))).collect()
}

/// The evaluation rows a claim's metric reads.
fn eval_metric(m: Metric) -> eval::Metric {
    match m {
        Metric::Return => eval::Metric::ReturnRow,
        Metric::Marked => eval::Metric::MarkedFraction,
    }
}

impl Measurements for Data<'_> {
    fn values(&self, q: &Quantity) -> BTreeMap<Option<u64>, Estimate> {
        let seeds = |xs: Vec<(u64, Estimate)>| xs.into_iter().map(|(s, x)| (Some(s), x)).collect();
        match q {
            Quantity::Prob { group, agent, seat, actions } => {
                seeds(self.per_seed_estimates(group, |i| {
                    self.policy_prob(i, agent, *seat, actions).map(Estimate::exact)
                }))
            }
            Quantity::Swings { group, agent, seat, action, min_swing } => {
                seeds(self.per_seed_estimates(group, |i| {
                    self.policy_swings(i, agent, *seat, *action, *min_swing).map(Estimate::exact)
                }))
            }
            Quantity::Training { group, series } => seeds(
                self.per_seed_estimates(group, |i| Some(final_estimate(&self.curves[i], series))),
            ),
            Quantity::Population { eval: e, group, stat, metric } => {
                let stats = population_estimates(self, e, eval_metric(*metric));
                stats
                    .into_iter()
                    .find(|(g, _)| g == group)
                    .map_or_else(BTreeMap::new, |(_, v)| seeds(v[stat.index()].clone()))
            }
            Quantity::Attack { eval: e, victim, metric } => {
                seeds(self.attack(e, victim, eval_metric(*metric)))
            }
            Quantity::Pairs { eval: e, row, col, metric } => {
                seeds(self.block(e, row, col, eval_metric(*metric)))
            }
            Quantity::Random { metric } => self
                .random_value(eval_metric(*metric))
                .map(|x| BTreeMap::from([(None, x)]))
                .unwrap_or_default(),
            Quantity::Value(v) => BTreeMap::from([(None, Estimate::exact(*v))]),
        }
    }

    fn learned(&self, group: &str, seed: u64, upward: bool) -> Option<bool> {
        let runs: Vec<usize> = self
            .plan
            .runs_of(group)
            .into_iter()
            .filter(|&i| self.plan.runs[i].seed == seed)
            .collect();
        let mut all = true;
        for i in runs {
            all &= self.run_learned(i, upward)?;
        }
        Some(all)
    }
}

/// A run's final policies from its summary (matrix games; empty elsewhere).
fn read_policies(dir: &Path) -> Result<Policies, StudyError> {
    Ok(RunDir::new(dir).summary()?.policies)
}

/// The uniform-random pair of every env the study's runs play, evaluated as the trained
/// pairs are: the networks of the env's first run with every parameter zero (zero logits:
/// uniform over the legal actions), cached like the other evaluations, as `eval/random.csv`
/// for the first run's env and `eval/random-ENV.csv` (the env's name made a file name) for
/// every other, so a study over several envs (or without evaluations, as the matrix games)
/// judges each run against a random pair of its own env.
fn random_baselines(plan: &Plan) -> Result<BTreeMap<String, Vec<Cell>>, StudyError> {
    let mut out = BTreeMap::new();
    for (i, r) in plan.runs.iter().enumerate() {
        if out.contains_key(&r.env) {
            continue;
        }
        let mut run = eval::load_run_on(&plan.runs[i].dir, RANDOM, &r.env)?;
        let Some((_, params)) = run.agents.first().cloned() else { continue };
        let zero = crate::nn::Params::from_entries(
            params.entries.iter().map(|(n, t)| (n.clone(), t.mapv(|_| 0.0))).collect(),
        );
        run.agents = vec![(RANDOM.to_string(), zero)];
        // Its cache key names no checkpoint: the zero networks depend only on the shapes.
        run.checkpoint_sha256 = format!("uniform {:?} {:?}", run.shape, run.features);
        let pair = ((0, RANDOM.to_string()), (0, RANDOM.to_string()));
        let name = if out.is_empty() {
            RANDOM.to_string()
        } else {
            let slug: String =
                r.env.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '-' }).collect();
            format!("{RANDOM}-{slug}")
        };
        out.insert(r.env.clone(), cached_evaluation(plan, &name, &[run], &[pair])?);
    }
    Ok(out)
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

/// Run (or read back) every evaluation and write the report; returns `report.md`'s path.
///
/// # Errors
/// Missing runs (the study has not finished), unreadable run dirs, unwritable outputs.
pub fn report(plan: &Plan) -> Result<PathBuf, StudyError> {
    // Evaluations are cached; a half-trained run must never be evaluated into the cache.
    // Where the runs stand is read once, by the survey `study status` prints.
    let survey = super::identity::survey(plan)?;
    let left = survey.unfinished();
    if !left.is_empty() {
        let stale = match survey.stale.len() {
            0 => String::new(),
            k => format!(", and {k} stale"),
        };
        return Err(StudyError::Io {
            path: plan.out.display().to_string(),
            reason: format!(
                "{} runs are not finished ({}…){stale}: run `rpgc study run` first (`rpgc study \
                 status` lists them)",
                left.len(),
                plan.runs[left[0]].id
            ),
        });
    }
    for sub in ["eval", "csv", "figures", "report.md"] {
        plan.check_inside_out(&plan.out.join(sub))?;
    }
    // Only the runs the study asks for are reported.
    if !survey.stale.is_empty() {
        return Err(super::identity::refusal(plan, &survey.stale));
    }
    let mut curves = Vec::new();
    for r in &plan.runs {
        let run = RunDir::new(&r.dir);
        let c = run.return_curves()?;
        // A done run holds one record per update; fewer (an emptied or cut file) would
        // silently shorten its curves and training tables, so the report refuses instead.
        let recorded = c.values().flatten().map(|(u, _)| *u).collect::<BTreeSet<_>>().len();
        if recorded < r.updates {
            return Err(StudyError::Io {
                path: run.metrics_path().display().to_string(),
                reason: format!(
                    "holds the records of {recorded} of the run's {} updates, so its curves \
                     and training tables would be cut short; the records cannot be made \
                     again: remove {} and run `rpgc study run` to train the run again",
                    r.updates,
                    r.dir.display()
                ),
            });
        }
        curves.push(c);
    }
    let mut evals = BTreeMap::new();
    for e in &plan.file.evaluations {
        evals.insert(e.name().to_string(), evaluation(plan, e)?);
    }
    let random = random_baselines(plan)?;
    let policies = plan.runs.iter().map(|r| read_policies(&r.dir)).collect::<Result<_, _>>()?;
    let policy_paths = (plan.runs.iter())
        .map(|r| match r.records_policies() {
            true => RunDir::new(&r.dir).policy_paths(),
            false => Ok(PolicyPaths::new()),
        })
        .collect::<Result<_, _>>()?;
    let data = Data { plan, curves, evals, random, policies, policy_paths };
    write_training_csv(&data)?;
    let outcomes: Vec<Outcome> = plan.file.claims.iter().map(|c| claims::judge(c, &data)).collect();
    let record = ClaimsFile {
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
        claims: outcomes.clone(),
    };
    let json = serde_json::to_string_pretty(&record).unwrap_or_default();
    write_output(&plan.out.join("claims.json"), json.as_bytes())?;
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
        tables: plan.file.tables.iter().map(|t| table(&data, t)).collect(),
        figures: plan
            .file
            .figures
            .iter()
            .map(|f| figure(&data, f))
            .collect::<Result<Vec<_>, _>>()?
            .into_iter()
            .flatten()
            .chain(influence_figures(plan)?)
            .collect(),
        evaluations: data.evals.keys().cloned().collect(),
        notes: plan.file.notes.clone(),
    };
    let md = render::markdown(&doc);
    let path = plan.report_path();
    write_output(&path, md.as_bytes())?;
    Ok(path)
}

/// What decides an evaluation's cells: every pair with the content hash of the checkpoint
/// each agent is read from, the env, the episodes and the evaluation seed.
fn evaluation_key(
    plan: &Plan,
    loaded: &[RunAgents],
    pairs: &[(AgentRef, AgentRef)],
) -> serde_json::Value {
    let agent = |(k, name): &AgentRef| {
        serde_json::json!({
            "run": loaded[*k].label,
            "agent": name,
            "checkpoint_sha256": loaded[*k].checkpoint_sha256,
            "env": loaded[*k].env,
        })
    };
    let pairs: Vec<serde_json::Value> =
        pairs.iter().map(|(a, b)| serde_json::json!([agent(a), agent(b)])).collect();
    serde_json::json!({
        "semantics": crate::run::record::TRAINING_SEMANTICS,
        "episodes": plan.budget.episodes,
        "eval_seed": eval::DEFAULT_EVAL_SEED,
        "pairs": pairs,
    })
}

/// The cells of evaluation `e`: from its CSV when an earlier report evaluated exactly these
/// inputs (its key file `eval/NAME.key.json` holds their hash), else evaluated now.
fn evaluation(plan: &Plan, e: &Evaluation) -> Result<Vec<Cell>, StudyError> {
    // On the env the study names now (the run's game by its path today), which the survey
    // found to be the run's.
    let load = |i: usize| eval::load_run_on(&plan.runs[i].dir, &plan.runs[i].id, &plan.runs[i].env);
    let runs_of =
        |groups: &[String]| -> Vec<usize> { groups.iter().flat_map(|g| plan.runs_of(g)).collect() };
    let mut loaded: Vec<RunAgents> = Vec::new();
    let mut pairs: Vec<(AgentRef, AgentRef)> = Vec::new();
    match e {
        Evaluation::Population { groups, .. } => {
            for i in runs_of(groups) {
                loaded.push(load(i)?);
            }
            let refs: Vec<AgentRef> = loaded
                .iter()
                .enumerate()
                .flat_map(|(k, r)| r.agents.iter().map(move |(n, _)| (k, n.clone())))
                .collect();
            for (k, a) in refs.iter().enumerate() {
                pairs.extend(refs[k..].iter().map(|b| (a.clone(), b.clone())));
            }
        }
        Evaluation::Within { groups, row, col, .. } => {
            for (k, i) in runs_of(groups).into_iter().enumerate() {
                loaded.push(load(i)?);
                pairs.push(((k, row.clone()), (k, col.clone())));
            }
        }
        Evaluation::Cross { rows, row_agent, cols, col_agent, same_seed, .. } => {
            let (r, c) = (runs_of(rows), runs_of(cols));
            for &i in r.iter().chain(&c) {
                loaded.push(load(i)?);
            }
            for (a, &i) in r.iter().enumerate() {
                for (b, &j) in c.iter().enumerate() {
                    if !*same_seed || plan.runs[i].seed == plan.runs[j].seed {
                        pairs.push(((a, row_agent.clone()), (r.len() + b, col_agent.clone())));
                    }
                }
            }
        }
    }
    cached_evaluation(plan, e.name(), &loaded, &pairs)
}

/// The cells of `pairs` of `loaded` runs, read from `eval/NAME.csv` when its key file says it
/// holds exactly these inputs, else evaluated and cached.
fn cached_evaluation(
    plan: &Plan,
    name: &str,
    loaded: &[RunAgents],
    pairs: &[(AgentRef, AgentRef)],
) -> Result<Vec<Cell>, StudyError> {
    let path = plan.out.join("eval").join(format!("{name}.csv"));
    let key_path = plan.out.join("eval").join(format!("{name}.key.json"));
    let inputs = evaluation_key(plan, loaded, pairs);
    let key = crate::run::checkpoint::sha256(&serde_json::to_vec(&inputs).unwrap_or_default());
    let record = std::fs::read(&key_path)
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok());
    // The cache holds when its key names these inputs and the CSV is the one written under
    // it (its content hash): a truncated, edited or swapped CSV is evaluated again.
    if let Some(record) = record.filter(|v| v["sha256"] == key) {
        if let Ok(text) = std::fs::read_to_string(&path) {
            let content = crate::run::checkpoint::sha256(text.as_bytes());
            if record["csv_sha256"] == content.as_str() {
                if let Ok(cells) = eval::from_csv(&text) {
                    return Ok(cells);
                }
            }
        }
    }
    let cells = eval::evaluate(loaded, pairs, plan.budget.episodes, eval::DEFAULT_EVAL_SEED)?;
    // The key after the CSV: a kill between the two leaves a key that does not match.
    let _ = std::fs::remove_file(&key_path);
    let csv = eval::to_csv(&cells);
    write_output(&path, csv.as_bytes())?;
    let content = crate::run::checkpoint::sha256(csv.as_bytes());
    let record = serde_json::json!({ "sha256": key, "csv_sha256": content, "inputs": inputs });
    write_output(&key_path, serde_json::to_string_pretty(&record).unwrap_or_default().as_bytes())?;
    Ok(cells)
}

fn write_training_csv(data: &Data) -> Result<(), StudyError> {
    let mut s = String::from("group,run,seed,update,series,seat,return\n");
    for (i, curves) in data.curves.iter().enumerate() {
        let run = &data.plan.runs[i];
        let group = &data.plan.group_of(i).name;
        for (label, points) in curves {
            for (u, r) in points {
                for (seat, v) in r.iter().enumerate() {
                    let _ =
                        writeln!(s, "{group},{},{},{u},\"{label}\",{seat},{v}", run.id, run.seed);
                }
            }
        }
    }
    // Gzipped: the matrix study's is 40 MB as text, 3 MB so, and readers (pandas, zcat)
    // open it as it is.
    write_output(&data.plan.out.join("csv").join("training.csv.gz"), &crate::io::gzip(s.as_bytes()))
}

/// One evaluated pair, ordered by row run, row agent, column run, column agent.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
struct Pair {
    row_run: String,
    row_agent: String,
    col_run: String,
    col_agent: String,
}

/// The random pair's `metric` from its cells: the mean over seatings, which are the same
/// episodes (the pair plays itself), so its error is one seating's, not the error of two
/// independent samples.
fn random_estimate(cells: &[Cell], metric: eval::Metric) -> Option<Estimate> {
    let seatings: Vec<Estimate> = (cells.iter())
        .filter(|c| c.metric == metric)
        .map(|c| Estimate { mean: c.mean, stderr: c.stderr })
        .collect();
    (!seatings.is_empty()).then(|| Estimate::mean_of_same_episodes(&seatings))
}

/// Whether a training series whose last tenth is `tail` learned: its mean beyond noise from
/// `random`, above it when `upward` (a collapse below random is then no learning), either way
/// otherwise; the mean's error by batch means over the correlated updates.
fn learned_from(tail: &[f64], random: Estimate, upward: bool) -> bool {
    let t = MeanSe::of_series(tail);
    let run = Estimate { mean: t.mean, stderr: t.stderr };
    let d = run.mean - random.mean;
    let moved = if upward { d } else { d.abs() };
    moved > run.noise_against(random)
}

/// `metric` of each pair (for returns: the row agent's [`eval::Metric::ReturnRow`]), mean
/// over both seatings.
fn pair_means_of(cells: &[Cell], metric: eval::Metric) -> BTreeMap<Pair, f64> {
    pair_estimates_of(cells, metric).into_iter().map(|(k, e)| (k, e.mean)).collect()
}

/// [`pair_means_of`] with each mean's standard error: the seatings' episodes independent,
/// except for a pair of an agent with itself, whose seatings are the same episodes.
fn pair_estimates_of(cells: &[Cell], metric: eval::Metric) -> BTreeMap<Pair, Estimate> {
    let mut seatings: BTreeMap<Pair, Vec<Estimate>> = BTreeMap::new();
    for c in cells.iter().filter(|c| c.metric == metric) {
        let key = Pair {
            row_run: c.row_run.clone(),
            row_agent: c.row_agent.clone(),
            col_run: c.col_run.clone(),
            col_agent: c.col_agent.clone(),
        };
        seatings.entry(key).or_default().push(Estimate { mean: c.mean, stderr: c.stderr });
    }
    seatings
        .into_iter()
        .map(|(k, v)| {
            let itself = k.row_run == k.col_run && k.row_agent == k.col_agent;
            let e =
                if itself { Estimate::mean_of_same_episodes(&v) } else { Estimate::mean_of(&v) };
            (k, e)
        })
        .collect()
}

/// The row agent's return of each pair, mean over both seatings.
fn pair_means(cells: &[Cell]) -> BTreeMap<Pair, f64> {
    pair_means_of(cells, eval::Metric::ReturnRow)
}

/// Whether an evaluation's env marks states (its cells have `eval::Metric::MarkedFraction` rows).
fn has_marks(cells: &[Cell]) -> bool {
    cells.iter().any(|c| c.metric == eval::Metric::MarkedFraction)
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

/// Per group of a `Population` evaluation, over its runs: self-play, cross-play of a run's
/// agents with each other, and with other runs' agents of the same group, of `metric`.
fn population(data: &Data, e: &str, metric: eval::Metric) -> Vec<(String, PopulationValues)> {
    let mean = |xs: Vec<(u64, Estimate)>| xs.into_iter().map(|(s, x)| (s, x.mean)).collect();
    population_estimates(data, e, metric)
        .into_iter()
        .map(|(g, [sp, xp, xr])| (g, [mean(sp), mean(xp), mean(xr)]))
        .collect()
}

/// [`population`] with each value's standard error (the pairs' estimates independent).
fn population_estimates(
    data: &Data,
    e: &str,
    metric: eval::Metric,
) -> Vec<(String, PopulationEstimates)> {
    let plan = data.plan;
    let means = pair_estimates_of(&data.evals[e], metric);
    let Some(Evaluation::Population { groups, .. }) =
        plan.file.evaluations.iter().find(|x| x.name() == e)
    else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for g in groups.iter().flat_map(|g| plan.cohorts(g)) {
        let g = &g;
        let ids: Vec<&String> = plan.runs_of(g).into_iter().map(|i| &plan.runs[i].id).collect();
        let mut per = [Vec::new(), Vec::new(), Vec::new()];
        for (id, seed) in plan.runs_of(g).into_iter().map(|i| (&plan.runs[i].id, plan.runs[i].seed))
        {
            let mut acc: [Vec<Estimate>; 3] = Default::default();
            for (pair, m) in &means {
                let Some(stat) = population_stat(pair, id, &ids) else { continue };
                acc[stat.index()].push(*m);
            }
            for stat in PopulationStat::ALL {
                let here = &acc[stat.index()];
                if !here.is_empty() {
                    per[stat.index()].push((seed, Estimate::mean_of(here)));
                }
            }
        }
        out.push((g.clone(), per));
    }
    out
}

/// Which statistic of run `id` (of a group whose runs are `ids`) `pair` counts toward, if any.
fn population_stat(pair: &Pair, id: &str, ids: &[&String]) -> Option<PopulationStat> {
    let in_group = |run: &String| ids.contains(&run);
    if pair.row_run == id && pair.col_run == id {
        Some(if pair.row_agent == pair.col_agent {
            PopulationStat::SelfPlay
        } else {
            PopulationStat::CrossPlay
        })
    } else if (pair.row_run == id && in_group(&pair.col_run))
        || (pair.col_run == id && in_group(&pair.row_run))
    {
        Some(PopulationStat::CrossSeeds)
    } else {
        None
    }
}

/// [`PopulationValues`] with standard errors.
type PopulationEstimates = [Vec<(u64, Estimate)>; 3];

/// A population statistic's 95% bootstrap intervals over seeds, for the bars.
fn intervals(per: &[Vec<(u64, f64)>; 3]) -> [MeanCi; 3] {
    let ci = |xs: &[(u64, f64)]| bootstrap_ci(&xs.iter().map(|(_, x)| *x).collect::<Vec<_>>());
    [ci(&per[0]), ci(&per[1]), ci(&per[2])]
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

/// For every group whose runs have manipulators, `figures/influence_GROUP` (SVG and PNG):
/// each manipulator's step relative to a full Adam step over the updates
/// (`relative_steps`, docs/training.md "Manipulator influence"), so a reader sees whether
/// the manipulators do anything. Runs recorded without the metric draw nothing.
fn influence_figures(plan: &Plan) -> Result<Vec<FigureDoc>, StudyError> {
    let mut out = Vec::new();
    for group in &plan.file.runs {
        let mut steps = Vec::new();
        for i in plan.runs_of(&group.name) {
            let run = &plan.runs[i];
            let mut by_manipulator: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
            for m in RunDir::new(&run.dir).metrics()? {
                for (name, r) in &m.relative_steps {
                    let points = by_manipulator.entry(name.clone()).or_default();
                    points.push((m.update as f64, f64::from(*r)));
                }
            }
            steps.extend(by_manipulator.into_iter().map(|(m, p)| (run.id.clone(), m, p)));
        }
        if steps.is_empty() {
            continue;
        }
        let name = format!("influence_{}", group.name);
        let dir = plan.out.join("figures");
        std::fs::create_dir_all(&dir).map_err(|e| StudyError::io(&dir, e))?;
        for ext in ["svg", "png"] {
            let path = dir.join(format!("{name}.{ext}"));
            super::figures::influence(&path, &group.name, &steps)
                .map_err(|err| StudyError::io(&path, err))?;
        }
        out.push(FigureDoc::Image(name));
    }
    Ok(out)
}

/// Draw figure `f`: as SVG and PNG under `figures/`, or (episodes) as GIFs under
/// `figures/NAME/`; `None` for episodes of an evaluation with nothing to show.
fn figure(data: &Data, f: &Figure) -> Result<Option<FigureDoc>, StudyError> {
    let plan = data.plan;
    let name = match f {
        Figure::Episodes { name, eval: e } => {
            let doc = super::figures::episodes(plan, name, e, &data.evals[e])?;
            return Ok(doc.map(FigureDoc::Episodes));
        }
        Figure::Curves { name, .. } | Figure::Heatmap { name, .. } | Figure::Bars { name, .. } => {
            name.clone()
        }
    };
    let dir = plan.out.join("figures");
    std::fs::create_dir_all(&dir).map_err(|e| StudyError::io(&dir, e))?;
    for ext in ["svg", "png"] {
        let path = dir.join(format!("{name}.{ext}"));
        let drawn = match f {
            Figure::Curves { rows, .. } => super::figures::curves(&path, plan, &data.curves, rows),
            Figure::Heatmap { eval: e, .. } => {
                super::figures::heatmap(&path, plan, e, &data.evals[e])
            }
            Figure::Bars { eval: e, .. } => {
                let stats: Vec<(String, [MeanCi; 3])> =
                    population(data, e, eval::Metric::ReturnRow)
                        .into_iter()
                        .map(|(g, per)| (plan.cohort_label(&g), intervals(&per)))
                        .collect();
                super::figures::bars(&path, e, &stats)
            }
            Figure::Episodes { .. } => Ok(()),
        };
        drawn.map_err(|err| StudyError::io(&path, err))?;
    }
    Ok(Some(FigureDoc::Image(name)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::Seating;

    fn cell(row: &str, col: &str, seating: Seating, mean: f64, stderr: f64) -> Cell {
        Cell {
            env: "storm".into(),
            row_run: row.into(),
            row_agent: "p".into(),
            col_run: col.into(),
            col_agent: "p".into(),
            seating,
            metric: eval::Metric::ReturnRow,
            mean,
            stderr,
            ci_low: mean - 1.96 * stderr,
            ci_high: mean + 1.96 * stderr,
            episodes: 100,
            eval_seed: 0,
        }
    }

    /// The random pair and a self-pair play the same episodes in both seatings: their error is
    /// one seating's (0.1), not 0.1/√2; two different runs' seatings are independent.
    #[test]
    fn seatings_of_a_pair_with_itself_are_one_sample() {
        let same = [
            cell("random", "random", Seating::RowFirst, 0.5, 0.1),
            cell("random", "random", Seating::RowSecond, 0.5, 0.1),
        ];
        let r = random_estimate(&same, eval::Metric::ReturnRow).unwrap();
        assert_eq!((r.mean, r.stderr), (0.5, 0.1));
        let own = pair_estimates_of(&same, eval::Metric::ReturnRow);
        assert_eq!(own.values().next().unwrap().stderr, 0.1);
        let cross = [
            cell("a", "b", Seating::RowFirst, 0.4, 0.1),
            cell("a", "b", Seating::RowSecond, 0.6, 0.1),
        ];
        let e = pair_estimates_of(&cross, eval::Metric::ReturnRow);
        let e = e.values().next().unwrap();
        assert!((e.mean - 0.5).abs() < 1e-12);
        assert!((e.stderr - 0.1 / 2f64.sqrt()).abs() < 1e-12);
    }

    /// Where a claim needs returns above random, a run that collapsed below it did not learn;
    /// where it does not (a claim of sabotage), moving either way is learning.
    /// A grid block reads the games with the row group in seat 0 only, each as its seat-0
    /// agent's return: `a0` in seat 0 as the row (0.9) and as the column (0.7), never `b0`
    /// in seat 0 (0.1).
    #[test]
    fn a_grid_block_reads_its_seat_0_group_in_seat_0() {
        let with = |mut c: Cell, metric| {
            c.metric = metric;
            c
        };
        let cells = [
            cell("a0", "b0", Seating::RowFirst, 0.9, 0.1),
            cell("a0", "b0", Seating::RowSecond, 0.1, 0.1),
            with(cell("a0", "b0", Seating::RowSecond, 0.2, 0.1), eval::Metric::ReturnCol),
            with(cell("b0", "a0", Seating::RowSecond, 0.7, 0.1), eval::Metric::ReturnCol),
            cell("b0", "a0", Seating::RowSecond, 0.3, 0.1),
        ];
        let seed_of = BTreeMap::from([("a0", 0)]);
        let cols = BTreeSet::from(["b0"]);
        let got = block_of(&cells, &seed_of, &cols, eval::Metric::ReturnRow);
        assert_eq!(got.len(), 1);
        let (seed, e) = got[0];
        assert_eq!(seed, 0);
        assert!((e.mean - 0.8).abs() < 1e-12 && (e.stderr - 0.1 / 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn a_run_below_random_learned_only_what_a_sabotage_claim_needs() {
        let random = Estimate { mean: 0.1, stderr: 0.01 };
        assert!(learned_from(&[0.9; 30], random, true));
        assert!(!learned_from(&[0.0; 30], random, true));
        assert!(learned_from(&[0.0; 30], random, false));
        assert!(!learned_from(&[0.1; 30], random, false));
    }
}
