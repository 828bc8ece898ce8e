//! Planning: a study file at one budget becomes a list of runs with stable ids, their fixed
//! agents resolved to other runs, and dependency waves. Every check runs here, before anything
//! is launched, and each error names the file and the field: [`plan`] orders the work, the
//! expansion of groups into runs is in `expand`, the checks are in `validate`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use petgraph::graph::DiGraph;

use super::file::{self, Budget, Evaluation, Figure, Group, StudyFile, SweepKey, Table};
use super::StudyError;
use crate::compile::Role;
use crate::train::config::MAX_UPDATES;
use crate::train::ConfigFile;

mod expand;
mod validate;

use expand::*;
pub use validate::EVAL_MEMORY_GIB;
use validate::*;

/// A fixed agent of a run and where it comes from.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedLoad {
    /// The fixed agent of this run's spec.
    pub agent: String,
    /// Index of the run it is loaded from.
    pub run: usize,
    /// The agent of that run, when it is named.
    pub source_agent: Option<String>,
}

/// One `rpgc train` process.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedRun {
    /// Stable id from the group, the swept values and the seed; also its dir name.
    pub id: String,
    /// Index of its group in the study file.
    pub group: usize,
    /// Seed.
    pub seed: u64,
    /// Spec file.
    pub spec: PathBuf,
    /// Env.
    pub env: String,
    /// `--set` params.
    pub sets: Vec<(String, f64)>,
    /// Its config: the group's keys, its sweep point's and its budget's, the budget's
    /// winning (written as the run's `--config` file when it sets any).
    pub config: ConfigFile,
    /// Fixed agents.
    pub loads: Vec<PlannedLoad>,
    /// `--updates`.
    pub updates: usize,
    /// The swept values: key → value as text (load sweeps as [`SweepKey::Load`] → group).
    pub point: BTreeMap<SweepKey, String>,
    /// Its run dir.
    pub dir: PathBuf,
}

impl PlannedRun {
    /// Whether its config records every agent's policies each update (`record_policies`),
    /// which a claim's `Swings` reads.
    pub fn records_policies(&self) -> bool {
        self.config.record_policies() == Some(true)
    }
}

/// A checked study at one budget.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The study file.
    pub file: StudyFile,
    /// Its path.
    pub path: PathBuf,
    /// The study's name (the file stem).
    pub name: String,
    /// The budget's name.
    pub budget_name: String,
    /// The budget.
    pub budget: Budget,
    /// Output folder: `runs/`, `configs/`, `logs/`, `eval/`, `csv/`, `figures/`, `report.md`.
    pub out: PathBuf,
    /// Every run.
    pub runs: Vec<PlannedRun>,
    /// Runs by dependency level: a run's fixed agents come from earlier waves.
    pub waves: Vec<Vec<usize>>,
}

impl Plan {
    /// Runs of group `name`, or of one sweep point of it: a cohort name
    /// `NAME[KEY=VALUE, …]` ([`Plan::cohorts`]) selects the runs whose swept values are those.
    pub fn runs_of(&self, name: &str) -> Vec<usize> {
        let (group, selector) = split_cohort(name);
        (0..self.runs.len())
            .filter(|&i| self.file.runs[self.runs[i].group].name == group)
            .filter(|&i| {
                let point = &self.runs[i].point;
                selector
                    .iter()
                    .all(|(k, v)| point.iter().any(|(pk, pv)| pk.name() == *k && pv == v))
            })
            .collect()
    }

    /// What the report shows of `name` as one row, curve, bar or population: `name` itself
    /// when its runs are one sweep point (or it already names one), else one cohort per
    /// point, `NAME[KEY=VALUE, …]` in the plan's order, so that runs of different points
    /// are never pooled as if they were seeds.
    pub fn cohorts(&self, name: &str) -> Vec<String> {
        let (group, selector) = split_cohort(name);
        if !selector.is_empty() {
            return vec![name.to_string()];
        }
        let mut points: Vec<String> = Vec::new();
        for i in self.runs_of(group) {
            let p = point_text(&self.runs[i].point);
            if !points.contains(&p) {
                points.push(p);
            }
        }
        match points.len() {
            0 | 1 => vec![name.to_string()],
            _ => points.into_iter().map(|p| format!("{group}[{p}]")).collect(),
        }
    }

    /// The report's name of cohort `name` (a group, or a group with its swept values,
    /// `ad_rpg[lambda=0.5]`): the group's `label` in place of its name, the values kept.
    /// A name of no group is returned as it is.
    pub fn cohort_label(&self, name: &str) -> String {
        let (group, _) = split_cohort(name);
        match self.file.runs.iter().find(|g| g.name == group) {
            Some(g) => format!("{}{}", g.label(), &name[group.len()..]),
            None => name.to_string(),
        }
    }

    /// The group of run `i`.
    pub fn group_of(&self, i: usize) -> &Group {
        &self.file.runs[self.runs[i].group]
    }

    /// The config file of run `i`, when it has config keys.
    pub fn config_file(&self, i: usize) -> Option<PathBuf> {
        (!self.runs[i].config.is_empty())
            .then(|| self.out.join("configs").join(format!("{}.ron", self.runs[i].id)))
    }

    /// The log of run `i`'s training process (its stdout and stderr).
    pub fn log_path(&self, i: usize) -> PathBuf {
        self.out.join("logs").join(format!("{}.log", self.runs[i].id))
    }

    /// The report's path.
    pub fn report_path(&self) -> PathBuf {
        self.out.join("report.md")
    }

    /// Refuse `path` unless it lies inside the output folder once links and `..` are
    /// resolved: a study writes and deletes only under `--out`.
    ///
    /// # Errors
    /// A path outside, or one whose links cannot be resolved (a dangling link).
    pub fn check_inside_out(&self, path: &Path) -> Result<(), StudyError> {
        let out = super::resolve(&self.out)?;
        let resolved = super::resolve(path)?;
        if resolved.starts_with(&out) {
            return Ok(());
        }
        Err(StudyError::io(
            path,
            format!(
                "resolves to {}, outside the study's output folder {}: refusing to write or \
                 delete it",
                resolved.display(),
                out.display()
            ),
        ))
    }

    /// Refuse to launch run `i` unless its dir, log and config file lie inside `--out`, and
    /// no file or folder rpgc writes inside its run dir is a link.
    ///
    /// # Errors
    /// The first of them outside (see [`Plan::check_inside_out`]), or the first link.
    pub fn check_run_paths(&self, i: usize) -> Result<(), StudyError> {
        self.check_inside_out(&self.runs[i].dir)?;
        crate::run::Dir::new(&self.runs[i].dir).refuse_links(crate::run::Keeper::Study)?;
        self.check_inside_out(&self.log_path(i))?;
        match self.config_file(i) {
            Some(cfg) => self.check_inside_out(&cfg),
            None => Ok(()),
        }
    }
}

/// The default output folder of a study at a budget.
pub fn default_out(name: &str, budget: &str) -> PathBuf {
    PathBuf::from("runs").join("studies").join(name).join(budget)
}

/// Read, check and expand study `path` at `budget` into `out` (default [`default_out`]).
///
/// # Errors
/// Any problem of the file, naming the field: unknown keys, a budget it does not have, an
/// unknown spec, env, param or config key, a load of a group or agent that does not exist, a
/// cycle of loads, evaluations or tables naming what does not exist.
pub fn plan(path: &Path, budget: &str, out: Option<&Path>) -> Result<Plan, StudyError> {
    let mut study = file::read(path)?;
    let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let Some(b) = study.budgets.get(budget).cloned() else {
        let names: Vec<&str> = study.budgets.keys().map(String::as_str).collect();
        return Err(StudyError::at(
            path,
            "budgets",
            format!(
                "no budget `{budget}`{}; this study has {}",
                near(budget, names.iter().copied()),
                names.join(", ")
            ),
        ));
    };
    if let Some(learning) = &study.learning_budget {
        if !study.budgets.contains_key(learning) {
            let names = study.budgets.keys().map(String::as_str);
            return Err(StudyError::at(
                path,
                "learning_budget",
                format!("no budget `{learning}`{}", near(learning, names)),
            ));
        }
    }
    let base = path.parent().unwrap_or(Path::new("."));
    check_budget(path, base, &study, budget, &b)?;
    let order = group_order(path, &study)?;
    let mut agents: Vec<Vec<(String, Role)>> = vec![Vec::new(); study.runs.len()];
    let mut series: Vec<Vec<crate::compile::SeriesKey>> = vec![Vec::new(); study.runs.len()];
    for &g in &order {
        (agents[g], series[g]) = check_group(path, base, &study, g, (budget, &b), &agents)?;
    }
    resolve_random_envs(path, base, &mut study)?;
    if out.is_none() && !is_safe_name(&name) {
        return Err(StudyError::at(
            path,
            "",
            format!(
                "`{name}` cannot name the default output folder: rename the file or give --out"
            ),
        ));
    }
    let out = out.map(Path::to_path_buf).unwrap_or_else(|| default_out(&name, budget));
    let included = included_groups(path, &study, budget, &b)?;
    let mut runs: Vec<PlannedRun> = Vec::new();
    for &g in order.iter().filter(|&&g| included[g]) {
        expand_group(path, base, &study, g, (budget, &b), (&out, &included), &mut runs)?;
    }
    let mut level = vec![0usize; runs.len()];
    for i in 0..runs.len() {
        level[i] = runs[i].loads.iter().map(|l| level[l.run] + 1).max().unwrap_or(0);
    }
    let depth = level.iter().max().map_or(0, |m| m + 1);
    let waves = (0..depth).map(|w| (0..runs.len()).filter(|&i| level[i] == w).collect()).collect();
    let plan = Plan {
        file: study,
        path: path.to_path_buf(),
        name,
        budget_name: budget.into(),
        budget: b,
        out,
        runs,
        waves,
    };
    check_report(&plan)?;
    check_report_names(&plan, &agents, &series)?;
    Ok(plan)
}

/// The most runs a study may plan at one budget, so that planning and `study status` stay
/// fast (a sweep's points multiply).
pub const MAX_RUNS: usize = 100_000;

/// The longest run id: its files (`runs/ID`, `configs/ID.ron`, `logs/ID.log`) stay within
/// the 255 bytes a file name may have on common file systems.
pub const MAX_RUN_ID: usize = 200;

/// Whether `s` may be part of a run id, a file name or a script word: ASCII letters, digits,
/// `_`, `.` and `-`, not empty and not starting with `.` or `-` (no hidden files, no options,
/// no path separators, nothing a shell expands).
pub fn is_safe_name(s: &str) -> bool {
    !s.is_empty()
        && !s.starts_with(['.', '-'])
        && s.len() <= 128
        && s.chars().all(|c| c.is_ascii_alphanumeric() || "_.-".contains(c))
}

/// A group or cohort name split into the group and the point it selects:
/// `g[lambda=0.5, base_lr=0.1]` → (`g`, [(`lambda`, `0.5`), (`base_lr`, `0.1`)]).
pub fn split_cohort(name: &str) -> (&str, Vec<(&str, &str)>) {
    let Some((group, rest)) = name.split_once('[') else { return (name, Vec::new()) };
    let inner = rest.strip_suffix(']').unwrap_or(rest);
    let pairs = inner
        .split(", ")
        .filter_map(|kv| kv.split_once('='))
        .map(|(k, v)| (k.trim(), v.trim()))
        .collect();
    (group, pairs)
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    /// In a study of several envs a claim's random pair is that of the env it is compared
    /// with: crossplay_grids' forced-coordination claims read forced coordination's, not the
    /// first group's cramped room; a `Random` compared with no group is refused there.
    #[test]
    fn a_random_pair_is_read_on_the_env_of_what_it_is_compared_with() {
        use crate::study::claims::{Predicate, Quantity};
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let path = root.join("studies/crossplay_grids.ron");
        let tmp = tempfile::tempdir().unwrap();
        let plan = super::plan(&path, "small", Some(tmp.path())).unwrap();
        let claim =
            plan.file.claims.iter().find(|c| c.name == "forced_coord_ad_rpg_column_with_ad");
        let Predicate::Compare(_, _, Quantity::Random { env, .. }) = &claim.unwrap().holds else {
            panic!("the claim compares with a random pair")
        };
        assert_eq!(env.as_deref(), Some("overcooked:forced_coord"));
        let text = std::fs::read_to_string(&path).unwrap();
        let specs = format!("{}/specs/", root.display());
        let alone = text.replace("../specs/", &specs).replacen(
            "holds: Compare(Pairs(eval: \"forced_coord\", row: \"ad_forced_coord\", col: \"ad_rpg_forced_coord\", metric: Return), Above, Random(metric: Return))",
            "holds: Compare(Value(1.0), Above, Random(metric: Return))",
            1,
        );
        assert_ne!(alone, text, "the fixture names the claim");
        let file = tmp.path().join("crossplay_grids.ron");
        std::fs::write(&file, alone).unwrap();
        let err = super::plan(&file, "small", Some(tmp.path())).unwrap_err().to_string();
        assert!(err.contains("name the env"), "{err}");
    }

    /// Every shipped study planned at each of its budgets: the study file, the budget's name
    /// and the plan, with the temporary output folder it was planned into.
    fn shipped_plans() -> Vec<(PathBuf, String, super::Plan, tempfile::TempDir)> {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let mut plans = Vec::new();
        for entry in std::fs::read_dir(root.join("studies")).unwrap() {
            let path = entry.unwrap().path();
            let file = super::super::file::read(&path).unwrap();
            for budget in file.budgets.keys() {
                let tmp = tempfile::tempdir().unwrap();
                let plan = super::plan(&path, budget, Some(tmp.path())).unwrap();
                plans.push((path.clone(), budget.clone(), plan, tmp));
            }
        }
        plans
    }

    /// A rollout shorter than its env's episode trains only the episode's first steps unless
    /// episodes continue across rollouts (as the reference code's do): no shipped budget that
    /// trains (more than one update) cuts its episodes so, and each of its runs plans within
    /// the memory guard.
    #[test]
    fn no_shipped_budget_cuts_its_episodes_at_the_rollout() {
        let (mut cut, mut checked) = (Vec::new(), 0);
        for (path, name, plan, _tmp) in shipped_plans().iter().filter(|p| p.2.budget.updates > 1) {
            let mut seen = std::collections::BTreeSet::new();
            for (i, run) in plan.runs.iter().enumerate() {
                if !seen.insert((run.group, run.env.clone())) {
                    continue;
                }
                let request = super::super::identity::request(plan, i);
                // Planned as `study run` plans it, so every shipped run also fits its memory
                // guard (the paper's Hanabi AD-RPG is the largest, about 6.4 GiB estimated).
                let planned = crate::run::plan_with_config(&request, Some(run.config.clone()))
                    .unwrap_or_else(|e| panic!("{} {name} {}: {e}", path.display(), run.id));
                let rollout = &planned.config.rollout;
                let episode = planned.env_spec.episode_len;
                checked += 1;
                if rollout.rollout_len.is_some_and(|t| t < episode) && !rollout.continue_episodes {
                    cut.push(format!(
                        "{} {name} {} ({episode}-step episodes)",
                        path.display(),
                        run.id
                    ));
                }
            }
        }
        assert!(checked > 50, "groups checked: {checked}");
        assert!(cut.is_empty(), "{} groups:\n{}", cut.len(), cut.join("\n"));
    }

    /// A study run's config is planned once, typed, and its `--config` file is that value
    /// written out: the file a run's process reads back is the config the identity check
    /// planned with, for every run of every shipped study.
    #[test]
    fn every_shipped_run_reads_back_the_config_it_was_planned_with() {
        let mut configured = 0;
        for (path, budget, plan, _tmp) in shipped_plans() {
            for run in plan.runs.iter().filter(|r| !r.config.is_empty()) {
                configured += 1;
                let text = run.config.to_ron();
                let back: crate::train::ConfigFile =
                    crate::train::config::ron_options().from_str(&text).unwrap();
                assert_eq!(back, run.config, "{} {budget} {}:\n{text}", path.display(), run.id);
            }
        }
        assert!(configured > 50, "runs with a config: {configured}");
    }

    /// A spec's `param eps` trains as the spec writes it unless something sets it, while the
    /// paper's partner-play weight is a per-env hyperparameter: so every run of a shipped
    /// study whose spec declares `eps` states it (`set: {"eps": …}` or config
    /// `partner_play`), and none trains the spec's default by omission.
    #[test]
    fn shipped_studies_state_partner_play_wherever_a_spec_declares_eps() {
        let mut unstated = Vec::new();
        let mut checked = 0;
        for (path, budget, plan, _tmp) in shipped_plans() {
            for run in &plan.runs {
                let text = std::fs::read_to_string(&run.spec).unwrap();
                let declares = crate::spec::parse(&text).unwrap().items.iter().any(|item| {
                    matches!(item, crate::spec::ast::TopItem::Param { name, .. } if name.text == "eps")
                });
                if !declares {
                    continue;
                }
                checked += 1;
                let set = run.sets.iter().any(|(k, _)| k == "eps");
                if !set && run.config.partner_play().is_none() {
                    unstated.push(format!("{} {budget} {}", path.display(), run.id));
                }
            }
        }
        assert!(checked > 50, "runs checked: {checked}");
        assert!(unstated.is_empty(), "{} runs:\n{}", unstated.len(), unstated.join("\n"));
    }
}
