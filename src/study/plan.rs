//! Planning: a study file at one budget becomes a list of runs with stable ids, their fixed
//! agents resolved to other runs, and dependency waves. Every check runs here, before anything
//! is launched, and each error names the file and the field.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use petgraph::graph::DiGraph;

use super::file::{self, Budget, Evaluation, Figure, Group, StudyFile, Table};
use super::StudyError;
use crate::compile::Role;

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
    /// The swept values: key → value as text (load sweeps as `load.AGENT` → group).
    pub point: BTreeMap<String, String>,
    /// Its run dir.
    pub dir: PathBuf,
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
    /// Runs of group `name`.
    pub fn runs_of(&self, name: &str) -> Vec<usize> {
        (0..self.runs.len()).filter(|&i| self.file.runs[self.runs[i].group].name == name).collect()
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
            format!("no budget `{budget}`; this study has {}", names.join(", ")),
        ));
    };
    let base = path.parent().unwrap_or(Path::new("."));
    let order = group_order(path, &study)?;
    let mut agents: Vec<Vec<(String, Role)>> = vec![Vec::new(); study.runs.len()];
    for &g in &order {
        agents[g] = check_group(path, base, &study, g, &b, &agents)?;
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
            return Err(StudyError::at(path, &field, format!("no group `{g}`")));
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
                    return Err(StudyError::at(
                        path,
                        &field,
                        format!("no group `{src}` in this study to load from"),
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
        .map(|(k, v)| format!("{k}: {}", ron::to_string(v).unwrap_or_default()))
        .collect();
    format!("({})\n", fields.join(", "))
}

/// Check one group (spec, env, params, config, loads); returns its agents.
fn check_group(
    path: &Path,
    base: &Path,
    study: &StudyFile,
    g: usize,
    budget: &Budget,
    agents: &[Vec<(String, Role)>],
) -> Result<Vec<(String, Role)>, StudyError> {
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
    let (sets, mut config) = first_of_sweeps(path, g, group)?;
    config.extend(budget.config.clone());
    crate::train::config::ron_options()
        .from_str::<crate::train::ConfigFile>(&config_text(&config))
        .map_err(|e| {
            StudyError::at(path, &field("config"), format!("{} (budget config included)", e.code))
        })?;
    let schedule = crate::compile::compile_file(&spec, &sets).map_err(|e| {
        let problems: Vec<String> = e
            .problems
            .iter()
            .filter(|p| p.level == crate::diag::Level::Error)
            .map(|p| format!("{}: {}", p.code, p.message))
            .collect();
        StudyError::at(path, &field("set"), format!("{}: {}", spec.display(), problems.join("; ")))
    })?;
    let own: Vec<(String, Role)> =
        schedule.agents.iter().map(|a| (a.name.clone(), a.role.clone())).collect();
    check_loads(path, study, g, &spec, &own, agents)?;
    Ok(own)
}

/// Param values as `(name, value)`, in the order they are set.
type Sets = Vec<(String, f64)>;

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
        match key.split_once('.') {
            Some(("set", p)) => sets.push((p.into(), number(path, &f, first)?)),
            Some(("config", k)) => {
                config.insert(k.into(), first.clone());
            }
            _ => {
                return Err(StudyError::at(path, &f, "sweep keys are `set.PARAM` or `config.KEY`"))
            }
        }
        for v in values {
            if key.starts_with("set.") {
                number(path, &f, v)?;
            }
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
        if !own.iter().any(|(n, r)| n == agent && matches!(r, Role::Fixed)) {
            return Err(StudyError::at(
                path,
                &f,
                format!("{} has no fixed agent `{agent}`", spec.display()),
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
                return Err(StudyError::at(
                    path,
                    &f,
                    format!(
                        "`{s}`: group `{src}` has agents {}; name one as `{src}:AGENT`",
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
    let mut axes: Vec<(String, Vec<ron::Value>)> =
        group.sweep.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    let runs_here = |source: &str| {
        let name = source.split(':').next().unwrap_or("");
        study.runs.iter().position(|x| x.name == name).is_some_and(|i| included[i])
    };
    for (agent, sources) in &group.load {
        axes.push((
            format!("load.{agent}"),
            sources
                .iter()
                .filter(|s| runs_here(s))
                .map(|s| ron::Value::String(s.clone()))
                .collect(),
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
    let updates = ((base_updates as f64) * group.scale).round().max(1.0) as usize;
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
                let short = key.split_once('.').map_or(key.as_str(), |(_, s)| s);
                match key.split_once('.') {
                    Some(("set", k)) => {
                        run.sets.retain(|(n, _)| n != k);
                        run.sets.push((k.into(), number(path, key, v)?));
                    }
                    Some(("config", k)) => {
                        run.config.insert(k.into(), v.clone());
                    }
                    _ => {}
                }
                let text = match v {
                    ron::Value::String(s) => s.split(':').next().unwrap_or("").to_string(),
                    _ => fragment(v),
                };
                run.id.push_str(&format!(
                    "-{short}{}{text}",
                    if key.starts_with("load.") { "-" } else { "" }
                ));
                run.point.insert(key.clone(), text);
            }
            run.config.extend(budget.config.clone());
            run.id.push_str(&format!("-s{seed}"));
            run.loads = resolve_loads(path, study, g, &run, runs)?;
            run.dir = out.join("runs").join(&run.id);
            if runs.iter().any(|r| r.id == run.id) {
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
        let chosen = &run.point[&format!("load.{agent}")];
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

/// Evaluations, tables and figures name groups and evaluations that exist.
fn check_report(plan: &Plan) -> Result<(), StudyError> {
    let s = &plan.file;
    let group = |name: &str, field: String| {
        if s.runs.iter().any(|g| g.name == name) {
            Ok(())
        } else {
            Err(StudyError::at(&plan.path, &field, format!("no group `{name}`")))
        }
    };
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
            Err(StudyError::at(&plan.path, &field, format!("no evaluation `{name}`")))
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
