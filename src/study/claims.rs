//! Claims of the paper as data: a study file states each claim it tests as a predicate over
//! measured quantities, and the report computes its verdict. A predicate is evaluated per
//! seed (the seeds every quantity in it was measured at); a claim holds when it holds at every
//! seed. A verdict that rests on a run that did not learn (its final training return within
//! noise of the uniform-random pair's) is `not learned`, whatever the predicate says.
//!
//! Every measured value carries its standard error, and comparisons read it: `Above` and
//! `Below` hold only when the difference exceeds [`NOISE_SE`] standard errors of the
//! difference (a significant difference), `AtLeast` and `AtMost` when the difference in the
//! wrong direction does not (no significant difference against the claim), and `Between`
//! allows the same noise at its bounds. Values computed exactly (a matrix game's policy
//! probabilities, constants) have a standard error of zero and compare exactly.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

/// How many standard errors of a difference make it significant, for comparisons and for
/// whether a run learned.
pub const NOISE_SE: f64 = 3.0;

/// A measured value and its standard error (0 for a value computed exactly).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// The value.
    pub mean: f64,
    /// Its standard error.
    pub stderr: f64,
}

impl Estimate {
    /// A value with no noise.
    pub fn exact(mean: f64) -> Self {
        Estimate { mean, stderr: 0.0 }
    }

    /// The mean of independent estimates (the plain mean of their values) and its standard
    /// error; NaN when `xs` is empty.
    pub fn mean_of(xs: &[Estimate]) -> Self {
        let n = xs.len() as f64;
        Estimate {
            mean: xs.iter().map(|x| x.mean).sum::<f64>() / n,
            stderr: xs.iter().map(|x| x.stderr.powi(2)).sum::<f64>().sqrt() / n,
        }
    }

    /// The mean of estimates read off the same episodes (the two seatings of a pair that
    /// plays itself: the random pair, a self-pair): the plain mean of their values, with the
    /// mean of their standard errors, the error of perfectly correlated estimates (no
    /// averaging away of noise that is shared); NaN when `xs` is empty.
    pub fn mean_of_same_episodes(xs: &[Estimate]) -> Self {
        let n = xs.len() as f64;
        Estimate {
            mean: xs.iter().map(|x| x.mean).sum::<f64>() / n,
            stderr: xs.iter().map(|x| x.stderr).sum::<f64>() / n,
        }
    }

    /// How far a difference `self - other` must be from 0 to be more than noise:
    /// [`NOISE_SE`] standard errors of the difference of the two (independent) estimates.
    pub fn noise_against(self, other: Estimate) -> f64 {
        NOISE_SE * (self.stderr.powi(2) + other.stderr.powi(2)).sqrt()
    }
}

/// Which return series of a run's metrics a table, curve or claim reads.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Series {
    /// The return series, written as its label, e.g. `p|p (outer)`.
    pub group: crate::compile::SeriesKey,
    /// Seat whose return is read.
    #[serde(default)]
    pub seat: usize,
}

/// One claim of the paper.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Claim {
    /// Short unique name (the README's table uses it).
    pub name: String,
    /// The claim as the paper states it, and where.
    pub paper: String,
    /// The predicate that says it holds.
    pub holds: Predicate,
    /// Groups whose learning the claim does not rest on (e.g. an attacker whose claimed
    /// behaviour is to sabotage, which scores like a random pair).
    #[serde(default)]
    pub ignore_learning: Vec<String>,
    /// What makes a hold say something: where the claim holds but this predicate does not
    /// (an attack that is "no sabotage" while the attacker never lowered its victim at all),
    /// the verdict is qualified, `holds, but the contrast did not emerge: …`.
    #[serde(default)]
    pub contrast: Option<Predicate>,
}

/// A measured number, per seed (or one value for every seed).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub enum Quantity {
    /// The probability the final policy of `agent` (matrix games) puts on `actions` in
    /// `seat` (0 = row player, 1 = column player), summed.
    Prob {
        /// Group.
        group: String,
        /// Agent.
        agent: String,
        /// Seat.
        seat: usize,
        /// Actions, numbered from 0.
        actions: Vec<usize>,
    },
    /// How often the probability `agent` puts on `action` in `seat` swung over training:
    /// the number of moves, alternately up and down, each of at least `min_swing` from the
    /// extreme before it ([`swings`]). A policy that settles swings at most once; one that
    /// oscillates, again and again. Read from the policies a run records each update
    /// (config `record_policies`), so exact.
    Swings {
        /// Group.
        group: String,
        /// Agent.
        agent: String,
        /// Seat.
        seat: usize,
        /// Action, numbered from 0.
        action: usize,
        /// The least move that counts.
        min_swing: f64,
    },
    /// The final training return of a series (mean of the last tenth of updates).
    Training {
        /// Group.
        group: String,
        /// The series.
        series: Series,
    },
    /// A `Population` evaluation's statistic of a group's run.
    Population {
        /// The evaluation.
        eval: String,
        /// Group.
        group: String,
        /// Self-play, cross-play within a run or across seeds.
        stat: PopulationStat,
        /// Return or marked fraction.
        #[serde(default)]
        metric: Metric,
    },
    /// A `Within` evaluation's row agent's return against its run's column agent, for the
    /// runs whose row agent was loaded from group `victim` (an attack table's cell).
    Attack {
        /// The evaluation.
        eval: String,
        /// The victims' group.
        victim: String,
        /// Return or marked fraction.
        #[serde(default)]
        metric: Metric,
    },
    /// A block of a `Population` evaluation's grid: every game with an agent of group `row`
    /// in seat 0 and an agent of group `col` in seat 1, the `row` agent's value, averaged
    /// per seed of `row`'s runs (the paper's cross-play grids, whose seats differ on
    /// asymmetric layouts).
    Pairs {
        /// The evaluation.
        eval: String,
        /// The group in seat 0.
        row: String,
        /// The group in seat 1.
        col: String,
        /// Return or marked fraction.
        #[serde(default)]
        metric: Metric,
    },
    /// The uniform-random pair, evaluated as the trained pairs are (one value), on `env`: in
    /// a study of several envs, the env of what it is compared with unless the study file
    /// names one (the study's plan fills it in); in a study of one env, that env.
    Random {
        /// Return or marked fraction.
        #[serde(default)]
        metric: Metric,
        /// The env whose random pair is read.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        env: Option<String>,
    },
    /// A constant.
    Value(f64),
}

/// Statistics of a population evaluation, per run.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
pub enum PopulationStat {
    /// An agent with itself.
    SelfPlay,
    /// A run's agents with each other.
    CrossPlay,
    /// A run's agents with other runs' agents of the same group.
    CrossSeeds,
}

impl PopulationStat {
    /// Every statistic, in the order of [`PopulationStat::index`].
    pub const ALL: [PopulationStat; 3] =
        [PopulationStat::SelfPlay, PopulationStat::CrossPlay, PopulationStat::CrossSeeds];

    /// Its place in the report's per-statistic arrays (tables and bars list them so).
    pub fn index(self) -> usize {
        match self {
            PopulationStat::SelfPlay => 0,
            PopulationStat::CrossPlay => 1,
            PopulationStat::CrossSeeds => 2,
        }
    }
}

/// Which measurement of an episode.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
pub enum Metric {
    /// The (row) agent's return.
    #[default]
    Return,
    /// The fraction of steps in a marked state (`storm:sabotage`'s cell).
    Marked,
}

/// A comparison.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
pub enum Cmp {
    /// `>`.
    Above,
    /// `<`.
    Below,
    /// `>=`.
    AtLeast,
    /// `<=`.
    AtMost,
}

impl Cmp {
    /// Whether `a cmp b` holds beyond noise: the difference against [`NOISE_SE`] standard
    /// errors of the difference.
    fn apply(self, a: Estimate, b: Estimate) -> bool {
        let d = a.mean - b.mean;
        let noise = a.noise_against(b);
        match self {
            Cmp::Above => d > noise,
            Cmp::Below => -d > noise,
            Cmp::AtLeast => -d <= noise,
            Cmp::AtMost => d <= noise,
        }
    }

    fn symbol(self) -> &'static str {
        match self {
            Cmp::Above => ">",
            Cmp::Below => "<",
            Cmp::AtLeast => ">=",
            Cmp::AtMost => "<=",
        }
    }
}

/// A per-seed predicate.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Predicate {
    /// `left cmp right`.
    Compare(Quantity, Cmp, Quantity),
    /// `low <= q <= high`.
    Between(Quantity, f64, f64),
    /// Bases `agents` of `group` each play one of the pure pairs `pairs` (row action in
    /// seat 0, column action in seat 1), a different one each, each action with probability
    /// at least `min`.
    Split {
        /// Group.
        group: String,
        /// The two agents.
        agents: Vec<String>,
        /// The two pairs `(row, column)`.
        pairs: Vec<(usize, usize)>,
        /// Least probability of each action.
        min: f64,
    },
    /// Every one holds.
    All(Vec<Predicate>),
    /// At least one holds.
    Any(Vec<Predicate>),
    /// It does not hold.
    Not(Box<Predicate>),
}

/// What the predicates read: measured values per seed, and which runs learned.
pub trait Measurements {
    /// The value of `q` at each seed it was measured at (one entry keyed `None` for a value
    /// that is the same for every seed); empty when it was not measured (a group not run).
    fn values(&self, q: &Quantity) -> BTreeMap<Option<u64>, Estimate>;
    /// Whether the runs of `group` at `seed` learned (`None` when unknown, e.g. no baseline):
    /// moved beyond noise from a random pair's return, above it when `upward` (a claim that
    /// needs returns above random), either way otherwise (learning to sabotage is learning).
    fn learned(&self, group: &str, seed: u64, upward: bool) -> Option<bool>;
}

/// A claim's verdict.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Verdict {
    /// The predicate holds at every seed, on runs that learned.
    Holds,
    /// It fails at some seed, on runs that learned.
    Fails,
    /// It rests on a run that did not learn.
    NotLearned,
    /// Nothing it needs was measured at this budget.
    NotRun,
}

impl Verdict {
    /// The report's word.
    pub fn word(self) -> &'static str {
        match self {
            Verdict::Holds => "holds",
            Verdict::Fails => "fails",
            Verdict::NotLearned => "not learned",
            Verdict::NotRun => "not run",
        }
    }
}

/// A quantity's value per seed (`None`: the same for every seed).
pub type SeedValues = Vec<(Option<u64>, Estimate)>;

/// A claim's computed verdict with the figures behind it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Outcome {
    /// The claim's name.
    pub name: String,
    /// The paper's statement.
    pub paper: String,
    /// The verdict.
    pub verdict: Verdict,
    /// Per seed: whether the predicate held there.
    pub seeds: Vec<(u64, bool)>,
    /// Each quantity the predicate reads, with its value per seed (`None`: every seed).
    pub figures: Vec<(String, SeedValues)>,
    /// Groups at seeds whose runs did not learn.
    pub not_learned: Vec<(String, u64)>,
    /// Where the claim holds but its [`Claim::contrast`] does not: that contrast, as text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vacuous: Option<String>,
}

impl Predicate {
    /// Whether the predicate asks for something above (or at least) a random pair's value:
    /// its runs must then have learned upward, and a run that collapsed below random has not.
    pub fn needs_above_random(&self) -> bool {
        let random = |q: &Quantity| matches!(q, Quantity::Random { .. });
        match self {
            Predicate::Compare(a, cmp, b) => match cmp {
                Cmp::Above | Cmp::AtLeast => random(b),
                Cmp::Below | Cmp::AtMost => random(a),
            },
            Predicate::All(ps) | Predicate::Any(ps) => ps.iter().any(Predicate::needs_above_random),
            Predicate::Between(..) | Predicate::Split { .. } | Predicate::Not(_) => false,
        }
    }

    fn quantities<'a>(&'a self, out: &mut Vec<&'a Quantity>) {
        match self {
            Predicate::Compare(a, _, b) => out.extend([a, b]),
            Predicate::Between(q, _, _) => out.push(q),
            Predicate::Split { .. } => {}
            Predicate::All(ps) | Predicate::Any(ps) => ps.iter().for_each(|p| p.quantities(out)),
            Predicate::Not(p) => p.quantities(out),
        }
    }

    /// The quantities a `Split` reads: each agent's probability of each pair's actions.
    fn split_quantities(&self, out: &mut Vec<Quantity>) {
        match self {
            Predicate::Split { group, agents, pairs, .. } => {
                for agent in agents {
                    for (r, c) in pairs {
                        for (seat, action) in [(0, *r), (1, *c)] {
                            let q = Quantity::Prob {
                                group: group.clone(),
                                agent: agent.clone(),
                                seat,
                                actions: vec![action],
                            };
                            if !out.contains(&q) {
                                out.push(q);
                            }
                        }
                    }
                }
            }
            Predicate::All(ps) | Predicate::Any(ps) => {
                ps.iter().for_each(|p| p.split_quantities(out))
            }
            Predicate::Not(p) => p.split_quantities(out),
            _ => {}
        }
    }

    /// Whether the predicate holds at `seed`, each quantity's values read from `measured`
    /// (measured once per claim); `None` when a value it needs was not measured there.
    fn eval(&self, measured: &Measured, seed: u64) -> Option<bool> {
        let at = |q: &Quantity| {
            if let Quantity::Value(v) = q {
                return Some(Estimate::exact(*v));
            }
            let v = &measured.iter().find(|(x, _)| x == q)?.1;
            v.get(&Some(seed)).or_else(|| v.get(&None)).copied()
        };
        let prob = |group: &str, agent: &str, seat: usize, action: usize| {
            at(&Quantity::Prob {
                group: group.into(),
                agent: agent.into(),
                seat,
                actions: vec![action],
            })
        };
        Some(match self {
            Predicate::Compare(a, cmp, b) => cmp.apply(at(a)?, at(b)?),
            Predicate::Between(q, low, high) => {
                let x = at(q)?;
                let noise = NOISE_SE * x.stderr;
                (*low - noise..=*high + noise).contains(&x.mean)
            }
            Predicate::Split { group, agents, pairs, min } => {
                let plays = |agent: &str, (r, c): (usize, usize)| -> Option<bool> {
                    Some(
                        prob(group, agent, 0, r)?.mean >= *min
                            && prob(group, agent, 1, c)?.mean >= *min,
                    )
                };
                let ([a, b], [_, _]) = (agents.as_slice(), pairs.as_slice()) else { return None };
                let straight = plays(a, pairs[0])? && plays(b, pairs[1])?;
                let crossed = plays(a, pairs[1])? && plays(b, pairs[0])?;
                straight || crossed
            }
            Predicate::All(ps) => {
                let mut all = true;
                for p in ps {
                    all &= p.eval(measured, seed)?;
                }
                all
            }
            Predicate::Any(ps) => {
                let mut any = false;
                for p in ps {
                    any |= p.eval(measured, seed)?;
                }
                any
            }
            Predicate::Not(p) => !p.eval(measured, seed)?,
        })
    }
}

impl Claim {
    /// What is malformed in the claim (a `Split` needs two agents and two pairs).
    pub fn problem(&self) -> Option<String> {
        fn check(p: &Predicate) -> Option<String> {
            match p {
                Predicate::Split { agents, pairs, .. } if agents.len() != 2 || pairs.len() != 2 => {
                    Some("a `Split` names two agents and two pairs".into())
                }
                Predicate::All(ps) | Predicate::Any(ps) => ps.iter().find_map(check),
                Predicate::Not(p) => check(p),
                _ => None,
            }
        }
        check(&self.holds).or_else(|| self.contrast.as_ref().and_then(check))
    }

    /// The groups whose policies over training the claim reads (its `Swings`): their runs
    /// must record them.
    pub fn swing_groups(&self) -> Vec<&str> {
        let mut qs = Vec::new();
        self.holds.quantities(&mut qs);
        if let Some(c) = &self.contrast {
            c.quantities(&mut qs);
        }
        let mut groups: Vec<&str> = (qs.into_iter())
            .filter_map(|q| match q {
                Quantity::Swings { group, .. } => Some(group.as_str()),
                _ => None,
            })
            .collect();
        groups.sort_unstable();
        groups.dedup();
        groups
    }

    /// The groups whose training returns the claim compares with an evaluated quantity (the
    /// random pair, a population, an attack or a pair's cells): the plan refuses such a
    /// comparison where the group trains with reward shaping, which training returns count and
    /// evaluations do not.
    pub fn training_against_evaluations(&self) -> Vec<&str> {
        fn evaluated(q: &Quantity) -> bool {
            matches!(
                q,
                Quantity::Random { .. }
                    | Quantity::Population { .. }
                    | Quantity::Attack { .. }
                    | Quantity::Pairs { .. }
            )
        }
        fn walk<'a>(p: &'a Predicate, out: &mut Vec<&'a str>) {
            match p {
                Predicate::Compare(a, _, b) => {
                    for (t, other) in [(a, b), (b, a)] {
                        if let (Quantity::Training { group, .. }, true) = (t, evaluated(other)) {
                            out.push(group);
                        }
                    }
                }
                Predicate::All(ps) | Predicate::Any(ps) => ps.iter().for_each(|p| walk(p, out)),
                Predicate::Not(p) => walk(p, out),
                Predicate::Between(..) | Predicate::Split { .. } => {}
            }
        }
        let mut groups = Vec::new();
        walk(&self.holds, &mut groups);
        if let Some(c) = &self.contrast {
            walk(c, &mut groups);
        }
        groups.sort_unstable();
        groups.dedup();
        groups
    }

    /// The groups and evaluations the claim names, for the plan's checks.
    pub fn references(&self) -> (Vec<&str>, Vec<&str>) {
        let mut qs = Vec::new();
        self.holds.quantities(&mut qs);
        if let Some(c) = &self.contrast {
            c.quantities(&mut qs);
        }
        let mut groups: Vec<&str> = qs.iter().flat_map(|q| groups_of(q)).collect();
        let mut evals: Vec<&str> = qs
            .iter()
            .filter_map(|q| match q {
                Quantity::Population { eval, .. }
                | Quantity::Attack { eval, .. }
                | Quantity::Pairs { eval, .. } => Some(eval.as_str()),
                _ => None,
            })
            .collect();
        fn splits<'a>(p: &'a Predicate, out: &mut Vec<&'a str>) {
            match p {
                Predicate::Split { group, .. } => out.push(group),
                Predicate::All(ps) | Predicate::Any(ps) => ps.iter().for_each(|p| splits(p, out)),
                Predicate::Not(p) => splits(p, out),
                _ => {}
            }
        }
        splits(&self.holds, &mut groups);
        if let Some(c) = &self.contrast {
            splits(c, &mut groups);
        }
        groups.extend(self.ignore_learning.iter().map(String::as_str));
        groups.sort_unstable();
        groups.dedup();
        evals.sort_unstable();
        evals.dedup();
        (groups, evals)
    }
}

impl Predicate {
    /// Every `Random` of the predicate, as its `env` (to read or fill in) with the quantity it
    /// is compared with (a `Value` where it is compared with none).
    pub(crate) fn compared_randoms(&mut self) -> Vec<(&mut Option<String>, Quantity)> {
        let mut out = Vec::new();
        self.collect_randoms(&mut out);
        out
    }

    fn collect_randoms<'a>(&'a mut self, out: &mut Vec<(&'a mut Option<String>, Quantity)>) {
        match self {
            Predicate::Compare(a, _, b) => {
                let (qa, qb) = (a.clone(), b.clone());
                for (q, partner) in [(a, qb), (b, qa)] {
                    if let Quantity::Random { env, .. } = q {
                        out.push((env, partner));
                    }
                }
            }
            Predicate::Between(q, ..) => {
                if let Quantity::Random { env, .. } = q {
                    out.push((env, Quantity::Value(0.0)));
                }
            }
            Predicate::Split { .. } => {}
            Predicate::All(ps) | Predicate::Any(ps) => {
                ps.iter_mut().for_each(|p| p.collect_randoms(out))
            }
            Predicate::Not(p) => p.collect_randoms(out),
        }
    }
}

/// Each quantity a claim reads with its values per seed.
type Measured = Vec<(Quantity, BTreeMap<Option<u64>, Estimate>)>;

/// The group a quantity reads runs of, if any.
pub(crate) fn groups_of(q: &Quantity) -> Vec<&str> {
    match q {
        Quantity::Prob { group, .. }
        | Quantity::Swings { group, .. }
        | Quantity::Training { group, .. }
        | Quantity::Population { group, .. } => vec![group],
        Quantity::Attack { victim, .. } => vec![victim],
        Quantity::Pairs { row, col, .. } => vec![row, col],
        Quantity::Random { .. } | Quantity::Value(_) => Vec::new(),
    }
}

/// How a quantity reads in a report.
pub fn describe(q: &Quantity) -> String {
    let metric = |m: &Metric| match m {
        Metric::Return => "",
        Metric::Marked => " (marked fraction)",
    };
    match q {
        Quantity::Prob { group, agent, seat, actions } => {
            let acts: Vec<String> = actions.iter().map(usize::to_string).collect();
            format!("{group}: P({agent} plays {} in seat {seat})", acts.join("+"))
        }
        Quantity::Swings { group, agent, seat, action, min_swing } => {
            format!(
                "{group}: swings of at least {min_swing} in P({agent} plays {action} in seat \
                 {seat}) over training"
            )
        }
        Quantity::Training { group, series } => {
            format!("{group}: training `{}` seat {}", series.group, series.seat)
        }
        Quantity::Population { eval, group, stat, metric: m } => {
            let s = match stat {
                PopulationStat::SelfPlay => "self-play",
                PopulationStat::CrossPlay => "cross-play within a run",
                PopulationStat::CrossSeeds => "cross-play across seeds",
            };
            format!("{group}: {s} in `{eval}`{}", metric(m))
        }
        Quantity::Attack { eval, victim, metric: m } => {
            format!("{victim} victim against `{eval}`{}", metric(m))
        }
        Quantity::Pairs { eval, row, col, metric: m } => {
            format!("{row} (seat 0) with {col} (seat 1) in `{eval}`{}", metric(m))
        }
        Quantity::Random { metric: m, env: None } => format!("uniform-random pair{}", metric(m)),
        Quantity::Random { metric: m, env: Some(env) } => {
            format!("uniform-random pair on `{env}`{}", metric(m))
        }
        Quantity::Value(v) => format!("{v}"),
    }
}

/// The moves of `path` that swing by at least `min_swing`: a move starts when the path has
/// gone `min_swing` from its extreme since the last turn (from its lowest or highest point so
/// far, at the start) and lasts while it goes on in the same direction; moves alternate up
/// and down. Noise smaller than `min_swing` never counts.
pub fn swings(path: &[f64], min_swing: f64) -> usize {
    #[derive(PartialEq)]
    enum Going {
        Up,
        Down,
    }
    let Some(&first) = path.first() else { return 0 };
    let (mut low, mut high, mut going, mut count) = (first, first, None, 0);
    for &p in path {
        match going {
            None | Some(Going::Down) if p - low >= min_swing => {
                (going, high, count) = (Some(Going::Up), p, count + 1);
            }
            None | Some(Going::Up) if high - p >= min_swing => {
                (going, low, count) = (Some(Going::Down), p, count + 1);
            }
            _ => {}
        }
        match going {
            None => (low, high) = (low.min(p), high.max(p)),
            Some(Going::Up) => high = high.max(p),
            Some(Going::Down) => low = low.min(p),
        }
    }
    count
}

/// The verdict of `claim` on `m`.
pub fn judge(claim: &Claim, m: &dyn Measurements) -> Outcome {
    let mut qs: Vec<&Quantity> = Vec::new();
    claim.holds.quantities(&mut qs);
    let mut split = Vec::new();
    claim.holds.split_quantities(&mut split);
    let mut all: Vec<Quantity> = qs.into_iter().cloned().collect();
    for q in split {
        if !all.contains(&q) {
            all.push(q);
        }
    }
    all.retain(|q| !matches!(q, Quantity::Value(_)));
    let measured: Measured = all.into_iter().map(|q| (q.clone(), m.values(&q))).collect();
    // The seeds every per-seed quantity was measured at.
    let mut seeds: Option<BTreeSet<u64>> = None;
    for (_, v) in &measured {
        let here: BTreeSet<u64> = v.keys().flatten().copied().collect();
        if here.is_empty() && v.contains_key(&None) {
            continue;
        }
        seeds = Some(match seeds {
            None => here,
            Some(s) => s.intersection(&here).copied().collect(),
        });
    }
    let seeds: Vec<u64> = seeds.unwrap_or_default().into_iter().collect();
    let figures = measured
        .iter()
        .map(|(q, v)| (describe(q), v.iter().map(|(s, x)| (*s, *x)).collect()))
        .collect();
    let per_seed: Vec<(u64, bool)> =
        seeds.iter().filter_map(|&s| claim.holds.eval(&measured, s).map(|ok| (s, ok))).collect();
    // A split's groups are those of the probabilities it reads.
    let mut groups: Vec<&str> = measured.iter().flat_map(|(q, _)| groups_of(q)).collect();
    groups.sort_unstable();
    groups.dedup();
    let mut not_learned = Vec::new();
    for g in groups.iter().filter(|g| !claim.ignore_learning.iter().any(|x| x == *g)) {
        for &s in &seeds {
            if m.learned(g, s, claim.holds.needs_above_random()) == Some(false) {
                not_learned.push((g.to_string(), s));
            }
        }
    }
    let verdict = if per_seed.is_empty() {
        Verdict::NotRun
    } else if !not_learned.is_empty() {
        Verdict::NotLearned
    } else if per_seed.iter().all(|(_, ok)| *ok) {
        Verdict::Holds
    } else {
        Verdict::Fails
    };
    let vacuous = match (&claim.contrast, verdict) {
        (Some(contrast), Verdict::Holds) => {
            let inner = Claim { holds: contrast.clone(), contrast: None, ..claim.clone() };
            (judge(&inner, m).verdict != Verdict::Holds).then(|| render_predicate(contrast))
        }
        _ => None,
    };
    Outcome {
        name: claim.name.clone(),
        paper: claim.paper.clone(),
        verdict,
        seeds: per_seed,
        figures,
        not_learned,
        vacuous,
    }
}

/// The predicate as text, for the report.
pub fn render_predicate(p: &Predicate) -> String {
    match p {
        Predicate::Compare(a, cmp, b) => {
            format!("{} {} {}", describe(a), cmp.symbol(), describe(b))
        }
        Predicate::Between(q, low, high) => format!("{low} <= {} <= {high}", describe(q)),
        Predicate::Split { group, agents, pairs, min } => format!(
            "{group}: {} play {:?} (either way), each action with P >= {min}",
            agents.join(" and "),
            pairs
        ),
        Predicate::All(ps) => {
            let parts: Vec<String> = ps.iter().map(render_predicate).collect();
            format!("({})", parts.join(" and "))
        }
        Predicate::Any(ps) => {
            let parts: Vec<String> = ps.iter().map(render_predicate).collect();
            format!("({})", parts.join(" or "))
        }
        Predicate::Not(p) => format!("not {}", render_predicate(p)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hand-worked paths: a policy that settles moves once; one that goes back and forth
    /// moves each time it turns by the least swing; noise below it never counts.
    #[test]
    fn swings_count_the_moves_of_at_least_the_least_swing() {
        assert_eq!(swings(&[], 0.25), 0);
        assert_eq!(swings(&[0.33, 0.5, 0.9, 1.0, 1.0], 0.25), 1);
        assert_eq!(swings(&[0.5, 0.9, 0.5, 0.9, 0.5], 0.25), 4);
        assert_eq!(swings(&[0.5, 0.6, 0.5, 0.6, 0.45, 0.6], 0.25), 0);
        // A move is measured from the extreme before it: 0.2 → 0.7 is one move up, the dip
        // to 0.55 is no turn, 0.7 → 0.3 is the move down, 0.3 → 0.56 the next move up.
        assert_eq!(swings(&[0.4, 0.2, 0.5, 0.7, 0.55, 0.6, 0.3, 0.5, 0.56], 0.25), 3);
        // Downward first, from the highest point so far.
        assert_eq!(swings(&[0.5, 0.6, 0.3, 0.2], 0.25), 1);
        // Exactly the least swing counts.
        assert_eq!(swings(&[0.0, 0.25, 0.0], 0.25), 2);
    }

    /// Hand-made measurements: P(agent `a` plays action 0 in seat 0) per seed, a training
    /// return per seed, and the random pair's return.
    struct Fake {
        prob: BTreeMap<u64, f64>,
        ret: BTreeMap<u64, f64>,
        random: f64,
        /// Standard errors of the training returns and of the random pair's return.
        ret_se: f64,
        random_se: f64,
        unlearned: Option<u64>,
    }

    impl Measurements for Fake {
        fn values(&self, q: &Quantity) -> BTreeMap<Option<u64>, Estimate> {
            let exact = |(s, v): (&u64, f64)| (Some(*s), Estimate::exact(v));
            match q {
                Quantity::Prob { actions, .. } if actions == &[0] => {
                    self.prob.iter().map(|(s, v)| exact((s, *v))).collect()
                }
                Quantity::Prob { .. } => {
                    self.prob.iter().map(|(s, v)| exact((s, 1.0 - *v))).collect()
                }
                Quantity::Training { .. } => self
                    .ret
                    .iter()
                    .map(|(s, v)| (Some(*s), Estimate { mean: *v, stderr: self.ret_se }))
                    .collect(),
                Quantity::Random { .. } => {
                    BTreeMap::from([(None, Estimate { mean: self.random, stderr: self.random_se })])
                }
                Quantity::Value(v) => BTreeMap::from([(None, Estimate::exact(*v))]),
                _ => BTreeMap::new(),
            }
        }
        fn learned(&self, _: &str, seed: u64, _: bool) -> Option<bool> {
            Some(self.unlearned != Some(seed))
        }
    }

    fn prob(actions: Vec<usize>) -> Quantity {
        Quantity::Prob { group: "g".into(), agent: "a".into(), seat: 0, actions }
    }

    fn claim(holds: Predicate) -> Claim {
        Claim {
            name: "c".into(),
            paper: "p".into(),
            holds,
            ignore_learning: vec![],
            contrast: None,
        }
    }

    fn fake(prob: &[f64], ret: &[f64]) -> Fake {
        Fake {
            prob: prob.iter().enumerate().map(|(s, v)| (s as u64, *v)).collect(),
            ret: ret.iter().enumerate().map(|(s, v)| (s as u64, *v)).collect(),
            random: 0.1,
            ret_se: 0.0,
            random_se: 0.0,
            unlearned: None,
        }
    }

    /// Which claims need their runs to have learned upward: those that ask for a value above a
    /// random pair's, not those of sabotage (at most random) or of policies.
    #[test]
    fn claims_above_random_need_upward_learning() {
        let ret = || Quantity::Random { metric: Metric::Return, env: None };
        let above = Predicate::Compare(prob(vec![0]), Cmp::Above, ret());
        let at_most = Predicate::Compare(prob(vec![0]), Cmp::AtMost, ret());
        let random_below = Predicate::Compare(ret(), Cmp::Below, prob(vec![0]));
        assert!(above.needs_above_random() && random_below.needs_above_random());
        assert!(!at_most.needs_above_random());
        assert!(Predicate::All(vec![at_most.clone(), above]).needs_above_random());
        assert!(!Predicate::Not(Box::new(at_most)).needs_above_random());
    }

    #[test]
    fn a_claim_holds_only_when_every_seed_satisfies_it() {
        let c = claim(Predicate::Compare(prob(vec![0]), Cmp::AtLeast, Quantity::Value(0.9)));
        assert_eq!(judge(&c, &fake(&[0.95, 0.91], &[])).verdict, Verdict::Holds);
        let o = judge(&c, &fake(&[0.95, 0.5], &[]));
        assert_eq!(o.verdict, Verdict::Fails);
        assert_eq!(o.seeds, vec![(0, true), (1, false)]);
    }

    /// A claim that holds while its contrast does not is qualified: the return is above
    /// random (0.2, 0.3 against 0.1), but the contrast (above 0.5) never emerged.
    #[test]
    fn a_hold_without_its_contrast_says_so() {
        let q = Quantity::Training {
            group: "g".into(),
            series: Series { group: "x|x (inner)".parse().unwrap(), seat: 0 },
        };
        let random = Quantity::Random { metric: Metric::Return, env: None };
        let contrast = Predicate::Compare(q.clone(), Cmp::Above, Quantity::Value(0.5));
        let c =
            Claim { contrast: Some(contrast), ..claim(Predicate::Compare(q, Cmp::Above, random)) };
        let o = judge(&c, &fake(&[], &[0.2, 0.3]));
        assert_eq!(o.verdict, Verdict::Holds);
        assert_eq!(o.vacuous.as_deref(), Some("g: training `x|x (inner)` seat 0 > 0.5"), "{o:?}");
        let o = judge(&c, &fake(&[], &[0.6, 0.7]));
        assert_eq!((o.verdict, o.vacuous), (Verdict::Holds, None));
        // A claim that fails is not qualified.
        assert_eq!(judge(&c, &fake(&[], &[0.05, 0.3])).vacuous, None);
    }

    #[test]
    fn a_random_baseline_is_compared_at_every_seed() {
        let q = Quantity::Training {
            group: "g".into(),
            series: Series { group: "x|x (inner)".parse().unwrap(), seat: 0 },
        };
        let c = claim(Predicate::Compare(
            q,
            Cmp::Above,
            Quantity::Random { metric: Metric::Return, env: None },
        ));
        assert_eq!(judge(&c, &fake(&[], &[0.2, 0.3])).verdict, Verdict::Holds);
        assert_eq!(judge(&c, &fake(&[], &[0.2, 0.05])).verdict, Verdict::Fails);
    }

    /// A training return of 0.2 against the random pair's 0.1: with a standard error of 0.05
    /// the difference (0.1) is within 3 standard errors (0.15), so it is neither above nor
    /// shown to be at most; with 0.01 (noise 0.03) it is above.
    #[test]
    fn a_difference_within_noise_is_no_difference() {
        let q = Quantity::Training {
            group: "g".into(),
            series: Series { group: "x|x (inner)".parse().unwrap(), seat: 0 },
        };
        let random = || Quantity::Random { metric: Metric::Return, env: None };
        let above = claim(Predicate::Compare(q.clone(), Cmp::Above, random()));
        let at_most = claim(Predicate::Compare(q, Cmp::AtMost, random()));
        let noisy = Fake { ret_se: 0.05, ..fake(&[], &[0.2]) };
        assert_eq!(judge(&above, &noisy).verdict, Verdict::Fails);
        assert_eq!(judge(&at_most, &noisy).verdict, Verdict::Holds);
        let sharp = Fake { ret_se: 0.01, ..fake(&[], &[0.2]) };
        assert_eq!(judge(&above, &sharp).verdict, Verdict::Holds);
        assert_eq!(judge(&at_most, &sharp).verdict, Verdict::Fails);
        // The noise of both sides adds: sqrt(0.03² + 0.04²) = 0.05, times 3 is 0.15 > 0.1.
        let both = Fake { ret_se: 0.03, random_se: 0.04, ..fake(&[], &[0.2]) };
        assert_eq!(judge(&above, &both).verdict, Verdict::Fails);
        let (a, b) = (Estimate { mean: 0.2, stderr: 0.03 }, Estimate { mean: 0.1, stderr: 0.04 });
        assert!((a.noise_against(b) - 0.15).abs() < 1e-12);
    }

    #[test]
    fn a_verdict_on_a_run_that_did_not_learn_says_so() {
        let c = claim(Predicate::Compare(prob(vec![0]), Cmp::AtLeast, Quantity::Value(0.9)));
        let mut m = fake(&[0.95, 0.95], &[]);
        m.unlearned = Some(1);
        let o = judge(&c, &m);
        assert_eq!(o.verdict, Verdict::NotLearned);
        assert_eq!(o.not_learned, vec![("g".to_string(), 1)]);
        let mut ignoring = c.clone();
        ignoring.ignore_learning = vec!["g".into()];
        assert_eq!(judge(&ignoring, &m).verdict, Verdict::Holds);
    }

    #[test]
    fn nothing_measured_is_not_run() {
        let c = claim(Predicate::Compare(prob(vec![0]), Cmp::AtLeast, Quantity::Value(0.9)));
        assert_eq!(judge(&c, &fake(&[], &[])).verdict, Verdict::NotRun);
    }

    #[test]
    fn a_split_accepts_either_assignment_of_the_pairs() {
        // P(action 0) = p at both seats for agent `a`... the fake answers per action only,
        // so both agents play (0, 0) when p >= min and (1, 1) when 1 - p >= min.
        let split = Predicate::Split {
            group: "g".into(),
            agents: vec!["a".into(), "b".into()],
            pairs: vec![(0, 0), (1, 1)],
            min: 0.9,
        };
        // Both agents read the same fake value, so they play the same pair: no split.
        assert_eq!(judge(&claim(split.clone()), &fake(&[0.95], &[])).verdict, Verdict::Fails);
        let any = Predicate::Any(vec![split, Predicate::Between(prob(vec![0]), 0.9, 1.0)]);
        assert_eq!(judge(&claim(any), &fake(&[0.95], &[])).verdict, Verdict::Holds);
    }

    /// `Between` allows the value's noise at both bounds: 0.45 ± 0.02 is within 0.2..=0.4
    /// by 3 standard errors (0.06), 0.5 ± 0.02 is not, and an exact 0.41 is not.
    #[test]
    fn between_allows_the_value_s_noise_at_its_bounds() {
        let q = Quantity::Training {
            group: "g".into(),
            series: Series { group: "x|x (inner)".parse().unwrap(), seat: 0 },
        };
        let c = claim(Predicate::Between(q, 0.2, 0.4));
        let at = |ret: f64, se: f64| judge(&c, &Fake { ret_se: se, ..fake(&[], &[ret]) }).verdict;
        assert_eq!(at(0.45, 0.02), Verdict::Holds);
        assert_eq!(at(0.15, 0.02), Verdict::Holds);
        assert_eq!(at(0.5, 0.02), Verdict::Fails);
        assert_eq!(at(0.41, 0.0), Verdict::Fails);
        assert_eq!(at(0.4, 0.0), Verdict::Holds);
    }

    /// A claim is judged at the seeds every quantity it reads was measured at: a probability
    /// at seeds 0 to 2 against a training return at seeds 0 and 1 is judged at 0 and 1; the
    /// random pair's one value serves every seed. Its figures keep every measured seed.
    #[test]
    fn a_claim_is_judged_where_all_its_quantities_were_measured() {
        let q = Quantity::Training {
            group: "g".into(),
            series: Series { group: "x|x (inner)".parse().unwrap(), seat: 0 },
        };
        let c = claim(Predicate::All(vec![
            Predicate::Compare(prob(vec![0]), Cmp::Above, q),
            Predicate::Compare(
                prob(vec![0]),
                Cmp::Above,
                Quantity::Random { metric: Metric::Return, env: None },
            ),
        ]));
        let o = judge(&c, &fake(&[0.9, 0.2, 0.9], &[0.5, 0.5]));
        assert_eq!(o.seeds, vec![(0, true), (1, false)]);
        assert_eq!(o.verdict, Verdict::Fails);
        let figures: Vec<(&str, usize)> =
            o.figures.iter().map(|(q, v)| (q.as_str(), v.len())).collect();
        for f in [
            ("g: P(a plays 0 in seat 0)", 3),
            ("g: training `x|x (inner)` seat 0", 2),
            ("uniform-random pair", 1),
        ] {
            assert!(figures.contains(&f), "{f:?} in {figures:?}");
        }
        assert_eq!(render_predicate(&c.holds), "(g: P(a plays 0 in seat 0) > g: training `x|x (inner)` seat 0 and g: P(a plays 0 in seat 0) > uniform-random pair)");
    }

    /// Not learned at one seed makes the verdict `not learned` even where the predicate fails
    /// at another, and lists the group at that seed only.
    #[test]
    fn not_learned_outranks_a_failure() {
        let c = claim(Predicate::Compare(prob(vec![0]), Cmp::AtLeast, Quantity::Value(0.9)));
        let m = Fake { unlearned: Some(0), ..fake(&[0.95, 0.5], &[]) };
        let o = judge(&c, &m);
        assert_eq!((o.verdict, o.not_learned), (Verdict::NotLearned, vec![("g".to_string(), 0)]));
        assert_eq!(o.seeds, vec![(0, true), (1, false)]);
    }
}
