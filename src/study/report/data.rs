//! What a report is computed from, once evaluated ([`super::measure`]): every run's training
//! curves, every evaluation's cells, the random pairs', the final and recorded policies, the
//! manipulators' steps and the played episodes; and the readings of them that tables, claims
//! and figures share (per-seed values, pair means, population statistics, learning). Nothing
//! here reads or writes a file.

use std::collections::{BTreeMap, BTreeSet};

use super::super::claims::{self, Estimate, Measurements, Metric, PopulationStat, Quantity};
use super::super::figures::PlayedEpisodes;
use super::super::file::{Evaluation, Series, SweepKey};
use super::super::plan::Plan;
use super::doc::PopulationValues;
use crate::eval::stats::{bootstrap_ci, MeanCi, MeanSe};
use crate::eval::{self, Cell};
use crate::run::{PolicyPaths, ReturnCurves};

pub(crate) type Curves = ReturnCurves;

/// The final value of a series: the mean over the last tenth of the updates (at least one).
pub(crate) fn final_value(curves: &Curves, s: &Series) -> f64 {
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

/// Everything the report is built from, each per run indexed as `plan.runs`.
pub(crate) struct Data<'a> {
    /// The study as planned at its budget.
    pub(crate) plan: &'a Plan,
    /// Each run's returns per update and rollout group.
    pub(crate) curves: Vec<Curves>,
    /// Each evaluation's cells, by its name.
    pub(crate) evals: BTreeMap<String, Vec<Cell>>,
    /// The uniform-random pair's cells of each env the study's runs play.
    pub(crate) random: BTreeMap<String, Vec<Cell>>,
    /// Per env, the reward-shaping factor the random pair's shaped returns
    /// ([`eval::Metric::ReturnShapedRow`]) are counted with (0: none are).
    pub(crate) random_shaping: BTreeMap<String, f32>,
    /// Each run's reward-shaping factor: what its training returns count beyond the game's
    /// reward (Overcooked's dense rewards; 0 elsewhere).
    pub(crate) shaping: Vec<f32>,
    /// Each run's final policies (matrix games; empty elsewhere), read once.
    pub(crate) policies: Vec<Policies>,
    /// Each run's policies over training (runs with `record_policies`; empty elsewhere).
    pub(crate) policy_paths: Vec<PolicyPaths>,
    /// Each run's manipulators' steps against a full Adam step: manipulator → `(update,
    /// relative step)` (empty for runs without manipulators or recorded without the metric).
    pub(crate) relative_steps: Vec<RelativeSteps>,
    /// The episodes chosen for each `Episodes` figure, by the figure's name (absent where its
    /// evaluation has no pair of one seed to show).
    pub(crate) episodes: BTreeMap<String, PlayedEpisodes>,
    /// The runs read before they finished, at their latest checkpoint (a partial report;
    /// none in a finished one).
    pub(crate) unfinished: Vec<super::UnfinishedRun>,
}

/// A run's final policies: agent → seat → action probabilities.
pub(crate) type Policies = BTreeMap<String, [Vec<f64>; 2]>;

/// One run's manipulators' relative steps: manipulator → `(update, step)` per update.
pub(crate) type RelativeSteps = BTreeMap<String, Vec<(f64, f64)>>;

impl Data<'_> {
    /// The random pair's `metric`: the mean over seatings, with its standard error (the
    /// seatings of a pair that plays itself are the same episodes: one sample, not two).
    pub(crate) fn random_value(&self, metric: eval::Metric) -> Option<Estimate> {
        self.random_value_on(None, metric)
    }

    /// The random pair's `metric` on `env` (the primary env's where `None`).
    pub(crate) fn random_value_on(
        &self,
        env: Option<&str>,
        metric: eval::Metric,
    ) -> Option<Estimate> {
        random_estimate(self.random.get(env.or_else(|| self.primary_env())?)?, metric)
    }

    /// The env the report's random-pair line reads, and a claim's `Random` quantity where it
    /// names none (a study of one env): the first run's.
    pub(crate) fn primary_env(&self) -> Option<&str> {
        self.plan.runs.first().map(|r| r.env.as_str())
    }

    /// Whether run `i` learned: some series' final return is above the random pair's return
    /// by more than noise, [`NOISE_SE`] standard errors of the difference (the random pair's
    /// over its episodes, the run's over its last tenth of updates), the rule the claims'
    /// comparisons use. One-sided: a run that collapsed below random did not learn. A run
    /// that trained with reward shaping counts it in its training returns, so it is judged
    /// against the random pair's returns counted with the same shaping; unknown (`None`)
    /// where the random pair's were counted with another factor.
    fn run_learned(&self, i: usize, upward: bool) -> Option<bool> {
        let env = &self.plan.runs[i].env;
        let metric = match self.shaping[i] {
            0.0 => eval::Metric::ReturnRow,
            f if self.random_shaping.get(env) == Some(&f) => eval::Metric::ReturnShapedRow,
            _ => return None,
        };
        let random = random_estimate(self.random.get(env)?, metric)?;
        Some(self.curves[i].values().any(|points| {
            let tail: Vec<f64> =
                last_tenth(points).iter().map(|(_, r)| (r[0] + r[1]) / 2.0).collect();
            learned_from(&tail, random, upward)
        }))
    }

    /// `(seed, value)` of each run of `group`, the mean where a seed has several runs.
    pub(crate) fn per_seed(
        &self,
        group: &str,
        value: impl Fn(usize) -> Option<f64>,
    ) -> Vec<(u64, f64)> {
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
            Quantity::Random { metric, env } => self
                .random_value_on(env.as_deref(), eval_metric(*metric))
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

/// One evaluated pair, ordered by row run, row agent, column run, column agent.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) struct Pair {
    pub(crate) row_run: String,
    pub(crate) row_agent: String,
    pub(crate) col_run: String,
    pub(crate) col_agent: String,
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
pub(crate) fn pair_means(cells: &[Cell]) -> BTreeMap<Pair, f64> {
    pair_means_of(cells, eval::Metric::ReturnRow)
}

/// Whether an evaluation's env marks states (its cells have `eval::Metric::MarkedFraction` rows).
pub(crate) fn has_marks(cells: &[Cell]) -> bool {
    cells.iter().any(|c| c.metric == eval::Metric::MarkedFraction)
}

/// Per group of a `Population` evaluation, over its runs: self-play, cross-play of a run's
/// agents with each other, and with other runs' agents of the same group, of `metric`.
pub(crate) fn population(
    data: &Data,
    e: &str,
    metric: eval::Metric,
) -> Vec<(String, PopulationValues)> {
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
pub(crate) fn intervals(per: &[Vec<(u64, f64)>; 3]) -> [MeanCi; 3] {
    let ci = |xs: &[(u64, f64)]| bootstrap_ci(&xs.iter().map(|(_, x)| *x).collect::<Vec<_>>());
    [ci(&per[0]), ci(&per[1]), ci(&per[2])]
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
