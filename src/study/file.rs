//! The study file (`studies/NAME.ron`): what to train, what to evaluate and what the report
//! shows. Plain serde types; unknown keys are errors. Paths are relative to the file's folder.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::claims::Claim;
pub use super::claims::Series;
use super::StudyError;

/// A study: groups of runs, evaluations between their agents, and the report's tables and
/// figures, at named budgets.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(rename = "Study")]
pub struct StudyFile {
    /// Shown at the top of the report.
    pub title: String,
    /// What the study reproduces (the paper's section, figure or table).
    #[serde(default)]
    pub description: String,
    /// Env of every group that names none.
    #[serde(default)]
    pub env: Option<String>,
    /// Budgets by name (`smoke`, `small`, `paper`).
    pub budgets: BTreeMap<String, Budget>,
    /// The smallest budget whose runs learn, by the study's calibration (how many updates
    /// until a run's return clears the random pair's): a report at a budget of fewer updates
    /// opens with a banner that its verdicts say nothing about the claims. Absent, a budget of
    /// at most a tenth of the next larger budget's updates gets the banner.
    #[serde(default)]
    pub learning_budget: Option<String>,
    /// Groups of runs.
    pub runs: Vec<Group>,
    /// Evaluations between agents of the groups.
    #[serde(default)]
    pub evaluations: Vec<Evaluation>,
    /// Tables of the report.
    #[serde(default)]
    pub tables: Vec<Table>,
    /// Figures of the report.
    #[serde(default)]
    pub figures: Vec<Figure>,
    /// The paper's claims this study tests, each a predicate the report computes a verdict
    /// of ([`super::claims`]).
    #[serde(default)]
    pub claims: Vec<Claim>,
    /// Notes copied into the report (what is not reproduced, what comes later).
    #[serde(default)]
    pub notes: Vec<String>,
}

/// How much compute a budget spends.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Budget {
    /// Updates of every run (times its group's `scale`).
    pub updates: usize,
    /// Use only the first this many seeds of each group (all when absent).
    #[serde(default)]
    pub seeds: Option<usize>,
    /// Episodes per pair and seating of every evaluation.
    #[serde(default = "default_episodes")]
    pub episodes: usize,
    /// Config keys every run gets at this budget (e.g. `num_envs`), over the groups' own.
    #[serde(default, deserialize_with = "config_values")]
    pub config: BTreeMap<String, ron::Value>,
    /// Spec params every run gets at this budget (`--set k=v`), over the groups' own: for a
    /// budget at another paper's or code's setting (the reference code's cross-play weight).
    #[serde(default)]
    pub set: BTreeMap<String, f64>,
    /// Run only these groups at this budget (all when absent); a load sweep keeps the
    /// sources among them. For budgets that cut groups rather than updates.
    #[serde(default)]
    pub groups: Option<Vec<String>>,
}

fn default_episodes() -> usize {
    crate::eval::DEFAULT_EPISODES
}

/// A group of runs: one spec on one env, swept over seeds and over any `--set` param, config
/// key or the run a fixed agent is loaded from (cartesian product).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Group {
    /// Unique name; run ids start with it.
    pub name: String,
    /// Spec file.
    pub spec: PathBuf,
    /// Env (default: the study's).
    #[serde(default)]
    pub env: Option<String>,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Spec params (`--set k=v`).
    #[serde(default)]
    pub set: BTreeMap<String, f64>,
    /// Config keys (written into the run's `--config` file).
    #[serde(default, deserialize_with = "config_values")]
    pub config: BTreeMap<String, ron::Value>,
    /// Swept keys: `set.NAME` or `config.KEY`, each with its values.
    #[serde(default, deserialize_with = "swept_values")]
    pub sweep: BTreeMap<SweepKey, Vec<ron::Value>>,
    /// Fixed agents: agent name to the groups it is loaded from (`GROUP` or `GROUP:AGENT`);
    /// several sources are a sweep. A run loads from the source's run of the same seed.
    #[serde(default)]
    pub load: BTreeMap<String, Vec<String>>,
    /// Multiplies the budget's updates (e.g. 3 for the baselines that need 3× updates).
    #[serde(default = "one")]
    pub scale: f64,
    /// Updates per budget name for this group, instead of the budget's (times `scale`).
    #[serde(default)]
    pub updates: BTreeMap<String, usize>,
    /// How the report names the group (default: its name).
    #[serde(default)]
    pub label: Option<String>,
}

fn one() -> f64 {
    1.0
}

/// A config value as written: RON, where a bare name (`Relu`, `adam`) is an enum variant as in
/// a `--config` file, kept as [`ron::Value::String`] (no config key takes a string) so that
/// [`super::plan::config_text`] writes it back bare.
fn config_value<E: serde::de::Error>(raw: &ron::value::RawValue) -> Result<ron::Value, E> {
    let text = raw.get_ron().trim();
    let is_name = text.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && text.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    if is_name && !["true", "false", "None", "inf", "NaN"].contains(&text) {
        return Ok(ron::Value::String(text.to_string()));
    }
    raw.into_rust::<ron::Value>().map_err(E::custom)
}

fn config_values<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<BTreeMap<String, ron::Value>, D::Error> {
    let raw = BTreeMap::<String, Box<ron::value::RawValue>>::deserialize(d)?;
    raw.into_iter().map(|(k, v)| Ok((k, config_value(&v)?))).collect()
}

fn swept_values<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<BTreeMap<SweepKey, Vec<ron::Value>>, D::Error> {
    let raw = BTreeMap::<String, Vec<Box<ron::value::RawValue>>>::deserialize(d)?;
    raw.into_iter()
        .map(|(k, vs)| {
            let key = SweepKey::parse(&k).ok_or_else(|| {
                serde::de::Error::custom(format!(
                    "sweep key `{k}`: sweep keys are `set.PARAM` or `config.KEY`"
                ))
            })?;
            Ok((key, vs.iter().map(|v| config_value(v)).collect::<Result<_, _>>()?))
        })
        .collect()
}

/// What one sweep axis varies, parsed once from its key. The variants are in the order of
/// their keys' spelling (`config.` < `load.` < `set.`), so maps keyed by them iterate as
/// maps keyed by the text did.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum SweepKey {
    /// `config.KEY`: a config key.
    Config(String),
    /// `load.AGENT`: the source group fixed agent `AGENT` is loaded from (a `load` with
    /// several sources; never written under `sweep`).
    Load(String),
    /// `set.PARAM`: a spec param.
    Set(String),
}

impl SweepKey {
    /// A `sweep` key of a study file: `set.PARAM` or `config.KEY`.
    pub fn parse(key: &str) -> Option<Self> {
        match key.split_once('.')? {
            ("set", p) => Some(SweepKey::Set(p.into())),
            ("config", k) => Some(SweepKey::Config(k.into())),
            _ => None,
        }
    }

    /// The param, config key or agent: what run ids and labels show.
    pub fn name(&self) -> &str {
        match self {
            SweepKey::Config(n) | SweepKey::Load(n) | SweepKey::Set(n) => n,
        }
    }
}

impl std::fmt::Display for SweepKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kind = match self {
            SweepKey::Config(_) => "config",
            SweepKey::Load(_) => "load",
            SweepKey::Set(_) => "set",
        };
        write!(f, "{kind}.{}", self.name())
    }
}

impl Group {
    /// The report's name of the group.
    pub fn label(&self) -> &str {
        self.label.as_deref().unwrap_or(&self.name)
    }

    /// The updates this group runs at budget `name` (`budget`), before its `scale`: its own
    /// for that budget where it sets them, else the budget's.
    pub fn updates_at(&self, name: &str, budget: &Budget) -> usize {
        self.updates.get(name).copied().unwrap_or(budget.updates)
    }
}

/// An evaluation: pairs of agents played for the budget's episodes in both seatings.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Evaluation {
    /// Every pair of the kept agents of every run of `groups` (a population's cross-play).
    Population {
        /// Name (its CSV is `eval/NAME.csv`).
        name: String,
        /// The groups.
        groups: Vec<String>,
    },
    /// Each run's `row` agent with its own `col` agent (a victim and its attacker).
    Within {
        /// Name.
        name: String,
        /// The groups whose runs are evaluated.
        groups: Vec<String>,
        /// Row agent (e.g. the fixed victim).
        row: String,
        /// Column agent (e.g. the adversary).
        col: String,
    },
    /// Every run of `rows` against every run of `cols` (same seed only when `same_seed`).
    Cross {
        /// Name.
        name: String,
        /// Row groups.
        rows: Vec<String>,
        /// Row agent of each row run.
        row_agent: String,
        /// Column groups.
        cols: Vec<String>,
        /// Column agent.
        col_agent: String,
        /// Pair only runs of the same seed.
        #[serde(default)]
        same_seed: bool,
    },
}

impl Evaluation {
    /// Its name.
    pub fn name(&self) -> &str {
        match self {
            Evaluation::Population { name, .. }
            | Evaluation::Within { name, .. }
            | Evaluation::Cross { name, .. } => name,
        }
    }
}

/// A table of the report.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Table {
    /// Final training return (mean of the last tenth of updates) per group, over seeds.
    Training {
        /// Heading.
        title: String,
        /// Rows: group and the series it reads.
        rows: Vec<(String, Series)>,
        /// The paper's number per group.
        #[serde(default)]
        paper: BTreeMap<String, String>,
    },
    /// `Within` evaluations: rows = the groups fixed agents were loaded from, columns = the
    /// evaluated groups; cell = the row agent's return, mean over seeds and seatings.
    Attack {
        /// Heading.
        title: String,
        /// The `Within` evaluations, one or more columns each.
        evals: Vec<String>,
        /// The victims' training column: group → series.
        #[serde(default)]
        training: BTreeMap<String, Series>,
        /// The paper's numbers, `"ROW/COL"` (COL `training` for the training column).
        #[serde(default)]
        paper: BTreeMap<String, String>,
    },
    /// A `Population` evaluation: per group, self-play (an agent with itself), cross-play
    /// within a run (its agents with each other) and across runs.
    Population {
        /// Heading.
        title: String,
        /// The `Population` evaluation.
        eval: String,
        /// The paper's numbers, `"GROUP/sp"`, `"GROUP/xp"`.
        #[serde(default)]
        paper: BTreeMap<String, String>,
    },
    /// Matrix games: each agent's most likely action per seat in the final policy
    /// (the run's summary), with its probability over seeds.
    Policies {
        /// Heading.
        title: String,
        /// Groups.
        groups: Vec<String>,
        /// The paper's claim per group.
        #[serde(default)]
        paper: BTreeMap<String, String>,
    },
}

/// A figure of the report (SVG and PNG).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Figure {
    /// Training curves: per group and series, the mean over seeds with its 95% interval.
    Curves {
        /// File stem.
        name: String,
        /// Groups and the series each shows.
        rows: Vec<(String, Series)>,
    },
    /// A cross-play heatmap of an evaluation (row agent's return, seatings averaged);
    /// agents are labelled by group so the algorithm blocks show.
    Heatmap {
        /// File stem.
        name: String,
        /// The evaluation.
        eval: String,
    },
    /// Bars per group of a `Population` evaluation: self-play, within-run and across-run
    /// cross-play, each with its 95% interval over seeds.
    Bars {
        /// File stem.
        name: String,
        /// The evaluation.
        eval: String,
    },
    /// One animated GIF per pair an evaluation plays at the study's first seed (a run's
    /// agents with each other in a population; each victim with its attacker), so a reader
    /// sees the behaviour behind a number; at most [`MAX_EPISODE_GIFS`].
    Episodes {
        /// Folder under `figures/`.
        name: String,
        /// The evaluation.
        eval: String,
    },
}

/// The most GIFs one [`Figure::Episodes`] writes.
pub const MAX_EPISODE_GIFS: usize = 24;

/// Read and parse a study file.
///
/// # Errors
/// Unreadable files (missing, not a regular file, over [`crate::io::MAX_INPUT_BYTES`], not
/// UTF-8) and any parse error (unknown keys included), naming the file.
pub fn read(path: &Path) -> Result<StudyFile, StudyError> {
    // The capped reader: a device or FIFO would never end or block.
    let text = crate::io::read_text(path, crate::io::MAX_INPUT_BYTES).map_err(|e| {
        let reason = match &e {
            crate::io::InputError::Open { reason, .. } => format!("cannot read: {reason}"),
            other => crate::train::config::input_reason(other),
        };
        StudyError::at(path, "", reason)
    })?;
    let refused = |field: &str, e: ron::error::SpannedError| {
        StudyError::at(path, field, crate::train::config::ron_error(&e))
    };
    let options = crate::train::config::ron_options();
    let mut de =
        ron::Deserializer::from_str_with_options(&text, &options).map_err(|e| refused("", e))?;
    // Through the path tracker, so that a value of the wrong kind is named by its field
    // (`figures[0].rows[0][1].group`) as well as its position.
    let file = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let field = field_path(e.path());
        refused(&field, de.span_error(e.into_inner()))
    })?;
    de.end().map_err(|e| refused("", de.span_error(e)))?;
    Ok(file)
}

/// A study file's field as its errors name it, `figures[0].rows[0][1].group`: fields and
/// indices, without the enum variants between them (the plan's checks name fields so too).
fn field_path(path: &serde_path_to_error::Path) -> String {
    use serde_path_to_error::Segment;
    let mut field = String::new();
    for segment in path.iter() {
        match segment {
            Segment::Seq { index } => field.push_str(&format!("[{index}]")),
            Segment::Map { key } => {
                if !field.is_empty() {
                    field.push('.');
                }
                field.push_str(key);
            }
            Segment::Enum { .. } | Segment::Unknown => {}
        }
    }
    field
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compile::Role;

    /// An attack's cell is its victim against its attacker: in every shipped study, a
    /// `Within` evaluation of a group whose spec has a manipulator pairs the spec's fixed
    /// victim (row) with the base that manipulator shapes (column), never with another base
    /// of the spec (PAIRED-A-RPG's antagonist is a learner, not the attack).
    #[test]
    fn attack_evaluations_pair_the_victim_with_the_attacker() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("studies");
        let mut checked = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let study = read(&path).unwrap();
            for e in &study.evaluations {
                let Evaluation::Within { name, groups, row, col } = e else { continue };
                for g in groups {
                    let group = study.runs.iter().find(|r| &r.name == g).unwrap();
                    let spec = dir.join(&group.spec);
                    let schedule = crate::compile::compile_file(&spec, &[]).unwrap();
                    let role = |n: &str| {
                        schedule.agents.iter().find(|a| a.name == n).map(|a| a.role.clone())
                    };
                    let shaped: Vec<&str> = (schedule.agents.iter())
                        .filter_map(|a| match a.role {
                            Role::Manipulator { shapes } => Some(&*schedule.agents[shapes].name),
                            _ => None,
                        })
                        .collect();
                    let at = format!("{}: evaluation `{name}`", path.display());
                    assert_eq!(role(row), Some(Role::Fixed), "{at}: row `{row}` is no victim");
                    if !shaped.is_empty() {
                        assert!(shaped.contains(&col.as_str()), "{at}: `{col}` is no attacker");
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked >= 3, "the shipped studies' RPG attacks: {checked}");
    }
}
