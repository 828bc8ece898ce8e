//! Evaluation a table can rest on: trained agents play each other for K finished episodes per
//! pair on a fixed evaluation seed, in both seat orders, and every (pair, seating, metric)
//! becomes one long-format row with its mean, standard error and 95% interval.
//!
//! The score is the game's own reward (Overcooked's shaping is off): each seat's sum of rewards
//! over one finished episode, which is what JaxMARL's `LogWrapper` logs as
//! `returned_episode_returns` and what the reference implementation reports for STORM (its
//! curves average that value over a rollout's steps and envs, which at a steady policy
//! estimates the same mean episode return; `docs/reference-settings.md` cites the code).
//! Episodes cut by the end of the rollout are dropped, never averaged in.

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::plot;
pub(crate) mod stats;

use crate::env::{self, EnvOptions};
use crate::nn::Params;
use crate::rl::{collect, Features, Players, PolicyShape, Rollout, Start};
use crate::run::{Dir, RunError, RunPolicies};
use crate::train::TrainError;

/// Why an evaluation could not run.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum EvalError {
    /// A run dir could not be read.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Run(#[from] RunError),
    /// The env could not be made, or a policy could not act.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Train(#[from] TrainError),
    /// The runs given cannot be evaluated together: none, one given twice, runs on
    /// different envs or network shapes, an agent a run does not keep.
    #[error("{0}")]
    #[diagnostic(code(rpgc::eval::runs))]
    Runs(String),
    /// An output could not be written.
    #[error(transparent)]
    #[diagnostic(code(rpgc::eval::io))]
    Write(#[from] crate::io::WriteError),
}

impl From<crate::nn::NnError> for EvalError {
    fn from(e: crate::nn::NnError) -> Self {
        EvalError::Train(TrainError::Nn(e))
    }
}

impl From<crate::env::EnvError> for EvalError {
    fn from(e: crate::env::EnvError) -> Self {
        EvalError::Train(TrainError::Env(e))
    }
}

/// Episodes per pair and seating unless asked otherwise (the paper's grids use ≥ 1000).
pub const DEFAULT_EPISODES: usize = 1024;

/// The evaluation seed unless asked otherwise: every pair sees the same env draws.
pub const DEFAULT_EVAL_SEED: u64 = 0;

/// The columns of the long-format CSV, in order.
pub const CSV_COLUMNS: &str =
    "env,row_run,row_agent,col_run,col_agent,seating,metric,mean,stderr,ci_low,ci_high,episodes,eval_seed";

/// What a row of the long-format table measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Metric {
    /// The row agent's sum of game rewards over a finished episode (`return_row`).
    ReturnRow,
    /// The column agent's return in the same episodes (`return_col`).
    ReturnCol,
    /// The fraction of a finished episode's steps that end in a state the env marks
    /// (`env::Game::marks`; `storm:sabotage`: an agent on the sabotage cell), `marked_fraction`.
    /// Only for envs that mark something; one row per seating.
    MarkedFraction,
    /// The row agent's return as training counts it: the game's rewards plus the reward
    /// shaping the runs trained with (Overcooked's dense rewards at `shaped_reward_factor`),
    /// `return_shaped_row`. Only in the random pair's evaluation of an env whose runs train
    /// with shaping, so that a training return is judged against a random pair's measured the
    /// same way.
    ReturnShapedRow,
}

impl Metric {
    /// The CSV spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Metric::ReturnRow => "return_row",
            Metric::ReturnCol => "return_col",
            Metric::MarkedFraction => "marked_fraction",
            Metric::ReturnShapedRow => "return_shaped_row",
        }
    }

    /// Parse the CSV spelling.
    pub fn parse(s: &str) -> Option<Self> {
        [Metric::ReturnRow, Metric::ReturnCol, Metric::MarkedFraction, Metric::ReturnShapedRow]
            .into_iter()
            .find(|m| m.as_str() == s)
    }
}

/// The kept agents (bases and fixed agents, not manipulators) of one run dir, ready to play.
#[derive(Clone, Debug)]
pub struct RunAgents {
    /// The run dir.
    pub dir: PathBuf,
    /// How rows name the run.
    pub label: String,
    /// The env it was trained on.
    pub env: String,
    /// Its env options (from its resolved config), so evaluation plays the same game.
    pub env_options: EnvOptions,
    /// The reward-shaping factor it trained with (its config's `shaped_reward_factor`; 0 for
    /// a run dir without a config): what its training returns count beyond the game's reward.
    pub shaped_factor: f32,
    /// Network shapes.
    pub shape: PolicyShape,
    /// Feature layout.
    pub features: Features,
    /// Agent names and parameters.
    pub agents: Vec<(String, Params<f32>)>,
    /// The content hash of the checkpoint the agents were read from.
    pub checkpoint_sha256: String,
}

impl RunAgents {
    /// The run's first network with every parameter zero: zero logits, so uniform over the
    /// legal actions, the uniform-random agent its runs are judged against. `None` for a run
    /// that keeps no agent.
    pub fn uniform_random(&self) -> Option<Params<f32>> {
        let (_, params) = self.agents.first()?;
        Some(Params::from_entries(
            params.entries.iter().map(|(n, t)| (n.clone(), t.mapv(|_| 0.0))).collect(),
        ))
    }

    /// The parameters of agent `name`.
    pub fn agent(&self, name: &str) -> Option<&Params<f32>> {
        self.agents.iter().find(|(n, _)| n == name).map(|(_, p)| p)
    }
}

/// Read the kept agents of run dir `dir` (through [`RunPolicies`]) with the env options they
/// were trained with. The one place evaluation reads a run dir.
///
/// # Errors
/// A missing or malformed checkpoint or config, each naming the file.
pub fn load_run(dir: &Path, label: &str) -> Result<RunAgents, RunError> {
    load_run_with(dir, label, None)
}

/// [`load_run`], played on `env` in place of the env name its checkpoint holds: the same
/// game by another path (a study's env, resolved against where the study file is now, after
/// its folder moved). A game file there must have the content the run's record holds.
///
/// # Errors
/// As [`load_run`], and an `env` that is not the run's env.
pub fn load_run_on(dir: &Path, label: &str, env: &str) -> Result<RunAgents, RunError> {
    load_run_with(dir, label, Some(env))
}

fn load_run_with(dir: &Path, label: &str, env: Option<&str>) -> Result<RunAgents, RunError> {
    let run = Dir::new(dir);
    // The game file first: loading the policies makes the env, and a relative game path
    // read from another folder would otherwise fail there, naming only the path.
    if let Ok((record, _)) = run.record() {
        run.check_game_file(env.unwrap_or(&record.env))?;
    }
    let policies = RunPolicies::load(&run)?;
    // A run dir made by `rpgc train` has its config; one written by other means may hold
    // only the checkpoint, and then plays with the env's default options.
    let (env_options, shaped_factor) = if run.has_config() {
        let config = run.config()?;
        (config.rollout.env_options, config.rollout.shaped_reward_factor)
    } else {
        (EnvOptions::default(), 0.0)
    };
    let env = match env {
        Some(e) if !crate::env::same_env_name(&policies.env, e) => {
            return Err(RunError::file(
                &run.checkpoint_path(),
                format!("is of `{}`, not `{e}`", policies.env),
            ))
        }
        Some(e) => e.to_string(),
        None => {
            run.check_game_file(&policies.env)?;
            policies.env.clone()
        }
    };
    let RunPolicies { shape, features, agents, checkpoint_sha256, .. } = policies;
    Ok(RunAgents {
        dir: dir.to_path_buf(),
        label: label.to_string(),
        env,
        env_options,
        shaped_factor,
        shape,
        features,
        agents: agents.into_iter().filter(|a| a.kept).map(|a| (a.name, a.params)).collect(),
        checkpoint_sha256,
    })
}

/// Which agent of a pair sits in seat 0.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Seating {
    /// The row agent in seat 0, the column agent in seat 1.
    RowFirst,
    /// The column agent in seat 0, the row agent in seat 1.
    RowSecond,
}

impl Seating {
    /// The CSV spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Seating::RowFirst => "row_first",
            Seating::RowSecond => "row_second",
        }
    }

    /// Parse the CSV spelling.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "row_first" => Some(Seating::RowFirst),
            "row_second" => Some(Seating::RowSecond),
            _ => None,
        }
    }
}

/// One row of the long-format table: a metric of one pair in one seating.
#[derive(Clone, Debug, PartialEq)]
pub struct Cell {
    /// Env name.
    pub env: String,
    /// Row agent's run label and name.
    pub row_run: String,
    /// Row agent.
    pub row_agent: String,
    /// Column agent's run label.
    pub col_run: String,
    /// Column agent.
    pub col_agent: String,
    /// Who sat in seat 0.
    pub seating: Seating,
    /// What the row measures.
    pub metric: Metric,
    /// Mean over finished episodes.
    pub mean: f64,
    /// Standard error of the mean.
    pub stderr: f64,
    /// Normal 95% interval of the mean.
    pub ci_low: f64,
    /// Upper end.
    pub ci_high: f64,
    /// Finished episodes averaged.
    pub episodes: usize,
    /// The evaluation seed.
    pub eval_seed: u64,
}

impl Cell {
    /// The CSV line (no newline); labels are quoted when they hold a comma or quote.
    pub fn csv_line(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{}",
            quote(&self.env),
            quote(&self.row_run),
            quote(&self.row_agent),
            quote(&self.col_run),
            quote(&self.col_agent),
            self.seating.as_str(),
            self.metric.as_str(),
            self.mean,
            self.stderr,
            self.ci_low,
            self.ci_high,
            self.episodes,
            self.eval_seed
        )
    }
}

fn quote(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The CSV text of `cells` with its header.
pub fn to_csv(cells: &[Cell]) -> String {
    let mut s = format!("{CSV_COLUMNS}\n");
    for c in cells {
        s.push_str(&c.csv_line());
        s.push('\n');
    }
    s
}

/// Parse a long-format CSV written by [`to_csv`] (labels without commas).
///
/// # Errors
/// A wrong header or a malformed line, naming the line.
pub fn from_csv(text: &str) -> Result<Vec<Cell>, String> {
    let mut lines = text.lines();
    if lines.next() != Some(CSV_COLUMNS) {
        return Err(format!("the header is not `{CSV_COLUMNS}`"));
    }
    let mut cells = Vec::new();
    for (i, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let bad = || format!("line {}: malformed", i + 2);
        if f.len() != 13 {
            return Err(bad());
        }
        let num = |k: usize| f[k].parse::<f64>().map_err(|_| bad());
        cells.push(Cell {
            env: f[0].into(),
            row_run: f[1].into(),
            row_agent: f[2].into(),
            col_run: f[3].into(),
            col_agent: f[4].into(),
            seating: Seating::parse(f[5]).ok_or_else(bad)?,
            metric: Metric::parse(f[6]).ok_or_else(bad)?,
            mean: num(7)?,
            stderr: num(8)?,
            ci_low: num(9)?,
            ci_high: num(10)?,
            episodes: f[11].parse().map_err(|_| bad())?,
            eval_seed: f[12].parse().map_err(|_| bad())?,
        });
    }
    Ok(cells)
}

/// Per-seat returns of every episode that finished within the rollout, in env order:
/// `(seat 0 returns, seat 1 returns)`.
pub(crate) fn finished_returns(rollout: &Rollout) -> [Vec<f64>; 2] {
    let mut out = [Vec::new(), Vec::new()];
    for b in 0..rollout.envs() {
        let mut acc = [0.0f64; 2];
        for t in 0..rollout.steps() {
            let i = rollout.sample(t, b);
            for (seat, a) in acc.iter_mut().enumerate() {
                *a += f64::from(rollout.reward_at(seat, i));
            }
            if rollout.done_at(i) {
                out[0].push(acc[0]);
                out[1].push(acc[1]);
                acc = [0.0; 2];
            }
        }
    }
    out
}

/// Per finished episode (in the order of [`finished_returns`]), the fraction of its steps
/// that ended in a marked state.
pub(crate) fn finished_marked_fractions(rollout: &Rollout) -> Vec<f64> {
    let mut out = Vec::new();
    for b in 0..rollout.envs() {
        let (mut marked, mut steps) = (0usize, 0usize);
        for t in 0..rollout.steps() {
            let i = rollout.sample(t, b);
            steps += 1;
            marked += usize::from(rollout.marked_at(i));
            if rollout.done_at(i) {
                out.push(marked as f64 / steps as f64);
                (marked, steps) = (0, 0);
            }
        }
    }
    out
}

/// What one seating of a pair measured over its finished episodes.
#[derive(Clone, Debug)]
pub(crate) struct Played {
    /// Each seat's returns.
    pub returns: [Vec<f64>; 2],
    /// Each episode's fraction of marked steps, when the env marks anything.
    pub marked: Option<Vec<f64>>,
}

/// Play `seats[0]` in seat 0 against `seats[1]` in seat 1 on `run`'s env for `episodes`
/// parallel games, one full episode length each from a fresh env seeded with `seed`.
///
/// # Errors
/// The env cannot be made, or an agent has no legal action.
pub(crate) fn play(
    run: &RunAgents,
    seats: [&Params<f32>; 2],
    episodes: usize,
    seed: u64,
) -> Result<Played, EvalError> {
    // Shaping factor 0: the score is the game's reward (Overcooked's sparse delivery reward).
    play_with_shaping(run, seats, episodes, seed, 0.0)
}

/// [`play`] with the rewards counted as training counts them: the game's plus `shaped_factor`
/// times the env's shaped reward.
fn play_with_shaping(
    run: &RunAgents,
    seats: [&Params<f32>; 2],
    episodes: usize,
    seed: u64,
    shaped_factor: f32,
) -> Result<Played, EvalError> {
    let mut env = env::make(&run.env, episodes, seed, &run.env_options)?;
    let steps = env.spec().episode_len.max(1);
    let mut rollout = Rollout::new(steps, episodes, run.shape.features, run.shape.actions);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let spec = run.shape.policy();
    let players =
        Players { spec: &spec, seats, features: run.features, shaped_factor, switching: None };
    collect(env.as_mut(), &players, Start::Reset, &mut rollout, &mut rng)?;
    let marked = env.marks().map(|_| finished_marked_fractions(&rollout));
    Ok(Played { returns: finished_returns(&rollout), marked })
}

/// One agent of a loaded run: `(index into the runs, agent name)`.
pub type AgentRef = (usize, String);

/// Evaluate every pair `(row, col)` in both seatings for `episodes` episodes on `seed`.
///
/// # Errors
/// Runs on different envs or with different network shapes in one pair, an unknown agent,
/// or a failing env.
pub fn evaluate(
    runs: &[RunAgents],
    pairs: &[(AgentRef, AgentRef)],
    episodes: usize,
    seed: u64,
) -> Result<Vec<Cell>, EvalError> {
    let mut cells = Vec::new();
    for (row, col) in pairs {
        let (r, c) = (&runs[row.0], &runs[col.0]);
        if r.env != c.env
            || r.shape != c.shape
            || r.features.append_legal != c.features.append_legal
        {
            return Err(EvalError::Runs(format!(
                "{} ({}) and {} ({}) cannot play each other: different envs or network shapes",
                r.dir.display(),
                r.env,
                c.dir.display(),
                c.env
            )));
        }
        let (pr, pc) = (find_agent(r, &row.1)?, find_agent(c, &col.1)?);
        for seating in [Seating::RowFirst, Seating::RowSecond] {
            let (played, row_seat) = match seating {
                Seating::RowFirst => (play(r, [pr, pc], episodes, seed)?, 0),
                Seating::RowSecond => (play(r, [pc, pr], episodes, seed)?, 1),
            };
            let mut metrics = vec![
                (Metric::ReturnRow, &played.returns[row_seat]),
                (Metric::ReturnCol, &played.returns[1 - row_seat]),
            ];
            metrics.extend(played.marked.as_ref().map(|m| (Metric::MarkedFraction, m)));
            for (metric, values) in metrics {
                let pair = [(r, row.1.as_str()), (c, col.1.as_str())];
                cells.push(cell_of(pair, seating, metric, values, seed));
            }
        }
    }
    Ok(cells)
}

/// Agent `agent` of `run` with itself, in both seatings on the episodes [`evaluate`] plays,
/// its returns counted as `run`'s training counts them (with its reward shaping): one
/// [`Metric::ReturnShapedRow`] cell per seating. For the random pair of an env whose runs
/// train with shaping, so that their training returns are judged against a random pair's
/// measured the same way.
///
/// # Errors
/// An unknown agent or a failing env.
pub fn shaped_self_play(
    run: &RunAgents,
    agent: &str,
    episodes: usize,
    seed: u64,
) -> Result<Vec<Cell>, EvalError> {
    let p = find_agent(run, agent)?;
    // An agent with itself: both seatings are these episodes, the row agent in seat 0, then 1.
    let played = play_with_shaping(run, [p, p], episodes, seed, run.shaped_factor)?;
    let seatings = [(Seating::RowFirst, 0), (Seating::RowSecond, 1)];
    Ok((seatings.into_iter())
        .map(|(seating, row_seat)| {
            let values = &played.returns[row_seat];
            cell_of([(run, agent), (run, agent)], seating, Metric::ReturnShapedRow, values, seed)
        })
        .collect())
}

/// The cell of `metric` over `values` (one per episode) of the pair `[(row run, agent), (column
/// run, agent)]` in `seating`: their mean, standard error and 95% interval.
fn cell_of(
    [(row, row_agent), (col, col_agent)]: [(&RunAgents, &str); 2],
    seating: Seating,
    metric: Metric,
    values: &[f64],
    seed: u64,
) -> Cell {
    let s = stats::MeanSe::of(values);
    Cell {
        env: row.env.clone(),
        row_run: row.label.clone(),
        row_agent: row_agent.to_string(),
        col_run: col.label.clone(),
        col_agent: col_agent.to_string(),
        seating,
        metric,
        mean: s.mean,
        stderr: s.stderr,
        ci_low: s.mean - 1.96 * s.stderr,
        ci_high: s.mean + 1.96 * s.stderr,
        episodes: s.n,
        eval_seed: seed,
    }
}

fn find_agent<'a>(run: &'a RunAgents, name: &str) -> Result<&'a Params<f32>, EvalError> {
    run.agent(name)
        .ok_or_else(|| EvalError::Runs(format!("{} has no kept agent `{name}`", run.dir.display())))
}

/// The cross-play returns of a set of agents (`rpgc eval`).
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    /// The env all runs were trained on.
    pub env: String,
    /// Agent labels (`agent`, or `run/agent` when several runs are given).
    pub agents: Vec<String>,
    /// `returns[i][j]`: mean returns of (seat 0, seat 1) with agent i in seat 0, j in seat 1.
    pub returns: Vec<Vec<[f32; 2]>>,
    /// Every pair in both seatings, long format.
    pub cells: Vec<Cell>,
}

impl Grid {
    /// The long-format CSV ([`CSV_COLUMNS`]).
    pub fn to_csv(&self) -> String {
        to_csv(&self.cells)
    }

    /// Write [`Grid::to_csv`] to `path` ([`crate::io::write_atomic`]).
    ///
    /// # Errors
    /// When the file cannot be written; the error names `path` (not the temp file).
    pub fn write_csv(&self, path: &Path) -> Result<(), EvalError> {
        Ok(crate::io::write_atomic(path, self.to_csv().as_bytes())?)
    }

    /// Draw the seat-0 returns as a heatmap into `path` (`.svg` or `.png`).
    ///
    /// # Errors
    /// When the file cannot be rendered or written (the error names it).
    pub fn heatmap(&self, path: &Path) -> Result<(), plot::PlotError> {
        let n = self.agents.len();
        let values =
            ndarray::Array2::from_shape_fn((n, n), |(i, j)| f64::from(self.returns[i][j][0]));
        let title = format!("cross-play on {} (seat-0 return)", self.env);
        plot::heatmap(path, &title, &self.agents, &self.agents, &values)
    }

    /// A table of seat-0 returns (rows: seat-0 agent, columns: seat-1 agent), for people.
    pub fn render(&self) -> String {
        let w = self.agents.iter().map(|a| a.len()).max().unwrap_or(4).max(8);
        let mut s = String::from(
            "mean return of seat 0 / of seat 1, the row's agent in seat 0 and the column's in \
             seat 1:\n",
        );
        s.push_str(&format!("{:w$}", "seat0 \\ seat1"));
        for a in &self.agents {
            s.push_str(&format!(" {a:>w$}"));
        }
        s.push('\n');
        for (i, row) in self.returns.iter().enumerate() {
            s.push_str(&format!("{:w$}", self.agents[i]));
            for r in row {
                s.push_str(&format!(" {:>w$}", format!("{:.3}/{:.3}", r[0], r[1])));
            }
            s.push('\n');
        }
        s
    }
}

/// A mean return and its standard error.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeanReturn {
    /// The mean of both seats' returns over the episodes.
    pub mean: f64,
    /// Its standard error: the mean of the seats' standard errors, exact when the seats'
    /// returns move together (a common payoff) and an upper bound otherwise.
    pub stderr: f64,
}

impl MeanReturn {
    /// Whether this is above `other` by more than twice the standard error of the
    /// difference: the one-sided test a study's "learned" uses against a random pair.
    pub fn clearly_above(&self, other: &MeanReturn) -> bool {
        self.mean - other.mean > 2.0 * self.stderr.hypot(other.stderr)
    }
}

/// Each kept agent of a run in self-play, beside a uniform-random pair played the same way.
#[derive(Clone, Debug)]
pub struct SelfPlayCheck {
    /// Each kept agent playing itself.
    pub agents: Vec<(String, MeanReturn)>,
    /// The uniform-random pair: the run's networks with every parameter zero (zero logits,
    /// so uniform over the legal actions), as a study's random baseline.
    pub random: MeanReturn,
    /// Episodes per pair.
    pub episodes: usize,
}

/// Each kept agent of run `dir` playing itself, and a uniform-random pair of the same
/// networks, for `episodes` episodes on evaluation seed `seed` (one seating: a self-pair's
/// two seatings are the same episodes): whether the run learned anything a random pair
/// does not do.
///
/// # Errors
/// The run cannot be read or played.
pub fn self_play_check(dir: &Path, episodes: usize, seed: u64) -> Result<SelfPlayCheck, EvalError> {
    const RANDOM: &str = "uniform random";
    let mut run = load_run(dir, &run_label(dir))?;
    let Some(zero) = run.uniform_random() else {
        return Err(EvalError::Runs(format!("{} keeps no agent to play", dir.display())));
    };
    let kept: Vec<String> = run.agents.iter().map(|(n, _)| n.clone()).collect();
    run.agents.push((RANDOM.to_string(), zero));
    let pairs: Vec<(AgentRef, AgentRef)> = (kept.iter().map(String::as_str))
        .chain([RANDOM])
        .map(|n| ((0, n.to_string()), (0, n.to_string())))
        .collect();
    let cells = evaluate(std::slice::from_ref(&run), &pairs, episodes, seed)?;
    let of = |agent: &str| {
        let seats: Vec<&Cell> = (cells.iter())
            .filter(|c| c.row_agent == agent && c.seating == Seating::RowFirst)
            .filter(|c| matches!(c.metric, Metric::ReturnRow | Metric::ReturnCol))
            .collect();
        let n = seats.len().max(1) as f64;
        MeanReturn {
            mean: seats.iter().map(|c| c.mean).sum::<f64>() / n,
            stderr: seats.iter().map(|c| c.stderr).sum::<f64>() / n,
        }
    };
    Ok(SelfPlayCheck {
        agents: kept.iter().map(|a| (a.clone(), of(a))).collect(),
        random: of(RANDOM),
        episodes,
    })
}

/// Play every pair of kept agents of `runs` (each agent with itself too) for `episodes`
/// episodes in both seatings on evaluation seed `seed`.
///
/// # Errors
/// No runs, unreadable run dirs, runs on different envs or shapes.
pub fn cross_play(runs: &[PathBuf], episodes: usize, seed: u64) -> Result<Grid, EvalError> {
    if runs.is_empty() {
        return Err(EvalError::Runs("give at least one run dir".into()));
    }
    let labels = run_labels(runs)?;
    let loaded: Vec<RunAgents> =
        runs.iter().zip(&labels).map(|(d, l)| load_run(d, l)).collect::<Result<_, _>>()?;
    let refs: Vec<AgentRef> = loaded
        .iter()
        .enumerate()
        .flat_map(|(i, r)| r.agents.iter().map(move |(n, _)| (i, n.clone())))
        .collect();
    let mut pairs = Vec::new();
    for (i, a) in refs.iter().enumerate() {
        for b in &refs[i..] {
            pairs.push((a.clone(), b.clone()));
        }
    }
    let cells = evaluate(&loaded, &pairs, episodes, seed)?;
    let agents: Vec<String> = refs
        .iter()
        .map(|(i, n)| if runs.len() > 1 { format!("{}/{n}", loaded[*i].label) } else { n.clone() })
        .collect();
    let index = |run: &str, agent: &str| {
        refs.iter().position(|(i, n)| loaded[*i].label == run && n == agent).unwrap_or(0)
    };
    let mut returns = vec![vec![[0.0f32; 2]; refs.len()]; refs.len()];
    for c in &cells {
        let (r, k) = (index(&c.row_run, &c.row_agent), index(&c.col_run, &c.col_agent));
        // Seat 0 of the seating holds the row agent (row_first) or the column agent.
        let (s0, s1) = match c.seating {
            Seating::RowFirst => (r, k),
            Seating::RowSecond => (k, r),
        };
        let seat = match (c.seating, c.metric) {
            (Seating::RowFirst, Metric::ReturnRow) | (Seating::RowSecond, Metric::ReturnCol) => 0,
            (Seating::RowFirst, Metric::ReturnCol) | (Seating::RowSecond, Metric::ReturnRow) => 1,
            (_, Metric::MarkedFraction | Metric::ReturnShapedRow) => continue,
        };
        returns[s0][s1][seat] = c.mean as f32;
    }
    Ok(Grid { env: loaded[0].env.clone(), agents, returns, cells })
}

/// A run dir's label: its last path component.
pub(crate) fn run_label(dir: &Path) -> String {
    dir.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| dir.display().to_string())
}

/// One distinct label per run dir: its last path component, or the path as given when
/// another run dir ends in the same name. The grid finds its rows by label, so two runs may
/// not share one.
///
/// # Errors
/// A run dir given twice (the same directory, however spelled).
pub(crate) fn run_labels(runs: &[PathBuf]) -> Result<Vec<String>, EvalError> {
    let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    };
    for (i, dir) in runs.iter().enumerate() {
        if let Some(j) = runs[..i].iter().position(|earlier| same(earlier, dir)) {
            return Err(EvalError::Runs(format!(
                "run dir {} is given twice (runs {} and {}); every agent already plays itself",
                dir.display(),
                j + 1,
                i + 1
            )));
        }
    }
    let short: Vec<String> = runs.iter().map(|d| run_label(d)).collect();
    Ok(runs
        .iter()
        .zip(&short)
        .map(|(dir, label)| {
            if short.iter().filter(|l| *l == label).count() > 1 {
                dir.display().to_string()
            } else {
                label.clone()
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A uniform-random agent (a network with every parameter zero) on cramped room,
    /// trained (as it were) with shaping factor `f`.
    fn random_on_cramped_room(f: f32) -> RunAgents {
        let env = env::make("overcooked:cramped_room", 1, 0, &EnvOptions::default()).unwrap();
        let spec = env.spec().clone();
        let features =
            Features { obs_dim: spec.obs_dim, append_legal: false, actions: spec.num_actions };
        let shape = PolicyShape {
            actions: spec.num_actions,
            features: features.len(),
            hidden: vec![4],
            activation: crate::nn::Activation::Tanh,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let params: Params<f32> = shape.policy().init(&mut rng);
        let mut run = RunAgents {
            dir: PathBuf::from("random"),
            label: "random".into(),
            env: "overcooked:cramped_room".into(),
            env_options: EnvOptions::default(),
            shaped_factor: f,
            shape,
            features,
            agents: vec![("trained".into(), params)],
            checkpoint_sha256: String::new(),
        };
        let zero = run.uniform_random().expect("one agent");
        run.agents = vec![("random".into(), zero)];
        run
    }

    /// The shaped return of an agent with itself plays the episodes `evaluate` plays, its
    /// rewards the game's plus the factor times the shaping: at factor 0 exactly the game's
    /// return, and linear in the factor (actions do not depend on rewards, so the episodes
    /// are the same at every factor).
    #[test]
    fn shaped_self_play_counts_the_shaping_on_the_evaluated_episodes() {
        let at = |f: f32| {
            let run = random_on_cramped_room(f);
            let cells = shaped_self_play(&run, "random", 64, 3).unwrap();
            assert_eq!(cells.len(), 2);
            assert!(cells.iter().all(|c| c.metric == Metric::ReturnShapedRow));
            cells[0].mean
        };
        let run = random_on_cramped_room(0.0);
        let pair = ((0, "random".to_string()), (0, "random".to_string()));
        let game = evaluate(std::slice::from_ref(&run), &[pair], 64, 3).unwrap();
        let game_return = game.iter().find(|c| c.metric == Metric::ReturnRow).unwrap().mean;
        assert_eq!(at(0.0), game_return);
        let (one, two) = (at(1.0) - at(0.0), at(2.0) - at(0.0));
        assert!(one > 0.0, "random agents pick up some shaping reward in 64 episodes");
        assert!((two - 2.0 * one).abs() < 1e-3 * two.abs().max(1.0), "{one} {two}");
    }

    #[test]
    fn only_finished_episodes_count_and_each_is_summed_per_seat() {
        // T = 4, B = 2, `[seat][T][B]` rewards. Env 0 ends at t = 1 and t = 3 (two episodes);
        // env 1 never ends (its rewards must not be counted anywhere).
        let mut r = Rollout::new(4, 2, 1, 2);
        let seat0 = [[1.0, 9.0], [2.0, 9.0], [3.0, 9.0], [4.0, 9.0]];
        for (t, row) in seat0.iter().enumerate() {
            for (b, &v) in row.iter().enumerate() {
                let i = r.sample(t, b);
                r.set_reward(0, i, v);
                r.set_reward(1, i, -v);
            }
        }
        r.set_done(r.sample(1, 0), true);
        r.set_done(r.sample(3, 0), true);
        let [s0, s1] = finished_returns(&r);
        assert_eq!(s0, vec![3.0, 7.0]);
        assert_eq!(s1, vec![-3.0, -7.0]);
    }

    #[test]
    fn marked_fractions_count_each_finished_episode_s_own_steps() {
        // T = 4, B = 2: env 0 ends at t = 1 and t = 3; env 1 never ends. Marked: env 0 at
        // t = 0 (first episode, 1 of 2 steps) and env 1 at every step (never counted).
        let mut r = Rollout::new(4, 2, 1, 2);
        r.set_done(r.sample(1, 0), true);
        r.set_done(r.sample(3, 0), true);
        r.set_marked(r.sample(0, 0), true);
        for t in 0..4 {
            r.set_marked(r.sample(t, 1), true);
        }
        assert_eq!(finished_marked_fractions(&r), vec![0.5, 0.0]);
    }

    #[test]
    fn run_labels_are_distinct_and_a_run_given_twice_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a/run"), dir.path().join("b/run"));
        let c = dir.path().join("c");
        for d in [&a, &b, &c] {
            std::fs::create_dir_all(d).unwrap();
        }
        let labels = run_labels(&[a.clone(), b.clone(), c.clone()]).unwrap();
        assert_eq!(labels, [a.display().to_string(), b.display().to_string(), "c".into()]);
        let err = run_labels(&[c.clone(), a.clone(), dir.path().join("a/../c")]).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("given twice") && text.contains("runs 1 and 3"), "{text}");
    }

    #[test]
    fn csv_round_trips_with_the_documented_columns() {
        let c = Cell {
            env: "storm".into(),
            row_run: "sp-s0".into(),
            row_agent: "p".into(),
            col_run: "ad-s1".into(),
            col_agent: "b[0]".into(),
            seating: Seating::RowSecond,
            metric: Metric::ReturnRow,
            mean: 0.5,
            stderr: 0.1,
            ci_low: 0.304,
            ci_high: 0.696,
            episodes: 1024,
            eval_seed: 0,
        };
        let text = to_csv(std::slice::from_ref(&c));
        assert!(text.starts_with(
            "env,row_run,row_agent,col_run,col_agent,seating,metric,mean,stderr,ci_low,ci_high,episodes,eval_seed\n"
        ));
        assert_eq!(from_csv(&text).unwrap(), vec![c]);
    }
}
