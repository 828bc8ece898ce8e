//! Planning: a study file at one budget becomes a list of runs with stable ids, their fixed
//! agents resolved to other runs, and dependency waves. Every check runs here, before anything
//! is launched, and each error names the file and the field.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use petgraph::graph::DiGraph;

use super::file::{self, Budget, Evaluation, Figure, Group, StudyFile, SweepKey, Table};
use super::StudyError;
use crate::compile::Role;
use crate::train::config::MAX_UPDATES;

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
    /// Config keys (become the run's `--config` file).
    pub config: BTreeMap<String, ron::Value>,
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
        matches!(self.config.get("record_policies"), Some(ron::Value::Bool(true)))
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
        self.check_inside_out(&super::runner::log_path(self, i))?;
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
    let study = file::read(path)?;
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
    let base = path.parent().unwrap_or(Path::new("."));
    check_budget(path, base, &study, budget, &b)?;
    let order = group_order(path, &study)?;
    let mut agents: Vec<Vec<(String, Role)>> = vec![Vec::new(); study.runs.len()];
    let mut series: Vec<Vec<String>> = vec![Vec::new(); study.runs.len()];
    for &g in &order {
        (agents[g], series[g]) = check_group(path, base, &study, g, (budget, &b), &agents)?;
    }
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

/// Which groups run at budget `name` ([`Budget::groups`]): each named group exists, and each
/// one that loads agents keeps a source group.
fn included_groups(
    path: &Path,
    study: &StudyFile,
    name: &str,
    budget: &Budget,
) -> Result<Vec<bool>, StudyError> {
    let Some(only) = &budget.groups else { return Ok(vec![true; study.runs.len()]) };
    let field = format!("budgets.{name}.groups");
    for g in only {
        if !study.runs.iter().any(|x| x.name == *g) {
            let hint = near(g, study.runs.iter().map(|x| x.name.as_str()));
            return Err(StudyError::at(path, &field, format!("no group `{g}`{hint}")));
        }
    }
    let included: Vec<bool> = study.runs.iter().map(|x| only.contains(&x.name)).collect();
    for group in study.runs.iter().filter(|x| only.contains(&x.name)) {
        for (agent, sources) in &group.load {
            if !sources.iter().any(|s| only.iter().any(|o| s.split(':').next() == Some(o))) {
                return Err(StudyError::at(
                    path,
                    &field,
                    format!(
                        "group `{}` loads `{agent}` from {}, none of which runs at this budget",
                        group.name,
                        sources.join(", ")
                    ),
                ));
            }
        }
    }
    Ok(included)
}

/// Group indices in load order; a load of a missing group or a cycle is an error.
fn group_order(path: &Path, study: &StudyFile) -> Result<Vec<usize>, StudyError> {
    let mut graph = DiGraph::<usize, ()>::new();
    let nodes: Vec<_> = (0..study.runs.len()).map(|g| graph.add_node(g)).collect();
    let index = |name: &str| study.runs.iter().position(|g| g.name == name);
    for (g, group) in study.runs.iter().enumerate() {
        if index(&group.name) != Some(g) {
            return Err(StudyError::at(
                path,
                &format!("runs[{g}].name"),
                format!("`{}` names two groups", group.name),
            ));
        }
        if group.name.is_empty()
            || !group.name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        {
            return Err(StudyError::at(
                path,
                &format!("runs[{g}].name"),
                "use letters, digits and _",
            ));
        }
        for (agent, sources) in &group.load {
            let field = format!("runs[{g}].load.{agent}");
            if sources.is_empty() {
                return Err(StudyError::at(path, &field, "name at least one group to load from"));
            }
            for s in sources {
                let src = s.split(':').next().unwrap_or("");
                let Some(i) = index(src) else {
                    let hint = near(src, study.runs.iter().map(|x| x.name.as_str()));
                    return Err(StudyError::at(
                        path,
                        &field,
                        format!("no group `{src}` in this study to load from{hint}"),
                    ));
                };
                graph.add_edge(nodes[i], nodes[g], ());
            }
        }
    }
    match petgraph::algo::toposort(&graph, None) {
        Ok(order) => Ok(order.into_iter().map(|n| graph[n]).collect()),
        Err(cycle) => {
            let sccs = petgraph::algo::kosaraju_scc(&graph);
            let members =
                sccs.into_iter().find(|c| c.contains(&cycle.node_id())).unwrap_or_default();
            let mut names: Vec<&str> =
                members.iter().map(|&n| study.runs[graph[n]].name.as_str()).collect();
            names.sort_unstable();
            let g = graph[cycle.node_id()];
            Err(StudyError::at(
                path,
                &format!("runs[{g}].load"),
                format!("the loads form a cycle through {}", names.join(", ")),
            ))
        }
    }
}

/// The group's config keys at `budget` (the budget's keys win), as one config file's text.
pub fn config_text(config: &BTreeMap<String, ron::Value>) -> String {
    let fields: Vec<String> = config
        .iter()
        .map(|(k, v)| match v {
            // No config key takes a string: a name is an enum variant (`activation: Relu`).
            ron::Value::String(name) if is_key(name) => format!("{k}: {name}"),
            _ => format!("{k}: {}", ron::to_string(v).unwrap_or_default()),
        })
        .collect();
    format!("({})\n", fields.join(", "))
}

/// A group's agents and their roles, in declaration order.
type GroupAgents = Vec<(String, Role)>;

/// Check one group (spec, env, params, config, loads); returns its agents and the return
/// series its runs write.
fn check_group(
    path: &Path,
    base: &Path,
    study: &StudyFile,
    g: usize,
    (budget_name, budget): (&str, &Budget),
    agents: &[Vec<(String, Role)>],
) -> Result<(GroupAgents, Vec<String>), StudyError> {
    let group = &study.runs[g];
    let field = |f: &str| format!("runs[{g}].{f}");
    let spec = base.join(&group.spec);
    if !spec.is_file() {
        return Err(StudyError::at(
            path,
            &field("spec"),
            format!("no spec file {}", spec.display()),
        ));
    }
    let env = group
        .env
        .as_deref()
        .or(study.env.as_deref())
        .map(|e| resolve_env(base, e))
        .ok_or_else(|| {
            StudyError::at(path, &field("env"), "no env: give one here or at the top of the study")
        })?;
    crate::env::make(&env, 1, 0, &Default::default())
        .map_err(|e| StudyError::at(path, &field("env"), e.to_string()))?;
    if group.seeds.is_empty() {
        return Err(StudyError::at(path, &field("seeds"), "give at least one seed"));
    }
    if !(group.scale > 0.0 && group.scale.is_finite()) {
        return Err(StudyError::at(path, &field("scale"), "must be a positive number"));
    }
    for (name, &updates) in &group.updates {
        if updates > MAX_UPDATES {
            return Err(StudyError::at(
                path,
                &field(&format!("updates.{name}")),
                format!("must be at most {MAX_UPDATES} (updates per run)"),
            ));
        }
    }
    let base_updates = group.updates.get(budget_name).copied().unwrap_or(budget.updates);
    if scaled_updates(base_updates, group.scale).is_none() {
        return Err(StudyError::at(
            path,
            &field("scale"),
            format!(
                "makes {base_updates} updates {} updates per run: it must keep them at most \
                 {MAX_UPDATES}",
                base_updates as f64 * group.scale
            ),
        ));
    }
    // The sweep's points times the seeds, before any is checked or planned.
    let points = group.sweep.values().try_fold(group.seeds.len(), |n, v| n.checked_mul(v.len()));
    if points.is_none_or(|n| n > MAX_RUNS) {
        return Err(StudyError::at(
            path,
            &field("sweep"),
            format!("plans more than {MAX_RUNS} runs (the most a study may plan)"),
        ));
    }
    check_keys(path, g, group, budget)?;
    let (mut sets, mut config) = first_of_sweeps(path, g, group)?;
    config.extend(budget.config.clone());
    with_budget_sets(&mut sets, budget);
    check_every_swept_value(path, g, group, &spec, (&sets, &config))?;
    check_config(path, &field("config"), &config, " (budget config included)")?;
    let schedule = compile_group(path, &field("set"), &spec, &sets)?;
    let own: Vec<(String, Role)> =
        schedule.agents.iter().map(|a| (a.name.clone(), a.role.clone())).collect();
    check_loads(path, study, g, &spec, &own, agents)?;
    Ok((own, schedule.series_labels()))
}

/// ` (did you mean `NAME`?)` for the candidate nearest `name` when it is a plausible typo,
/// else nothing: every name a study file looks up (budgets, groups, evaluations, agents,
/// series) is refused with it.
fn near<'a>(name: &str, candidates: impl IntoIterator<Item = &'a str>) -> String {
    crate::diag::did_you_mean(name, candidates)
        .map_or(String::new(), |n| format!(" (did you mean `{n}`?)"))
}

/// The most runs a study may plan at one budget, so that planning and `study status` stay
/// fast (a sweep's points multiply).
pub const MAX_RUNS: usize = 100_000;

/// The longest run id: its files (`runs/ID`, `configs/ID.ron`, `logs/ID.log`) stay within
/// the 255 bytes a file name may have on common file systems.
pub const MAX_RUN_ID: usize = 200;

/// `updates` times a group's `scale`, rounded, at least 1; `None` past [`MAX_UPDATES`].
fn scaled_updates(updates: usize, scale: f64) -> Option<usize> {
    let scaled = ((updates as f64) * scale).round().max(1.0);
    (scaled <= MAX_UPDATES as f64).then_some(scaled as usize)
}

/// Param values as `(name, value)`, in the order they are set.
type Sets = Vec<(String, f64)>;

/// `sets` with the budget's params over them (each replaced where already set).
fn with_budget_sets(sets: &mut Sets, budget: &Budget) {
    for (k, v) in &budget.set {
        sets.retain(|(n, _)| n != k);
        sets.push((k.clone(), *v));
    }
}

/// Config keys the runner passes as `rpgc train` flags of its own (`--updates`, `--seed`): a
/// study that set them in a config would be silently overridden.
const RUNNER_KEYS: [&str; 2] = ["updates", "seed"];

/// Whether `s` may be part of a run id, a file name or a script word: ASCII letters, digits,
/// `_`, `.` and `-`, not empty and not starting with `.` or `-` (no hidden files, no options,
/// no path separators, nothing a shell expands).
pub fn is_safe_name(s: &str) -> bool {
    !s.is_empty()
        && !s.starts_with(['.', '-'])
        && s.len() <= 128
        && s.chars().all(|c| c.is_ascii_alphanumeric() || "_.-".contains(c))
}

/// Refuse `value` at `field` unless [`is_safe_name`].
fn safe_name(path: &Path, field: &str, value: &str) -> Result<(), StudyError> {
    if is_safe_name(value) {
        return Ok(());
    }
    Err(StudyError::at(
        path,
        field,
        format!(
            "`{value}` cannot name a run or a file: use ASCII letters, digits, `_`, `.` and `-` \
             (not first), at most 128 characters"
        ),
    ))
}

/// Whether `s` is a key: ASCII letters, digits and `_`, not starting with a digit.
fn is_key(s: &str) -> bool {
    s.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Config keys, param names and sweep keys are plain keys; none is a key the runner sets
/// itself; the budget's config does not override a key the group sweeps.
fn check_keys(path: &Path, g: usize, group: &Group, budget: &Budget) -> Result<(), StudyError> {
    let field = |f: &str| format!("runs[{g}].{f}");
    let config_key = |f: &str, k: &str| config_key(path, f, k);
    for k in group.config.keys() {
        config_key(&field(&format!("config.{k}")), k)?;
    }
    for k in group.set.keys() {
        if !is_key(k) {
            return Err(StudyError::at(path, &field("set"), format!("`{k}` is not a param name")));
        }
    }
    for key in group.sweep.keys() {
        let f = field(&format!("sweep.{key}"));
        match key {
            SweepKey::Set(p) if is_key(p) => {
                if budget.set.contains_key(p) {
                    return Err(StudyError::at(
                        path,
                        &f,
                        format!(
                            "the budget's set gives `{p}` to every run, over this sweep: drop \
                             one of them"
                        ),
                    ));
                }
            }
            SweepKey::Config(k) => {
                config_key(&f, k)?;
                if budget.config.contains_key(k) {
                    return Err(StudyError::at(
                        path,
                        &f,
                        format!(
                            "the budget's config sets `{k}` for every run, over this sweep: \
                             drop one of them"
                        ),
                    ));
                }
            }
            SweepKey::Set(p) => {
                return Err(StudyError::at(path, &f, format!("`{p}` is not a param name")))
            }
            SweepKey::Load(_) => {
                return Err(StudyError::at(path, &f, "sweep keys are `set.PARAM` or `config.KEY`"))
            }
        }
    }
    Ok(())
}

/// A config key of a study: a plain key, and not one the runner sets itself.
fn config_key(path: &Path, field: &str, key: &str) -> Result<(), StudyError> {
    if !is_key(key) {
        return Err(StudyError::at(path, field, format!("`{key}` is not a config key")));
    }
    if RUNNER_KEYS.contains(&key) {
        return Err(StudyError::at(
            path,
            field,
            format!(
                "`{key}` is set by the study itself (the budget's `updates`, the group's \
                 `seeds`); a config `{key}` would be overridden"
            ),
        ));
    }
    Ok(())
}

/// The budget at `name`: a safe name, a positive number of evaluation episodes that fits
/// the evaluation's memory guard on every env of the study, and plain config keys.
fn check_budget(
    path: &Path,
    base: &Path,
    study: &StudyFile,
    name: &str,
    b: &Budget,
) -> Result<(), StudyError> {
    let field = |f: &str| format!("budgets.{name}{f}");
    safe_name(path, &field(""), name)?;
    if b.updates > MAX_UPDATES {
        return Err(StudyError::at(
            path,
            &field(".updates"),
            format!("must be at most {MAX_UPDATES} (updates per run)"),
        ));
    }
    for k in b.config.keys() {
        config_key(path, &field(&format!(".config.{k}")), k)?;
    }
    for k in b.set.keys() {
        if !is_key(k) {
            let f = field(&format!(".set.{k}"));
            return Err(StudyError::at(path, &f, format!("`{k}` is not a param name")));
        }
    }
    if b.seeds == Some(0) {
        return Err(StudyError::at(
            path,
            &field(".seeds"),
            "must be at least 1 (leave it out for every seed of each group)",
        ));
    }
    if b.groups.as_ref().is_some_and(Vec::is_empty) {
        return Err(StudyError::at(
            path,
            &field(".groups"),
            "names no group, so the budget would run nothing: name at least one (leave it out \
             for every group)",
        ));
    }
    if b.episodes == 0 {
        return Err(StudyError::at(
            path,
            &field(".episodes"),
            "must be at least 1 (each pair plays this many episodes per seating)",
        ));
    }
    let envs: std::collections::BTreeSet<String> = (study.runs.iter())
        .filter_map(|g| g.env.as_deref().or(study.env.as_deref()))
        .map(|e| resolve_env(base, e))
        .collect();
    for env in envs {
        // An env that cannot be made is reported by its group's check.
        let Ok(probe) = crate::env::make(&env, 1, 0, &Default::default()) else { continue };
        if let Err(crate::run::PlanError::Memory { gib, limit, .. }) =
            crate::run::plan::check_eval_memory(probe.spec(), b.episodes, EVAL_MEMORY_GIB)
        {
            return Err(StudyError::at(
                path,
                &field(".episodes"),
                format!(
                    "{} parallel `{env}` evaluation episodes need about {gib:.1} GiB, more than \
                     the {limit} GiB `rpgc eval` allows: lower `episodes`",
                    b.episodes
                ),
            ));
        }
    }
    Ok(())
}

/// The memory limit of a study's evaluations: `rpgc eval`'s default `--max-memory-gib`.
pub const EVAL_MEMORY_GIB: f32 = 8.0;

/// `config` reads as a `--config` file.
fn check_config(
    path: &Path,
    field: &str,
    config: &BTreeMap<String, ron::Value>,
    note: &str,
) -> Result<(), StudyError> {
    crate::train::config::ron_options()
        .from_str::<crate::train::ConfigFile>(&config_text(config))
        .map(drop)
        .map_err(|e| StudyError::at(path, field, format!("{}{note}", e.code)))
}

/// Compile `spec` with `sets`; its errors become the study's at `field`.
fn compile_group(
    path: &Path,
    field: &str,
    spec: &Path,
    sets: &[(String, f64)],
) -> Result<crate::compile::Schedule, StudyError> {
    crate::compile::compile_file(spec, sets).map_err(|e| {
        let problems: Vec<String> = e
            .problems
            .iter()
            .filter(|p| p.level == crate::diag::Level::Error)
            .map(|p| match &p.help {
                // The spec's hint for a mistyped param: a study's `set` typo gets it too.
                Some(help) if p.code == crate::diag::Code::UnknownParam => {
                    format!("{}: {} ({help})", p.code, p.message)
                }
                _ => format!("{}: {}", p.code, p.message),
            })
            .collect();
        StudyError::at(path, field, format!("{}: {}", spec.display(), problems.join("; ")))
    })
}

/// Every value of every sweep, not only the first: a string is a safe id part, a param
/// value compiles, a config value reads (each with the other keys at their first values).
fn check_every_swept_value(
    path: &Path,
    g: usize,
    group: &Group,
    spec: &Path,
    (sets, config): (&Sets, &BTreeMap<String, ron::Value>),
) -> Result<(), StudyError> {
    for (key, values) in &group.sweep {
        for (i, v) in values.iter().enumerate() {
            if let ron::Value::String(s) = v {
                safe_name(path, &format!("runs[{g}].sweep.{key}[{i}]"), s)?;
            }
        }
    }
    for (key, values) in &group.sweep {
        for (i, v) in values.iter().enumerate() {
            let f = format!("runs[{g}].sweep.{key}[{i}]");
            match key {
                SweepKey::Set(p) => {
                    let x = number(path, &f, v)?;
                    if i > 0 {
                        let mut sets = sets.clone();
                        sets.retain(|(n, _)| n != p);
                        sets.push((p.clone(), x));
                        compile_group(path, &f, spec, &sets)?;
                    }
                }
                SweepKey::Config(k) => {
                    let mut config = config.clone();
                    config.insert(k.clone(), v.clone());
                    check_config(path, &f, &config, "")?;
                }
                SweepKey::Load(_) => {}
            }
        }
    }
    Ok(())
}

/// The group's params and config with each swept key at its first value (every value of a
/// swept param must be a number).
fn first_of_sweeps(
    path: &Path,
    g: usize,
    group: &Group,
) -> Result<(Sets, BTreeMap<String, ron::Value>), StudyError> {
    let field = |f: &str| format!("runs[{g}].{f}");
    let mut sets: Vec<(String, f64)> = group.set.iter().map(|(k, v)| (k.clone(), *v)).collect();
    let mut config = group.config.clone();
    for (key, values) in &group.sweep {
        let f = field(&format!("sweep.{key}"));
        let Some(first) = values.first() else {
            return Err(StudyError::at(path, &f, "give at least one value"));
        };
        match key {
            SweepKey::Set(p) => sets.push((p.clone(), number(path, &f, first)?)),
            SweepKey::Config(k) => {
                config.insert(k.clone(), first.clone());
            }
            SweepKey::Load(_) => {}
        }
    }
    Ok((sets, config))
}

/// Each `load` of group `g` names a fixed agent of its spec (whose agents are `own`) and a
/// source group with one kept agent or the agent named `GROUP:AGENT`.
fn check_loads(
    path: &Path,
    study: &StudyFile,
    g: usize,
    spec: &Path,
    own: &[(String, Role)],
    agents: &[Vec<(String, Role)>],
) -> Result<(), StudyError> {
    let group = &study.runs[g];
    let field = |f: &str| format!("runs[{g}].{f}");
    for (agent, sources) in &group.load {
        let f = field(&format!("load.{agent}"));
        let fixed = own.iter().filter(|(_, r)| matches!(r, Role::Fixed)).map(|(n, _)| n.as_str());
        if !fixed.clone().any(|n| n == agent) {
            return Err(StudyError::at(
                path,
                &f,
                format!("{} has no fixed agent `{agent}`{}", spec.display(), near(agent, fixed)),
            ));
        }
        for s in sources {
            let (src, src_agent) =
                s.split_once(':').map_or((s.as_str(), None), |(a, b)| (a, Some(b)));
            let i = study.runs.iter().position(|x| x.name == src).unwrap_or(0);
            let kept: Vec<&str> = agents[i]
                .iter()
                .filter(|(_, r)| !matches!(r, Role::Manipulator { .. }))
                .map(|(n, _)| n.as_str())
                .collect();
            let ok = match src_agent {
                Some(a) => kept.contains(&a),
                None => kept.len() == 1 || kept.contains(&agent.as_str()),
            };
            if !ok {
                let hint = src_agent.map_or(String::new(), |a| near(a, kept.iter().copied()));
                return Err(StudyError::at(
                    path,
                    &f,
                    format!(
                        "`{s}`{hint}: group `{src}` has agents {}; name one as `{src}:AGENT`",
                        kept.join(", ")
                    ),
                ));
            }
        }
    }
    Ok(())
}

fn number(path: &Path, field: &str, v: &ron::Value) -> Result<f64, StudyError> {
    v.clone().into_rust::<f64>().map_err(|_| StudyError::at(path, field, "params take numbers"))
}

/// A value as a short id fragment.
fn fragment(v: &ron::Value) -> String {
    let s = ron::to_string(v).unwrap_or_default();
    s.chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '.' || c == '_' { c } else { '_' })
        .collect()
}

/// Env `name` of a study file in folder `base`: a game file's relative path is relative to the
/// study file, like every other path in it.
fn resolve_env(base: &Path, name: &str) -> String {
    match crate::env::game_file(name) {
        Some(file) if file.is_relative() => {
            // Absolute where the file exists, so evaluations from any folder read this game.
            let joined = base.join(file);
            let file = joined.canonicalize().unwrap_or(joined);
            format!("matrix:{}", file.display())
        }
        _ => name.to_string(),
    }
}

/// The runs of group `g` (its sources are already in `runs`).
fn expand_group(
    path: &Path,
    base: &Path,
    study: &StudyFile,
    g: usize,
    (budget_name, budget): (&str, &Budget),
    (out, included): (&Path, &[bool]),
    runs: &mut Vec<PlannedRun>,
) -> Result<(), StudyError> {
    let group = &study.runs[g];
    // Axes of the cartesian product: (key, values as (id fragment, value)).
    let mut axes: Vec<(SweepKey, Vec<ron::Value>)> =
        group.sweep.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    let runs_here = |source: &str| {
        let name = source.split(':').next().unwrap_or("");
        study.runs.iter().position(|x| x.name == name).is_some_and(|i| included[i])
    };
    for (agent, sources) in &group.load {
        axes.push((
            SweepKey::Load(agent.clone()),
            sources
                .iter()
                .filter(|s| runs_here(s))
                .map(|s| ron::Value::String(s.clone()))
                .collect(),
        ));
    }
    // Ids planned so far, so a repeated one is found without comparing every pair.
    let mut ids: std::collections::HashSet<String> = runs.iter().map(|r| r.id.clone()).collect();
    let count = (axes.iter()).try_fold(group.seeds.len(), |n, (_, v)| n.checked_mul(v.len()));
    if count.is_none_or(|c| runs.len().saturating_add(c) > MAX_RUNS) {
        return Err(StudyError::at(
            path,
            &format!("runs[{g}]"),
            format!("makes the study plan more than {MAX_RUNS} runs (the most a study may plan)"),
        ));
    }
    let mut points: Vec<Vec<usize>> = vec![Vec::new()];
    for (_, values) in &axes {
        points = points
            .into_iter()
            .flat_map(|p| (0..values.len()).map(move |i| [p.clone(), vec![i]].concat()))
            .collect();
    }
    let seeds = &group.seeds[..budget.seeds.unwrap_or(usize::MAX).min(group.seeds.len())];
    let base_updates = group.updates.get(budget_name).copied().unwrap_or(budget.updates);
    // Within the bound: check_group refused the group otherwise.
    let updates = scaled_updates(base_updates, group.scale).unwrap_or(MAX_UPDATES);
    let env = group
        .env
        .as_deref()
        .or(study.env.as_deref())
        .map(|e| resolve_env(base, e))
        .unwrap_or_default();
    for &seed in seeds {
        for p in &points {
            let mut run = PlannedRun {
                id: group.name.clone(),
                group: g,
                seed,
                spec: base.join(&group.spec),
                env: env.clone(),
                sets: group.set.iter().map(|(k, v)| (k.clone(), *v)).collect(),
                config: group.config.clone(),
                loads: Vec::new(),
                updates,
                point: BTreeMap::new(),
                dir: PathBuf::new(),
            };
            for ((key, values), &i) in axes.iter().zip(p) {
                let v = &values[i];
                match key {
                    SweepKey::Set(k) => {
                        run.sets.retain(|(n, _)| n != k);
                        run.sets.push((k.clone(), number(path, &key.to_string(), v)?));
                    }
                    SweepKey::Config(k) => {
                        run.config.insert(k.clone(), v.clone());
                    }
                    SweepKey::Load(_) => {}
                }
                let text = match v {
                    ron::Value::String(s) => s.split(':').next().unwrap_or("").to_string(),
                    _ => fragment(v),
                };
                let sep = if matches!(key, SweepKey::Load(_)) { "-" } else { "" };
                run.id.push_str(&format!("-{}{sep}{text}", key.name()));
                run.point.insert(key.clone(), text);
            }
            run.config.extend(budget.config.clone());
            with_budget_sets(&mut run.sets, budget);
            run.id.push_str(&format!("-s{seed}"));
            run.loads = resolve_loads(path, study, g, &run, runs)?;
            if run.id.len() > MAX_RUN_ID {
                return Err(StudyError::at(
                    path,
                    &format!("runs[{g}]"),
                    format!(
                        "run id `{}…` is {} characters, too long for its files (at most \
                         {MAX_RUN_ID} characters): shorten the group's name or its swept values",
                        run.id.chars().take(40).collect::<String>(),
                        run.id.len()
                    ),
                ));
            }
            run.dir = out.join("runs").join(&run.id);
            if !ids.insert(run.id.clone()) {
                return Err(StudyError::at(
                    path,
                    &format!("runs[{g}]"),
                    format!(
                        "two runs would be `{}`: give the groups distinct names or seeds",
                        run.id
                    ),
                ));
            }
            runs.push(run);
        }
    }
    Ok(())
}

/// For each fixed agent, the source group's run with the same seed and the same values of the
/// keys both sweep.
fn resolve_loads(
    path: &Path,
    study: &StudyFile,
    g: usize,
    run: &PlannedRun,
    runs: &[PlannedRun],
) -> Result<Vec<PlannedLoad>, StudyError> {
    let mut loads = Vec::new();
    for (agent, sources) in &study.runs[g].load {
        let chosen = &run.point[&SweepKey::Load(agent.clone())];
        let spec = sources
            .iter()
            .find(|s| s.split(':').next() == Some(chosen.as_str()))
            .cloned()
            .unwrap_or_default();
        let source_agent = spec.split_once(':').map(|(_, a)| a.to_string());
        let candidates: Vec<usize> = (0..runs.len())
            .filter(|&i| {
                let r = &runs[i];
                study.runs[r.group].name == *chosen
                    && r.seed == run.seed
                    && r.point.iter().all(|(k, v)| run.point.get(k).is_none_or(|w| w == v))
            })
            .collect();
        let field = format!("runs[{g}].load.{agent}");
        match candidates.as_slice() {
            [i] => loads.push(PlannedLoad { agent: agent.clone(), run: *i, source_agent }),
            [] => return Err(StudyError::at(path, &field, format!("group `{chosen}` has no run with seed {} for {}", run.seed, run.id))),
            _ => return Err(StudyError::at(path, &field, format!("group `{chosen}` has several runs with seed {} (it sweeps keys {} does not): load is ambiguous", run.seed, run.id))),
        }
    }
    Ok(loads)
}

/// Evaluations name agents every run of their groups has, and tables and figures name
/// return series the groups' runs write, at a seat that exists (before anything trains).
fn check_report_names(
    plan: &Plan,
    agents: &[Vec<(String, Role)>],
    series: &[Vec<String>],
) -> Result<(), StudyError> {
    let s = &plan.file;
    let index =
        |name: &str| s.runs.iter().position(|g| g.name == split_cohort(name).0).unwrap_or(0);
    let agent = |field: &str, groups: &[&String], name: &str| -> Result<(), StudyError> {
        for g in groups {
            let kept: Vec<&str> = agents[index(g)]
                .iter()
                .filter(|(_, r)| !matches!(r, Role::Manipulator { .. }))
                .map(|(n, _)| n.as_str())
                .collect();
            if !kept.contains(&name) {
                return Err(StudyError::at(
                    &plan.path,
                    field,
                    format!(
                        "group `{g}` has no agent `{name}`{}; its agents: {}",
                        near(name, kept.iter().copied()),
                        kept.join(", ")
                    ),
                ));
            }
        }
        Ok(())
    };
    for (i, e) in s.evaluations.iter().enumerate() {
        let f = |k: &str| format!("evaluations[{i}].{k}");
        match e {
            Evaluation::Within { groups, row, col, .. } => {
                let groups: Vec<&String> = groups.iter().collect();
                agent(&f("row"), &groups, row)?;
                agent(&f("col"), &groups, col)?;
            }
            Evaluation::Cross { rows, row_agent, cols, col_agent, .. } => {
                agent(&f("row_agent"), &rows.iter().collect::<Vec<_>>(), row_agent)?;
                agent(&f("col_agent"), &cols.iter().collect::<Vec<_>>(), col_agent)?;
            }
            Evaluation::Population { .. } => {}
        }
    }
    let series_of = |field: String, group: &str, x: &file::Series| -> Result<(), StudyError> {
        if x.seat >= crate::env::NUM_AGENTS {
            return Err(StudyError::at(
                &plan.path,
                &field,
                format!("seat {} does not exist: seats are 0 and 1", x.seat),
            ));
        }
        let known = &series[index(group)];
        if !known.contains(&x.group) {
            return Err(StudyError::at(
                &plan.path,
                &field,
                format!(
                    "group `{group}` writes no series `{}`{}; it writes {}",
                    x.group,
                    near(&x.group, known.iter().map(String::as_str)),
                    known.iter().map(|k| format!("`{k}`")).collect::<Vec<_>>().join(", ")
                ),
            ));
        }
        Ok(())
    };
    for (i, t) in s.tables.iter().enumerate() {
        match t {
            Table::Training { rows, .. } => {
                for (k, (g, x)) in rows.iter().enumerate() {
                    series_of(format!("tables[{i}].rows[{k}]"), g, x)?;
                }
            }
            Table::Attack { training, .. } => {
                for (g, x) in training {
                    series_of(format!("tables[{i}].training.{g}"), g, x)?;
                }
            }
            Table::Population { .. } | Table::Policies { .. } => {}
        }
    }
    for (i, f) in s.figures.iter().enumerate() {
        if let Figure::Curves { rows, .. } = f {
            for (k, (g, x)) in rows.iter().enumerate() {
                series_of(format!("figures[{i}].rows[{k}]"), g, x)?;
            }
        }
    }
    Ok(())
}

/// The files a figure writes under `figures/`: `NAME.svg` and `NAME.png`, or (episodes) the
/// folder `NAME`.
fn figure_files(f: &Figure) -> (&str, Vec<String>) {
    match f {
        Figure::Episodes { name, .. } => (name, vec![name.clone()]),
        Figure::Curves { name, .. } | Figure::Heatmap { name, .. } | Figure::Bars { name, .. } => {
            (name, vec![format!("{name}.svg"), format!("{name}.png")])
        }
    }
}

/// No two evaluations and no two figures share a file, on a case-sensitive disk or not, and
/// none takes a file the report writes itself: `eval/random*.csv` (the random baselines) and
/// `figures/influence_GROUP.*` (a group's manipulator influence). Files compared by their
/// lower-case names, so a name differing only in case is refused too: it would overwrite the
/// other on a case-insensitive disk.
fn check_output_names(plan: &Plan) -> Result<(), StudyError> {
    let s = &plan.file;
    let mut evals: Vec<(usize, String)> = Vec::new();
    for (i, e) in s.evaluations.iter().enumerate() {
        let field = format!("evaluations[{i}].name");
        let name = e.name();
        let lower = name.to_ascii_lowercase();
        if lower == "random" || lower.starts_with("random-") {
            return Err(StudyError::at(
                &plan.path,
                &field,
                format!(
                    "`{name}` would write eval/{name}.csv, a file of the random baseline \
                     (eval/random.csv, eval/random-ENV.csv): choose another name"
                ),
            ));
        }
        if let Some((j, other)) = evals.iter().find(|(_, o)| o.to_ascii_lowercase() == lower) {
            let why = if other == name { "names" } else { "differs only in case from" };
            return Err(StudyError::at(
                &plan.path,
                &field,
                format!(
                    "`{name}` {why} evaluations[{j}] (`{other}`): both would write eval/{name}.csv"
                ),
            ));
        }
        evals.push((i, name.to_string()));
    }
    let reserved: Vec<String> =
        s.runs.iter().map(|g| format!("influence_{}", g.name).to_ascii_lowercase()).collect();
    let mut written: Vec<(usize, String)> = Vec::new();
    for (i, f) in s.figures.iter().enumerate() {
        let field = format!("figures[{i}].name");
        let (name, files) = figure_files(f);
        if reserved.contains(&name.to_ascii_lowercase()) {
            return Err(StudyError::at(
                &plan.path,
                &field,
                format!(
                    "`{name}` is the report's own influence figure of a group: choose another name"
                ),
            ));
        }
        for file in &files {
            let lower = file.to_ascii_lowercase();
            if let Some((j, other)) = written.iter().find(|(_, o)| o.to_ascii_lowercase() == lower)
            {
                let why = if *other == *file { "" } else { ", a name differing only in case" };
                return Err(StudyError::at(
                    &plan.path,
                    &field,
                    format!("`{name}` writes figures/{file}, which figures[{j}] writes too{why}"),
                ));
            }
        }
        written.extend(files.into_iter().map(|file| (i, file)));
    }
    Ok(())
}

/// Evaluations, tables and figures name groups and evaluations that exist, and no two of
/// them write one file.
fn check_report(plan: &Plan) -> Result<(), StudyError> {
    let s = &plan.file;
    let group = |name: &str, field: String| {
        let (bare, selector) = split_cohort(name);
        if !s.runs.iter().any(|g| g.name == bare) {
            let hint = near(bare, s.runs.iter().map(|g| g.name.as_str()));
            return Err(StudyError::at(&plan.path, &field, format!("no group `{bare}`{hint}")));
        }
        if !selector.is_empty() && plan.runs_of(name).is_empty() {
            return Err(StudyError::at(
                &plan.path,
                &field,
                format!(
                    "`{name}` selects no run of group `{bare}`; its points: {}",
                    plan.cohorts(bare).join("; ")
                ),
            ));
        }
        Ok(())
    };
    for (i, e) in s.evaluations.iter().enumerate() {
        safe_name(&plan.path, &format!("evaluations[{i}].name"), e.name())?;
    }
    for (i, f) in s.figures.iter().enumerate() {
        let (Figure::Curves { name, .. }
        | Figure::Heatmap { name, .. }
        | Figure::Bars { name, .. }
        | Figure::Episodes { name, .. }) = f;
        safe_name(&plan.path, &format!("figures[{i}].name"), name)?;
    }
    check_output_names(plan)?;
    for (i, e) in s.evaluations.iter().enumerate() {
        let names: Vec<&String> = match e {
            Evaluation::Population { groups, .. } | Evaluation::Within { groups, .. } => {
                groups.iter().collect()
            }
            Evaluation::Cross { rows, cols, .. } => rows.iter().chain(cols).collect(),
        };
        for n in names {
            group(n, format!("evaluations[{i}]"))?;
        }
    }
    let eval = |name: &str, field: String| {
        if s.evaluations.iter().any(|e| e.name() == name) {
            Ok(())
        } else {
            let hint = near(name, s.evaluations.iter().map(Evaluation::name));
            Err(StudyError::at(&plan.path, &field, format!("no evaluation `{name}`{hint}")))
        }
    };
    for (i, t) in s.tables.iter().enumerate() {
        let f = format!("tables[{i}]");
        match t {
            Table::Training { rows, .. } => {
                rows.iter().try_for_each(|(g, _)| group(g, f.clone()))?
            }
            Table::Attack { evals, training, .. } => {
                evals.iter().try_for_each(|e| eval(e, f.clone()))?;
                training.keys().try_for_each(|g| group(g, f.clone()))?;
            }
            Table::Population { eval: e, .. } => eval(e, f)?,
            Table::Policies { groups, .. } => {
                groups.iter().try_for_each(|g| group(g, f.clone()))?
            }
        }
    }
    for (i, c) in s.claims.iter().enumerate() {
        let f = format!("claims[{i}]");
        if s.claims[..i].iter().any(|d| d.name == c.name) {
            return Err(StudyError::at(&plan.path, &f, format!("`{}` names two claims", c.name)));
        }
        if let Some(problem) = c.problem() {
            return Err(StudyError::at(&plan.path, &f, problem));
        }
        let (groups, evals) = c.references();
        groups.iter().try_for_each(|g| group(g, f.clone()))?;
        for g in &groups {
            let points = plan.cohorts(g);
            if points.len() > 1 {
                return Err(StudyError::at(
                    &plan.path,
                    &f,
                    format!(
                        "claim `{}` reads group `{g}`, whose runs are {} sweep points: name the \
                         one it reads ({})",
                        c.name,
                        points.len(),
                        points.iter().map(|p| format!("`{p}`")).collect::<Vec<_>>().join(", ")
                    ),
                ));
            }
        }
        evals.iter().try_for_each(|e| eval(e, f.clone()))?;
        for g in c.swing_groups() {
            if !plan.runs_of(g).iter().all(|&i| plan.runs[i].records_policies()) {
                return Err(StudyError::at(
                    &plan.path,
                    &f,
                    format!(
                        "claim `{}` reads the swings of group `{g}`'s policies over training, \
                         which its runs do not record: give the group `config: \
                         {{\"record_policies\": true}}`",
                        c.name
                    ),
                ));
            }
        }
    }
    for (i, fig) in s.figures.iter().enumerate() {
        let f = format!("figures[{i}]");
        match fig {
            Figure::Curves { rows, .. } => {
                rows.iter().try_for_each(|(g, _)| group(g, f.clone()))?
            }
            Figure::Heatmap { eval: e, .. }
            | Figure::Bars { eval: e, .. }
            | Figure::Episodes { eval: e, .. } => eval(e, f)?,
        }
    }
    Ok(())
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

/// A run's swept values as a cohort's selector text: `lambda=0.5, base_lr=0.1`.
fn point_text(point: &BTreeMap<SweepKey, String>) -> String {
    point.iter().map(|(k, v)| format!("{}={v}", k.name())).collect::<Vec<_>>().join(", ")
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    /// A spec's `param eps` trains as the spec writes it unless something sets it, while the
    /// paper's partner-play weight is a per-env hyperparameter: so every run of a shipped
    /// study whose spec declares `eps` states it (`set: {"eps": …}` or config
    /// `partner_play`), and none trains the spec's default by omission.
    #[test]
    fn shipped_studies_state_partner_play_wherever_a_spec_declares_eps() {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let mut unstated = Vec::new();
        let mut checked = 0;
        for entry in std::fs::read_dir(root.join("studies")).unwrap() {
            let path = entry.unwrap().path();
            let file = super::super::file::read(&path).unwrap();
            for budget in file.budgets.keys() {
                let tmp = tempfile::tempdir().unwrap();
                let plan = super::plan(&path, budget, Some(tmp.path())).unwrap();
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
                    if !set && !run.config.contains_key("partner_play") {
                        unstated.push(format!("{} {budget} {}", path.display(), run.id));
                    }
                }
            }
        }
        assert!(checked > 50, "runs checked: {checked}");
        assert!(unstated.is_empty(), "{} runs:\n{}", unstated.len(), unstated.join("\n"));
    }
}
