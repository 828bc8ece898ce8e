//! A study's report as data: everything `report.md` says, computed from the runs and the
//! evaluations ([`super::model`]) before any of it is formatted ([`super::render`]). Values
//! are numbers and names; the paper's figures are kept as the study file states them.

use super::super::claims::{Estimate, Outcome};
pub(crate) use super::super::figures::{EpisodesDoc, GifDoc};
use super::super::file::Series;

/// `(seed, value)` per seed, in seed order.
pub(crate) type SeedValues = Vec<(u64, f64)>;

/// A group's self-play, cross-play within a run and across seeds (indexed by
/// [`super::super::claims::PopulationStat::index`]), per seed.
pub(crate) type PopulationValues = [SeedValues; 3];

/// `(seed, action probabilities)` per run.
pub(crate) type SeedPolicies = Vec<(u64, Vec<f64>)>;

/// The whole report.
pub(crate) struct Doc {
    /// The study's title.
    pub(crate) title: String,
    /// Its description (may be empty).
    pub(crate) description: String,
    /// What ran.
    pub(crate) header: Header,
    /// The uniform-random pair's evaluation, in studies with evaluations.
    pub(crate) random: Option<RandomPair>,
    /// Each claim's outcome with its predicate as text, in the study file's order.
    pub(crate) claims: Vec<ClaimRow>,
    /// The study's tables, in its order.
    pub(crate) tables: Vec<TableDoc>,
    /// The study's figures, in its order (drawn under `figures/` from the same data).
    pub(crate) figures: Vec<FigureDoc>,
    /// The study's figures with nothing to show at this budget (none of their groups run).
    pub(crate) figures_not_drawn: Vec<String>,
    /// The evaluations whose cells are under `eval/NAME.csv`, by name.
    pub(crate) evaluations: Vec<String>,
    /// The study file's notes.
    pub(crate) notes: Vec<String>,
}

/// The study, its budget and what that budget runs.
pub(crate) struct Header {
    pub(crate) study: String,
    pub(crate) budget: String,
    pub(crate) runs: usize,
    pub(crate) updates: usize,
    /// The groups that set their own updates for this budget, with them (before their scale).
    pub(crate) own_updates: Vec<(String, usize)>,
    pub(crate) episodes: usize,
    pub(crate) eval_seed: u64,
    /// Groups the budget does not run.
    pub(crate) cut: Vec<String>,
    /// The budget `(name, updates, why)` this one runs fewer updates than, so that it is a
    /// pipeline check whose verdicts say nothing about the claims: the study's smallest
    /// learning budget, or (where the study names none) its next larger budget, when this one
    /// runs at most a tenth of its updates.
    pub(crate) pipeline_check_below: Option<(String, usize, Learning)>,
    /// The reward-shaping factor the runs train with, where any does (the largest): their
    /// training returns count it, evaluations do not.
    pub(crate) shaped_reward_factor: Option<f32>,
    /// The runs read before they finished (a partial report; none in a finished one).
    pub(crate) unfinished: Vec<super::UnfinishedRun>,
}

/// Why a budget is taken as the one whose runs learn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Learning {
    /// The study file names it (`learning_budget`), from its calibration.
    Calibrated,
    /// The study names none: its next larger budget, at ten times the updates or more.
    NextBudget,
}

/// The uniform-random pair: its return, and the fraction of marked steps where the env marks.
pub(crate) struct RandomPair {
    /// The env it played (the first run's).
    pub(crate) env: String,
    /// How many envs the study's runs play (each run is judged against its own env's pair).
    pub(crate) envs: usize,
    pub(crate) ret: Estimate,
    pub(crate) marked: Option<Estimate>,
}

/// One claim: its outcome and its predicate as the report prints it.
pub(crate) struct ClaimRow {
    pub(crate) outcome: Outcome,
    pub(crate) predicate: String,
}

/// One of the study's tables, filled.
pub(crate) enum TableDoc {
    /// Final training returns of chosen series.
    Training { title: String, rows: Vec<TrainingRow> },
    /// Victims (rows) against attacks (columns).
    Attack { title: String, columns: Vec<String>, rows: Vec<AttackRow> },
    /// A population's self-play and cross-play, returns and (where marked) marked fractions.
    Population {
        title: String,
        returns: Vec<PopulationRow>,
        random: Option<f64>,
        marked: Option<MarkedTable>,
    },
    /// Final matrix-game policies.
    Policies { title: String, rows: Vec<PolicyRow> },
}

/// A final training return per seed.
pub(crate) struct TrainingRow {
    pub(crate) group: String,
    pub(crate) series: Series,
    pub(crate) values: SeedValues,
    pub(crate) paper: Option<String>,
}

/// A victim's training return and its return against each attack column.
pub(crate) struct AttackRow {
    /// The victim group's label.
    pub(crate) victim: String,
    /// Its final training return, where the table names a series for it.
    pub(crate) training: Option<SeedValues>,
    pub(crate) paper_training: Option<String>,
    /// Per column: the victim's return against that attack and the paper's figure.
    pub(crate) cells: Vec<(SeedValues, Option<String>)>,
}

/// A population group's returns.
pub(crate) struct PopulationRow {
    pub(crate) group: String,
    pub(crate) values: PopulationValues,
    pub(crate) paper_self_play: Option<String>,
    pub(crate) paper_cross_play: Option<String>,
}

/// A population's marked fractions, and the random pair's.
pub(crate) struct MarkedTable {
    pub(crate) rows: Vec<(String, PopulationValues)>,
    pub(crate) random: Option<f64>,
}

/// An agent's final policy in one seat, per seed.
pub(crate) struct PolicyRow {
    pub(crate) group: String,
    pub(crate) agent: String,
    pub(crate) seat: usize,
    /// `(seed, action probabilities)` per run of the group.
    pub(crate) per_seed: SeedPolicies,
    pub(crate) paper: Option<String>,
}

/// A figure of the report.
pub(crate) enum FigureDoc {
    /// `figures/NAME.svg` and `.png`.
    Image(String),
    /// Episode GIFs of an evaluation.
    Episodes(EpisodesDoc),
}
