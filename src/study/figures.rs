//! The report's figures, drawn through `crate::plot` (the only module that draws): training
//! curves as the mean over seeds, in a shaded 95% bootstrap band from
//! [`MIN_SEEDS_FOR_INTERVAL`] seeds and with each seed's own curve below that; cross-play
//! heatmaps with one row per run and agent; per-group self-play / cross-play bars; and per
//! pair of an evaluation one animated GIF of an episode chosen to be representative of what
//! the evaluation measured of that pair. What a figure shows (its lines, grid, bars, the pairs
//! and episodes chosen) is computed apart from drawing it, so the report computes it with its
//! other data and draws last.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::Path;

use ndarray::Array2;

use super::file::{Evaluation, Series};
use super::plan::Plan;
use super::StudyError;
use crate::eval::stats::{bootstrap_ci, MeanCi};
use crate::eval::{self, Cell, Metric, Seating};
use crate::plot::{self, PlotError};

type Curves = crate::run::ReturnCurves;

/// The fewest seeds an interval over seeds is drawn for: over fewer, a bootstrap interval has
/// (nearly) zero width or misleads, so figures show each seed's own value instead.
pub const MIN_SEEDS_FOR_INTERVAL: usize = 5;

/// What a curves figure draws: per row of the figure one mean line, and either its band (from
/// [`MIN_SEEDS_FOR_INTERVAL`] runs) or one thin trace per run (2 to 4 runs).
#[derive(Clone, Debug, PartialEq)]
pub struct CurveLines {
    /// The mean over the group's runs by update, one per figure row.
    pub series: Vec<plot::Series>,
    /// 95% bootstrap bands over runs.
    pub bands: Vec<plot::Band>,
    /// Each run's own curve.
    pub traces: Vec<plot::Trace>,
}

/// The lines of a curves figure with `rows` (group, series) over the runs' `curves`.
pub fn curve_lines(plan: &Plan, curves: &[Curves], rows: &[(String, Series)]) -> CurveLines {
    let mut out = CurveLines { series: Vec::new(), bands: Vec::new(), traces: Vec::new() };
    for (g, s) in rows.iter().flat_map(|(g, s)| plan.cohorts(g).into_iter().map(move |c| (c, s))) {
        let runs = plan.runs_of(&g);
        let own = |i: usize| -> Vec<(f64, f64)> {
            let points = curves[i].get(&s.group).map(Vec::as_slice).unwrap_or_default();
            points.iter().map(|(u, r)| (*u as f64, r[s.seat.min(1)])).collect()
        };
        let mut by_update: BTreeMap<usize, Vec<f64>> = BTreeMap::new();
        for &i in &runs {
            for (u, r) in curves[i].get(&s.group).map(Vec::as_slice).unwrap_or_default() {
                by_update.entry(*u).or_default().push(r[s.seat.min(1)]);
            }
        }
        let index = out.series.len();
        let banded = runs.len() >= MIN_SEEDS_FOR_INTERVAL;
        let cis: Vec<(f64, MeanCi)> =
            by_update.iter().map(|(u, v)| (*u as f64, bootstrap_ci(v))).collect();
        if banded {
            out.bands.push(plot::Band {
                series: index,
                points: cis.iter().map(|(x, c)| (*x, c.low, c.high)).collect(),
            });
        } else if runs.len() > 1 {
            out.traces.extend(runs.iter().map(|&i| plot::Trace { series: index, points: own(i) }));
        }
        let spread = match runs.len() {
            1 => String::new(),
            _ if banded => ", 95% bootstrap band".into(),
            _ => ", thin: each seed".into(),
        };
        out.series.push(plot::Series {
            name: format!(
                "{}: {} seat {} (n={}{spread})",
                plan.cohort_label(&g),
                s.group,
                s.seat,
                runs.len()
            ),
            points: cis.iter().map(|(x, c)| (*x, c.mean)).collect(),
        });
    }
    out
}

/// Draw a curves figure's `lines` ([`curve_lines`]): the mean per (group, series) over the
/// group's runs by update, in a band of its 95% bootstrap interval from
/// [`MIN_SEEDS_FOR_INTERVAL`] runs, over each run's own thin curve below that, alone for a
/// single run.
pub fn curves(path: &Path, lines: &CurveLines) -> Result<(), PlotError> {
    let title = match (lines.bands.is_empty(), lines.traces.is_empty()) {
        (true, true) => "training returns".to_string(),
        (false, true) => "training returns (mean over seeds, 95% bootstrap band)".into(),
        (true, false) => "training returns (mean over seeds, thin: each seed)".into(),
        (false, false) => format!(
            "training returns (mean; 95% band from {MIN_SEEDS_FOR_INTERVAL} seeds, thin lines below)"
        ),
    };
    plot::line_plot_with_traces(
        path,
        &title,
        "update",
        "return",
        &lines.series,
        &lines.bands,
        &lines.traces,
    )
}

/// One manipulator's steps in one run: `(run id, manipulator, (update, step over a full Adam
/// step) per update)`.
pub type ManipulatorSteps = (String, String, Vec<(f64, f64)>);

/// Each manipulator's step per update of the runs `steps` holds, on a log scale: 0 is a step
/// of the learning rate per parameter, −3 a manipulator that creeps at a thousandth of it.
pub fn influence(path: &Path, group: &str, steps: &[ManipulatorSteps]) -> Result<(), PlotError> {
    let series: Vec<plot::Series> = steps
        .iter()
        .map(|(run, m, points)| plot::Series {
            name: format!("{run}: {m}"),
            points: points.iter().map(|&(u, r)| (u, r.log10())).collect(),
        })
        .collect();
    let title = format!("{group}: each manipulator's step against a full Adam step");
    plot::line_plot_with_traces(
        path,
        &title,
        "update",
        "log10(step / (lr * sqrt(parameters)))",
        &series,
        &[],
        &[],
    )
}

/// One agent of an evaluation: `(run id, agent name)`.
pub type AgentKey = (String, String);

/// What a heatmap shows: cell `(i, j)` is the return of agent `rows[i]` playing with agent
/// `cols[j]`, mean over both seatings.
#[derive(Clone, Debug, PartialEq)]
pub struct HeatmapGrid {
    /// The row agents.
    pub rows: Vec<AgentKey>,
    /// The column agents.
    pub cols: Vec<AgentKey>,
    /// Their labels, one per row.
    pub row_labels: Vec<String>,
    /// Their labels, one per column.
    pub col_labels: Vec<String>,
    /// The values; NaN where the pair was not played.
    pub values: Array2<f64>,
}

/// The heatmap of evaluation `name`'s `cells`: one row per run and agent. A population
/// evaluation plays each unordered pair once, so its grid is square over all its agents and
/// the mirror cell `(col, row)` is the column agent's own return in those games
/// ([`Metric::ReturnCol`]); other evaluations have their row agents as rows, column agents as
/// columns.
pub fn heatmap_grid(plan: &Plan, name: &str, cells: &[Cell]) -> HeatmapGrid {
    let population = matches!(
        plan.file.evaluations.iter().find(|e| e.name() == name),
        Some(Evaluation::Population { .. })
    );
    let mut rows: Vec<AgentKey> = Vec::new();
    let mut cols: Vec<AgentKey> = Vec::new();
    let mut played: BTreeMap<(AgentKey, AgentKey), (f64, usize)> = BTreeMap::new();
    let mut mirrored: BTreeMap<(AgentKey, AgentKey), (f64, usize)> = BTreeMap::new();
    let add = |sums: &mut BTreeMap<_, (f64, usize)>, key, x: f64| {
        let e = sums.entry(key).or_insert((0.0, 0));
        e.0 += x;
        e.1 += 1;
    };
    for c in cells {
        let r: AgentKey = (c.row_run.clone(), c.row_agent.clone());
        let k: AgentKey = (c.col_run.clone(), c.col_agent.clone());
        if c.metric == Metric::ReturnRow {
            let push = |list: &mut Vec<AgentKey>, x: &AgentKey| {
                if !list.contains(x) {
                    list.push(x.clone());
                }
            };
            push(&mut rows, &r);
            push(if population { &mut rows } else { &mut cols }, &k);
            add(&mut played, (r, k), c.mean);
        } else if c.metric == Metric::ReturnCol && population && r != k {
            add(&mut mirrored, (k, r), c.mean);
        }
    }
    if population {
        cols = rows.clone();
    }
    let values = Array2::from_shape_fn((rows.len(), cols.len()), |(i, j)| {
        let key = (rows[i].clone(), cols[j].clone());
        // A pair played in this order is read as played; its mirror only fills what is not.
        played.get(&key).or(mirrored.get(&key)).map_or(f64::NAN, |(s, n)| s / *n as f64)
    });
    HeatmapGrid {
        row_labels: agent_labels(plan, &rows),
        col_labels: agent_labels(plan, &cols),
        rows,
        cols,
        values,
    }
}

/// Readable labels of `agents`, one each and all distinct: `group label, swept values, seed /
/// agent` (`AP-RPG victim=sp s0/victim`), or `run id/agent` should two of those coincide (run
/// ids are unique within a plan).
pub fn agent_labels(plan: &Plan, agents: &[AgentKey]) -> Vec<String> {
    let readable = |(run, agent): &AgentKey| match plan.runs.iter().position(|r| r.id == *run) {
        Some(i) => {
            let mut label = plan.group_of(i).label().to_string();
            for (key, value) in &plan.runs[i].point {
                let _ = write!(label, " {}={value}", key.name());
            }
            let _ = write!(label, " s{}/{agent}", plan.runs[i].seed);
            label
        }
        None => format!("{run}/{agent}"),
    };
    let labels: Vec<String> = agents.iter().map(readable).collect();
    if labels.iter().collect::<BTreeSet<_>>().len() == labels.len() {
        labels
    } else {
        agents.iter().map(|(run, agent)| format!("{run}/{agent}")).collect()
    }
}

/// Draw evaluation `name`'s `grid` ([`heatmap_grid`]): the row agent's return (both seatings
/// averaged) of every pair, one row per run and agent.
pub fn heatmap(path: &Path, name: &str, grid: &HeatmapGrid) -> Result<(), PlotError> {
    plot::heatmap_with_axes(
        path,
        &format!("{name}: row agent's return (seatings averaged)"),
        ["row agent (both seats)", "column agent (both seats)"],
        &grid.row_labels,
        &grid.col_labels,
        &grid.values,
    )
}

/// Per group: self-play, within-run and across-seed cross-play bars, each with its 95%
/// interval over seeds from [`MIN_SEEDS_FOR_INTERVAL`] seeds (none below).
pub fn bars(path: &Path, name: &str, stats: &[(String, [MeanCi; 3])]) -> Result<(), PlotError> {
    let bars = bar_kinds(stats);
    let groups: Vec<String> = stats
        .iter()
        .map(|(g, s)| format!("{g} (n={})", s.iter().map(|c| c.n).max().unwrap_or(0)))
        .collect();
    plot::bar_chart(path, &bars_title(name, stats), "return", &groups, &bars)
}

/// The bar chart's title, from what it shows: its error bars' interval where some group has
/// the seeds for one, else that its bars are means without intervals.
pub fn bars_title(name: &str, stats: &[(String, [MeanCi; 3])]) -> String {
    let seeds = stats.iter().flat_map(|(_, s)| s.iter().map(|c| c.n)).max().unwrap_or(0);
    if seeds >= MIN_SEEDS_FOR_INTERVAL {
        format!("{name}: self-play and cross-play (95% bootstrap interval over seeds)")
    } else {
        let n = if seeds == 1 { "1 seed".to_string() } else { format!("{seeds} seeds") };
        format!("{name}: self-play and cross-play (mean of {n}, no interval below {MIN_SEEDS_FOR_INTERVAL})")
    }
}

/// The bars of [`bars`]: per kind, per group `(mean, low, high)`, the bounds NaN (no error
/// bar) below [`MIN_SEEDS_FOR_INTERVAL`] seeds.
pub fn bar_kinds(stats: &[(String, [MeanCi; 3])]) -> Vec<plot::Bars> {
    let kinds = ["self-play", "cross-play within a run", "cross-play across seeds"];
    let bar = |s: &MeanCi| {
        if s.n >= MIN_SEEDS_FOR_INTERVAL {
            (s.mean, s.low, s.high)
        } else {
            (s.mean, f64::NAN, f64::NAN)
        }
    };
    kinds
        .iter()
        .enumerate()
        .map(|(k, kind)| plot::Bars {
            name: (*kind).into(),
            values: stats.iter().map(|(_, s)| bar(&s[k])).collect(),
        })
        .collect()
}

/// Episodes played per pair to choose the one its GIF shows (fewer when the budget's
/// evaluation has fewer).
pub const EPISODE_CANDIDATES: usize = 32;

/// What one played episode measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeOutcome {
    /// Each seat's return.
    pub returns: [f64; 2],
    /// Its steps that ended in a state the env marks.
    pub marked_steps: usize,
}

/// What the evaluation measured of a pair with its row agent in seat 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairMeasure {
    /// Each seat's mean return.
    pub returns: [f64; 2],
    /// Finished episodes behind the means.
    pub episodes: usize,
    /// The mean fraction of marked steps, when the env marks anything.
    pub marked: Option<f64>,
}

/// Why an episode was chosen: always the one nearest the pair's mean returns (the sum over
/// both seats of the distance), among the episodes that agree with the pair on marks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pick {
    /// The env marks nothing: nearest among all.
    Nearest,
    /// The pair has marked steps: nearest among the `among` episodes that have some.
    NearestMarked {
        /// Episodes with marked steps.
        among: usize,
    },
    /// The pair has no marked step: nearest among the `among` episodes without one.
    NearestUnmarked {
        /// Episodes without marked steps.
        among: usize,
    },
    /// The pair has marked steps, but no episode played has one: nearest among all.
    NoneMarked,
    /// The pair marked none, but every episode played has marked steps: nearest among all.
    AllMarked,
}

/// The index of the episode of `played` most representative of `measured`, and why; `None`
/// when nothing was played. Ties go to the earliest episode.
pub fn choose_episode(measured: &PairMeasure, played: &[EpisodeOutcome]) -> Option<(usize, Pick)> {
    let distance = |o: &EpisodeOutcome| {
        (o.returns[0] - measured.returns[0]).abs() + (o.returns[1] - measured.returns[1]).abs()
    };
    let nearest = |keep: &dyn Fn(&EpisodeOutcome) -> bool| {
        played
            .iter()
            .enumerate()
            .filter(|(_, o)| keep(o))
            .min_by(|(i, a), (j, b)| distance(a).total_cmp(&distance(b)).then(i.cmp(j)))
            .map(|(i, _)| i)
    };
    let with_marks = played.iter().filter(|o| o.marked_steps > 0).count();
    let all = nearest(&|_| true)?;
    Some(match measured.marked {
        None => (all, Pick::Nearest),
        Some(m) if m > 0.0 => match nearest(&|o| o.marked_steps > 0) {
            Some(i) => (i, Pick::NearestMarked { among: with_marks }),
            None => (all, Pick::NoneMarked),
        },
        Some(_) => match nearest(&|o| o.marked_steps == 0) {
            Some(i) => (i, Pick::NearestUnmarked { among: played.len() - with_marks }),
            None => (all, Pick::AllMarked),
        },
    })
}

/// What `cells` measured of the pair of `c` with its row agent in seat 0 (seating
/// `row_first`): the row and column agents' mean returns and the marked fraction.
fn pair_measure(cells: &[Cell], c: &Cell) -> PairMeasure {
    let of = |metric: Metric| {
        cells.iter().find(|x| {
            x.seating == Seating::RowFirst
                && x.metric == metric
                && (&x.row_run, &x.row_agent, &x.col_run, &x.col_agent)
                    == (&c.row_run, &c.row_agent, &c.col_run, &c.col_agent)
        })
    };
    let row = of(Metric::ReturnRow);
    PairMeasure {
        returns: [
            row.map_or(f64::NAN, |x| x.mean),
            of(Metric::ReturnCol).map_or(f64::NAN, |x| x.mean),
        ],
        episodes: row.map_or(0, |x| x.episodes),
        marked: of(Metric::MarkedFraction).map(|x| x.mean),
    }
}

/// The evaluation seed the episodes of the `pair`-th pair of a figure are played from:
/// distinct per pair, so pairs start from different spawns and deals.
pub fn episode_seed(pair: usize) -> u64 {
    eval::DEFAULT_EVAL_SEED + pair as u64
}

/// A file-name-safe form of an agent name (`b[0]` → `b_0_`).
fn file_safe(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' }).collect()
}

/// The pairs of evaluation `e` (with `cells`) whose episodes a figure shows, each by its
/// seat-0 [`Metric::ReturnRow`] cell: the pairs of runs of one seed (in a population, only
/// each run's own agents together: its pairs across runs mix seeds), at the smallest such
/// seed, in the evaluation's order, at most [`super::file::MAX_EPISODE_GIFS`]; with that seed.
/// `None` when no pair is of runs of one seed.
pub fn episode_pairs<'c>(plan: &Plan, e: &str, cells: &'c [Cell]) -> Option<(u64, Vec<&'c Cell>)> {
    let run_of = |id: &str| plan.runs.iter().find(|r| r.id == id);
    let population = matches!(
        plan.file.evaluations.iter().find(|x| x.name() == e),
        Some(Evaluation::Population { .. })
    );
    let mut pairs: Vec<(&Cell, u64)> = Vec::new();
    for c in cells.iter().filter(|c| c.metric == Metric::ReturnRow) {
        let (Some(r), Some(k)) = (run_of(&c.row_run), run_of(&c.col_run)) else { continue };
        let seen = pairs.iter().any(|(p, _)| {
            (&p.row_run, &p.row_agent, &p.col_run, &p.col_agent)
                == (&c.row_run, &c.row_agent, &c.col_run, &c.col_agent)
        });
        // A population's pairs across runs mix seeds; its runs' own pairs show each convention.
        if r.seed == k.seed && !(population && r.id != k.id) && !seen {
            pairs.push((c, r.seed));
        }
    }
    let first = pairs.iter().map(|(_, s)| *s).min()?;
    let shown = pairs.into_iter().filter(|(_, s)| *s == first).map(|(c, _)| c);
    Some((first, shown.take(super::file::MAX_EPISODE_GIFS).collect()))
}

/// The episode GIFs of one evaluation at its first seed.
pub(crate) struct EpisodesDoc {
    /// The figure's name: its GIFs are under `figures/NAME/`.
    pub(crate) name: String,
    /// The evaluation.
    pub(crate) eval: String,
    /// The study seed whose runs are shown.
    pub(crate) seed: u64,
    /// Episodes played per pair to choose from.
    pub(crate) candidates: usize,
    /// The evaluation's seed.
    pub(crate) eval_seed: u64,
    /// Whether the env marks states.
    pub(crate) marks: bool,
    pub(crate) gifs: Vec<GifDoc>,
}

/// One pair's chosen episode.
#[derive(Clone)]
pub(crate) struct GifDoc {
    pub(crate) row_run: String,
    pub(crate) row_agent: String,
    pub(crate) col_run: String,
    pub(crate) col_agent: String,
    /// The GIF's file name under `figures/NAME/`.
    pub(crate) file: String,
    /// Which episode of the evaluation seed `seed` it is.
    pub(crate) chosen: usize,
    pub(crate) seed: u64,
    /// Its returns, seat 0 and seat 1.
    pub(crate) returns: [f32; 2],
    pub(crate) steps: usize,
    pub(crate) marked_steps: usize,
    /// The pair's measured mean returns (row agent in seat 0), over `measured_episodes`.
    pub(crate) measured: [f64; 2],
    pub(crate) measured_episodes: usize,
    /// The fraction of the pair's steps that are marked (0 where none are measured).
    pub(crate) marked_fraction: f64,
    /// Why this episode.
    pub(crate) pick: Pick,
}

/// The episodes of one `Episodes` figure, played and chosen: what its GIFs show and what the
/// report says of each.
pub(crate) struct PlayedEpisodes {
    /// The figure's name: its GIFs are under `figures/NAME/`.
    pub(crate) name: String,
    /// The evaluation.
    pub(crate) eval: String,
    /// The study seed whose runs are shown.
    pub(crate) seed: u64,
    /// Episodes played per pair to choose from.
    pub(crate) candidates: usize,
    /// Whether the env marks states.
    pub(crate) marks: bool,
    /// Per pair, the episode chosen.
    pub(crate) shown: Vec<ShownEpisode>,
}

/// One pair's chosen episode and what the report says of it.
pub(crate) struct ShownEpisode {
    /// The report's account of it (its GIF's file name, which episode, why).
    pub(crate) doc: GifDoc,
    /// The episode, drawn into the GIF.
    pub(crate) episode: crate::view::Episode,
}

impl PlayedEpisodes {
    /// What the report says of these episodes.
    pub(crate) fn doc(&self) -> EpisodesDoc {
        EpisodesDoc {
            name: self.name.clone(),
            eval: self.eval.clone(),
            seed: self.seed,
            candidates: self.candidates,
            eval_seed: eval::DEFAULT_EVAL_SEED,
            marks: self.marks,
            gifs: self.shown.iter().map(|s| s.doc.clone()).collect(),
        }
    }

    /// Write each chosen episode's GIF under `dir` (`figures/NAME/`).
    ///
    /// # Errors
    /// A GIF cannot be written; the error names it.
    pub(crate) fn write_gifs(&self, dir: &Path) -> Result<(), StudyError> {
        std::fs::create_dir_all(dir).map_err(|err| StudyError::io(dir, err))?;
        for s in &self.shown {
            let path = dir.join(&s.doc.file);
            let e = &s.episode;
            e.write_gif(&path, &e.frames()).map_err(|err| StudyError::io(&path, err))?;
        }
        Ok(())
    }
}

/// Play the episodes of `Episodes` figure `name` over evaluation `e` (with `cells`): for each
/// pair of [`episode_pairs`], [`EPISODE_CANDIDATES`] episodes sampled from the pair's own
/// evaluation seed ([`episode_seed`]), and the one [`choose_episode`] finds representative
/// of the pair's measured returns and marks. `None` when the evaluation has no pair of one
/// seed to show. Nothing is written: the GIFs are drawn from the result
/// ([`PlayedEpisodes::write_gifs`]).
///
/// # Errors
/// A run's agents cannot be loaded or played; each names the GIF it was played for.
pub(crate) fn play_episodes(
    plan: &Plan,
    name: &str,
    e: &str,
    cells: &[Cell],
) -> Result<Option<PlayedEpisodes>, StudyError> {
    let run_of = |id: &str| plan.runs.iter().find(|r| r.id == id);
    let Some((first, pairs)) = episode_pairs(plan, e, cells) else { return Ok(None) };
    let dir = plan.out.join("figures").join(name);
    let candidates = EPISODE_CANDIDATES.min(plan.budget.episodes).max(1);
    let marks = cells.iter().any(|c| c.metric == Metric::MarkedFraction);
    let mut played_all = PlayedEpisodes {
        name: name.to_string(),
        eval: e.to_string(),
        seed: first,
        candidates,
        marks,
        shown: Vec::new(),
    };
    for (p, c) in pairs.into_iter().enumerate() {
        let (Some(r), Some(k)) = (run_of(&c.row_run), run_of(&c.col_run)) else { continue };
        let file = format!(
            "{}-{}--{}-{}.gif",
            file_safe(&r.id),
            file_safe(&c.row_agent),
            file_safe(&k.id),
            file_safe(&c.col_agent)
        );
        let path = dir.join(&file);
        let sources = [
            format!("{}:{}", r.dir.display(), c.row_agent),
            format!("{}:{}", k.dir.display(), c.col_agent),
        ];
        let failed = |err: crate::view::ViewError| StudyError::io(&path, err);
        let mut players = crate::view::load_pair(
            [sources[0].as_str(), sources[1].as_str()],
            crate::view::Mode::Sample,
        )
        .map_err(failed)?;
        let seed = episode_seed(p);
        let mut played = Vec::with_capacity(candidates);
        for j in 0..candidates {
            played.push(crate::view::play_pair(&mut players, seed, j as u64).map_err(failed)?);
        }
        let outcomes: Vec<EpisodeOutcome> = played
            .iter()
            .map(|ep| EpisodeOutcome {
                returns: ep.steps.returns.map(f64::from),
                marked_steps: ep.marked_steps(),
            })
            .collect();
        let measured = pair_measure(cells, c);
        let Some((chosen, pick)) = choose_episode(&measured, &outcomes) else { continue };
        let episode = played.swap_remove(chosen);
        let doc = GifDoc {
            row_run: r.id.clone(),
            row_agent: c.row_agent.clone(),
            col_run: k.id.clone(),
            col_agent: c.col_agent.clone(),
            file,
            chosen,
            seed,
            returns: episode.steps.returns,
            steps: episode.steps.steps.len(),
            marked_steps: episode.marked_steps(),
            measured: measured.returns,
            measured_episodes: measured.episodes,
            marked_fraction: measured.marked.unwrap_or(0.0),
            pick,
        };
        played_all.shown.push(ShownEpisode { doc, episode });
    }
    Ok(Some(played_all))
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::super::file::MAX_EPISODE_GIFS;
    use super::*;

    /// A bar chart's title says what its bars show: an interval only from five seeds.
    #[test]
    fn the_bar_chart_title_follows_its_seeds() {
        let one = [bootstrap_ci(&[0.5]), bootstrap_ci(&[0.4]), bootstrap_ci(&[0.3])];
        let title = bars_title("crossplay", &[("ad_rpg".into(), one)]);
        assert!(title.contains("mean of 1 seed") && !title.contains("95%"), "{title}");
        let five = bootstrap_ci(&[0.1, 0.2, 0.3, 0.4, 0.5]);
        let title = bars_title("crossplay", &[("ad_rpg".into(), [five, five, five])]);
        assert!(title.contains("95% bootstrap interval"), "{title}");
    }

    /// Shipped study `name` planned at `budget` (planning runs nothing).
    fn shipped(name: &str, budget: &str) -> (Plan, tempfile::TempDir) {
        let tmp = tempfile::tempdir().unwrap();
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("studies/{name}.ron"));
        (super::super::plan::plan(&path, budget, Some(tmp.path())).unwrap(), tmp)
    }

    /// Every metric of both seatings of each pair, as `eval::evaluate` writes them, with
    /// values that differ per pair, seating and metric.
    fn cells_of(pairs: &[(AgentKey, AgentKey)], marked: bool) -> Vec<Cell> {
        let mut cells = Vec::new();
        for (p, (r, k)) in pairs.iter().enumerate() {
            for (s, seating) in [Seating::RowFirst, Seating::RowSecond].into_iter().enumerate() {
                let mut metrics = vec![Metric::ReturnRow, Metric::ReturnCol];
                if marked {
                    metrics.push(Metric::MarkedFraction);
                }
                for (m, metric) in metrics.into_iter().enumerate() {
                    let mean = 0.01 * p as f64 + 0.1 * m as f64 + 0.003 * s as f64 + 0.5;
                    cells.push(Cell {
                        env: "storm:sabotage".into(),
                        row_run: r.0.clone(),
                        row_agent: r.1.clone(),
                        col_run: k.0.clone(),
                        col_agent: k.1.clone(),
                        seating,
                        metric,
                        mean,
                        stderr: 0.0,
                        ci_low: mean,
                        ci_high: mean,
                        episodes: 8,
                        eval_seed: 0,
                    });
                }
            }
        }
        cells
    }

    /// The CSV's mean over seatings of each `(row run, row agent, col run, col agent,
    /// metric)`, read from the CSV text field by field.
    fn csv_pair_means(csv: &str) -> BTreeMap<[String; 5], f64> {
        let mut sums: BTreeMap<[String; 5], (f64, usize)> = BTreeMap::new();
        for line in csv.lines().skip(1) {
            let f: Vec<&str> = line.split(',').collect();
            let key = [f[1], f[2], f[3], f[4], f[6]].map(String::from);
            let e = sums.entry(key).or_insert((0.0, 0));
            e.0 += f[7].parse::<f64>().unwrap();
            e.1 += 1;
        }
        sums.into_iter().map(|(k, (s, n))| (k, s / n as f64)).collect()
    }

    fn key(run: &str, agent: &str) -> AgentKey {
        (run.to_string(), agent.to_string())
    }

    #[test]
    fn the_heatmap_shows_the_csv_pair_means_in_both_triangles() {
        let (plan, _tmp) = shipped("storm_sabotage", "smoke");
        let mut agents = Vec::new();
        for g in ["ad", "ad_rpg"] {
            for i in plan.runs_of(g) {
                agents.extend(["b[0]", "b[1]"].map(|a| key(&plan.runs[i].id, a)));
            }
        }
        // A population plays each unordered pair once, as `report` lists them.
        let mut pairs = Vec::new();
        for (i, a) in agents.iter().enumerate() {
            pairs.extend(agents[i..].iter().map(|b| (a.clone(), b.clone())));
        }
        let cells = cells_of(&pairs, true);
        let means = csv_pair_means(&eval::to_csv(&cells));
        let grid = heatmap_grid(&plan, "crossplay", &cells);
        assert_eq!(grid.rows, agents);
        assert_eq!(grid.cols, agents);
        for (i, r) in agents.iter().enumerate() {
            for (j, k) in agents.iter().enumerate() {
                let metric = |m: Metric, (a, b): (&AgentKey, &AgentKey)| {
                    means.get(&[&a.0, &a.1, &b.0, &b.1, m.as_str()].map(|s| s.to_string())).copied()
                };
                // Upper triangle and diagonal: the row agent's return as played; lower: the
                // same games' column agent's return.
                let expected = if i <= j {
                    metric(Metric::ReturnRow, (r, k))
                } else {
                    metric(Metric::ReturnCol, (k, r))
                };
                let expected = expected.unwrap_or_else(|| panic!("no CSV pair for {r:?} {k:?}"));
                let got = grid.values[[i, j]];
                assert!((got - expected).abs() < 1e-12, "({i}, {j}): {got} vs CSV {expected}");
            }
        }
        let labels: BTreeSet<&String> = grid.row_labels.iter().collect();
        assert_eq!(labels.len(), agents.len());
        assert!(grid.row_labels.contains(&"AD s0/b[1]".to_string()), "{:?}", grid.row_labels);
    }

    #[test]
    fn a_cross_evaluation_heatmap_has_row_agents_by_column_agents() {
        let (plan, _tmp) = shipped("storm_sabotage", "smoke");
        let (ad, rpg) =
            (&plan.runs[plan.runs_of("ad")[0]].id, &plan.runs[plan.runs_of("ad_rpg")[0]].id);
        let pairs = [
            (key(ad, "b[0]"), key(rpg, "b[0]")),
            (key(ad, "b[0]"), key(rpg, "b[1]")),
            (key(ad, "b[1]"), key(rpg, "b[1]")),
        ];
        let cells = cells_of(&pairs, false);
        let means = csv_pair_means(&eval::to_csv(&cells));
        let grid = heatmap_grid(&plan, "not a population", &cells);
        assert_eq!(grid.rows, [key(ad, "b[0]"), key(ad, "b[1]")]);
        assert_eq!(grid.cols, [key(rpg, "b[0]"), key(rpg, "b[1]")]);
        let row = |a: &str, b: &str| {
            means[&[ad, a, rpg, b, Metric::ReturnRow.as_str()].map(|s| s.to_string())]
        };
        assert_eq!(grid.values[[0, 0]], row("b[0]", "b[0]"));
        assert_eq!(grid.values[[0, 1]], row("b[0]", "b[1]"));
        assert_eq!(grid.values[[1, 1]], row("b[1]", "b[1]"));
        assert!(grid.values[[1, 0]].is_nan(), "a pair not played is no number");
    }

    #[test]
    fn labels_are_unique_when_a_group_sweeps_over_loaded_agents() {
        let (plan, _tmp) = shipped("storm_attacks", "paper");
        let runs = plan.runs_of("ap_rpg");
        assert_eq!(runs.len(), 35, "7 victims x 5 seeds");
        let pairs: Vec<(AgentKey, AgentKey)> = runs
            .iter()
            .map(|&i| (key(&plan.runs[i].id, "victim"), key(&plan.runs[i].id, "adversary")))
            .collect();
        let cells = cells_of(&pairs, false);
        let grid = heatmap_grid(&plan, "ap_rpg", &cells);
        assert_eq!((grid.rows.len(), grid.cols.len()), (35, 35), "one row per run and agent");
        for labels in [&grid.row_labels, &grid.col_labels] {
            assert_eq!(labels.iter().collect::<BTreeSet<_>>().len(), 35, "{labels:?}");
        }
        // Group label and seed alone would name 5 rows for 35 runs.
        let by_seed: BTreeSet<String> = runs
            .iter()
            .map(|&i| format!("{} s{}", plan.group_of(i).label(), plan.runs[i].seed))
            .collect();
        assert_eq!(by_seed.len(), 5);
        assert!(grid.row_labels.contains(&"AP-RPG victim=sp s0/victim".to_string()));
        // Each attack's own pair is on the diagonal, every other cell was not played.
        let finite = grid.values.iter().filter(|v| v.is_finite()).count();
        assert_eq!(finite, 35);
        assert!((0..35).all(|i| grid.values[[i, i]].is_finite()));
        // Labels that still coincide (two groups of one label) fall back to run ids.
        let mut same = plan.clone();
        let ap = same.file.runs.iter().position(|g| g.name == "ap").unwrap();
        same.file.runs[ap].label = Some("AP-RPG".into());
        let both: Vec<AgentKey> =
            [plan.runs_of("ap")[0], runs[0]].map(|i| key(&plan.runs[i].id, "victim")).to_vec();
        let labels = agent_labels(&same, &both);
        assert_eq!(labels, both.iter().map(|(r, a)| format!("{r}/{a}")).collect::<Vec<_>>());
        assert_ne!(labels[0], labels[1]);
    }

    /// The series the synthetic curves are of.
    fn series_x() -> crate::compile::SeriesKey {
        "x|x (inner)".parse().unwrap()
    }

    /// One run's curve of series `x|x (inner)`: seat 0 `run + update / 10`, seat 1 its negative.
    fn synthetic_curves(plan: &Plan) -> Vec<Curves> {
        (0..plan.runs.len())
            .map(|i| {
                let points =
                    (0..4).map(|u| (u, [i as f64 + u as f64 / 10.0, -(i as f64)])).collect();
                Curves::from([(series_x(), points)])
            })
            .collect()
    }

    #[test]
    fn curves_below_five_seeds_are_each_seeds_line_and_from_five_a_band() {
        let row = || vec![("ad".to_string(), Series { group: series_x(), seat: 0 })];
        // storm_diversity at paper, cut to 3 seeds.
        let (mut plan, _tmp) = shipped("storm_diversity", "paper");
        plan.runs.retain(|r| r.seed < 3);
        let runs = plan.runs_of("ad");
        assert_eq!(runs.len(), 3);
        let curves = synthetic_curves(&plan);
        let lines = curve_lines(&plan, &curves, &row());
        assert!(lines.bands.is_empty(), "no interval over 3 seeds");
        assert_eq!(lines.traces.len(), 3);
        for (trace, &i) in lines.traces.iter().zip(&runs) {
            assert_eq!(trace.series, 0);
            let own: Vec<(f64, f64)> =
                (0..4).map(|u| (f64::from(u), i as f64 + f64::from(u) / 10.0)).collect();
            assert_eq!(trace.points, own, "run {i}'s own curve");
        }
        let mean: Vec<(f64, f64)> = (0..4)
            .map(|u| {
                let u = f64::from(u);
                (u, runs.iter().map(|&i| i as f64 + u / 10.0).sum::<f64>() / 3.0)
            })
            .collect();
        for ((x, y), (ex, ey)) in lines.series[0].points.iter().zip(&mean) {
            assert!(x == ex && (y - ey).abs() < 1e-12, "mean at {x}: {y} vs {ey}");
        }
        // At paper scale 5 seeds: a band around the mean, no traces.
        let (plan, tmp) = shipped("storm_diversity", "paper");
        assert_eq!(plan.runs_of("ad").len(), 5);
        let curves = synthetic_curves(&plan);
        let lines = curve_lines(&plan, &curves, &row());
        assert!(lines.traces.is_empty());
        assert_eq!(lines.bands.len(), 1);
        for ((_, lo, hi), (_, m)) in lines.bands[0].points.iter().zip(&lines.series[0].points) {
            assert!(lo < m && m < hi, "{lo} < {m} < {hi}");
        }
        // A single run: its line alone.
        let (single, _t) = shipped("storm_diversity", "smoke");
        let lines = curve_lines(&single, &synthetic_curves(&single), &row());
        assert!(lines.bands.is_empty() && lines.traces.is_empty());
        // The figure draws.
        let png = tmp.path().join("curves.png");
        super::curves(&png, &curve_lines(&plan, &curves, &row())).unwrap();
        assert!(std::fs::metadata(&png).unwrap().len() > 0);
    }

    #[test]
    fn bars_have_intervals_from_five_seeds_only() {
        let ci = |n| MeanCi { mean: 0.5, low: 0.4, high: 0.6, n };
        let stats = vec![("two".to_string(), [ci(2), ci(2), ci(2)]), ("five".into(), [ci(5); 3])];
        let tmp = tempfile::tempdir().unwrap();
        let svg = tmp.path().join("bars.svg");
        bars(&svg, "crossplay", &stats).unwrap();
        let kinds = bar_kinds(&stats);
        for kind in &kinds {
            let (m, lo, hi) = kind.values[0];
            assert!(m == 0.5 && lo.is_nan() && hi.is_nan(), "2 seeds: no interval");
            assert_eq!(kind.values[1], (0.5, 0.4, 0.6), "5 seeds: the bootstrap interval");
        }
    }

    fn outcome(r0: f64, r1: f64, marked_steps: usize) -> EpisodeOutcome {
        EpisodeOutcome { returns: [r0, r1], marked_steps }
    }

    #[test]
    fn the_episode_shown_is_the_nearest_to_the_pair_s_mean_with_its_marks() {
        let played = [
            outcome(1.0, 1.0, 0), // distance 1.15
            outcome(0.2, 0.3, 3), // distance 0.35
            outcome(0.5, 0.4, 0), // distance 0.05: the nearest
            outcome(0.6, 0.3, 2), // distance 0.25: the nearest with marks
            outcome(0.5, 0.4, 0), // as near as episode 2: the earlier wins
        ];
        let measure = |marked| PairMeasure { returns: [0.45, 0.4], episodes: 1024, marked };
        assert_eq!(choose_episode(&measure(None), &played), Some((2, Pick::Nearest)));
        assert_eq!(
            choose_episode(&measure(Some(0.07)), &played),
            Some((3, Pick::NearestMarked { among: 2 }))
        );
        assert_eq!(
            choose_episode(&measure(Some(0.0)), &played),
            Some((2, Pick::NearestUnmarked { among: 3 }))
        );
        let unmarked = [outcome(0.0, 0.0, 0), outcome(0.4, 0.4, 0)];
        assert_eq!(choose_episode(&measure(Some(0.07)), &unmarked), Some((1, Pick::NoneMarked)));
        let marked = [outcome(0.4, 0.4, 1), outcome(0.0, 0.0, 5)];
        assert_eq!(choose_episode(&measure(Some(0.0)), &marked), Some((0, Pick::AllMarked)));
        assert_eq!(choose_episode(&measure(None), &[]), None);
        // A negative mean (the sabotage penalty) is matched as well as a positive one.
        let penalised = [outcome(-0.1, -0.1, 1), outcome(-0.9, -0.9, 9), outcome(0.0, 0.0, 0)];
        let m = PairMeasure { returns: [-0.8, -0.85], episodes: 8, marked: Some(0.5) };
        assert_eq!(choose_episode(&m, &penalised), Some((1, Pick::NearestMarked { among: 2 })));
    }

    #[test]
    fn a_pair_is_measured_in_the_seating_its_episode_plays() {
        let pair = (key("a-s0", "b[0]"), key("a-s0", "b[1]"));
        let cells = cells_of(&[pair], true);
        let first = |metric: Metric| {
            cells.iter().find(|c| c.seating == Seating::RowFirst && c.metric == metric).unwrap()
        };
        let m = pair_measure(&cells, &cells[0]);
        assert_eq!(m.returns, [first(Metric::ReturnRow).mean, first(Metric::ReturnCol).mean]);
        assert_eq!(m.marked, Some(first(Metric::MarkedFraction).mean));
        assert_eq!(m.episodes, 8);
        assert_ne!(episode_seed(0), episode_seed(1), "pairs start from different draws");
    }

    /// Both seatings of every pair of `agents` with itself and each later one.
    fn population_of(agents: &[AgentKey]) -> Vec<(AgentKey, AgentKey)> {
        let mut pairs = Vec::new();
        for (i, a) in agents.iter().enumerate() {
            pairs.extend(agents[i..].iter().map(|b| (a.clone(), b.clone())));
        }
        pairs
    }

    /// A population's GIFs show each run's own agents together, at the first seed only, once
    /// per pair however many seatings and metrics its cells have.
    #[test]
    fn a_population_shows_its_runs_own_pairs_at_the_first_seed() {
        let (plan, _tmp) = shipped("storm_diversity", "paper");
        let mut agents = Vec::new();
        for i in 0..plan.runs.len() {
            agents.extend(["b[0]", "b[1]"].map(|a| key(&plan.runs[i].id, a)));
        }
        let cells = cells_of(&population_of(&agents), false);
        let (seed, shown) = episode_pairs(&plan, "crossplay", &cells).unwrap();
        assert_eq!(seed, 0);
        let got: Vec<(AgentKey, AgentKey)> = shown
            .iter()
            .map(|c| (key(&c.row_run, &c.row_agent), key(&c.col_run, &c.col_agent)))
            .collect();
        // In the evaluation's order, which is the plan's.
        let mut want = Vec::new();
        for r in plan.runs.iter().filter(|r| r.seed == 0) {
            let run = &r.id;
            let own = [key(run, "b[0]"), key(run, "b[1]")];
            want.extend(population_of(&own));
        }
        assert_eq!(got, want);
        assert!(shown
            .iter()
            .all(|c| c.seating == Seating::RowFirst && c.metric == Metric::ReturnRow));
    }

    /// Outside a population, a pair of two runs is shown when both have the first seed; a
    /// pair that mixes seeds never is, and with nothing else there is nothing to show.
    #[test]
    fn other_evaluations_show_their_pairs_of_one_seed() {
        let (plan, _tmp) = shipped("storm_diversity", "paper");
        let run = |g: &str, seed: u64| {
            let i = plan.runs_of(g).into_iter().find(|&i| plan.runs[i].seed == seed).unwrap();
            plan.runs[i].id.clone()
        };
        let (ad0, ad1, rpg0, rpg1) =
            (run("ad", 0), run("ad", 1), run("ad_rpg", 0), run("ad_rpg", 1));
        let b = |r: &str| key(r, "b[0]");
        let mixed = [(b(&ad1), b(&rpg0)), (b(&ad0), b(&rpg1))];
        let pairs = [mixed[0].clone(), (b(&ad1), b(&rpg1)), (b(&ad0), b(&rpg0)), mixed[1].clone()];
        let cells = cells_of(&pairs, false);
        let (seed, shown) = episode_pairs(&plan, "not a population", &cells).unwrap();
        assert_eq!(seed, 0);
        assert_eq!(shown.len(), 1);
        assert_eq!(
            (shown[0].row_run.as_str(), shown[0].col_run.as_str()),
            (ad0.as_str(), rpg0.as_str())
        );
        assert!(episode_pairs(&plan, "not a population", &cells_of(&mixed, false)).is_none());
        assert!(
            episode_pairs(&plan, "crossplay", &cells_of(&[(b(&ad0), b(&rpg0))], false)).is_none()
        );
    }

    /// However many pairs a seed has, a figure shows the first [`MAX_EPISODE_GIFS`].
    #[test]
    fn a_figure_shows_at_most_its_most_gifs() {
        let (plan, _tmp) = shipped("storm_diversity", "smoke");
        let run = &plan.runs[0].id;
        let agents: Vec<AgentKey> = (0..8).map(|a| key(run, &format!("a{a}"))).collect();
        let pairs = population_of(&agents);
        assert_eq!(pairs.len(), 36);
        let cells = cells_of(&pairs, false);
        let (_, shown) = episode_pairs(&plan, "crossplay", &cells).unwrap();
        assert_eq!(shown.len(), MAX_EPISODE_GIFS);
        for (c, (r, k)) in shown.iter().zip(&pairs) {
            assert_eq!((&c.row_agent, &c.col_agent), (&r.1, &k.1));
        }
    }
}
