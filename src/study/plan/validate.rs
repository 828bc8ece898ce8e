//! Validation: every check of a study file at a budget, before anything is launched, each
//! error naming the file and the field: names and keys, budgets and configs, each group's
//! spec compiled at every swept value, fixed agents, evaluations, tables, figures, claims and
//! the output names.

use std::collections::BTreeMap;
use std::path::Path;

use super::*;

/// A group's agents and their roles, in declaration order.
pub(super) type GroupAgents = Vec<(String, Role)>;

/// Check one group (spec, env, params, config, loads); returns its agents and the return
/// series its runs write.
pub(super) fn check_group(
    path: &Path,
    base: &Path,
    study: &StudyFile,
    g: usize,
    (budget_name, budget): (&str, &Budget),
    agents: &[Vec<(String, Role)>],
) -> Result<(GroupAgents, Vec<crate::compile::SeriesKey>), StudyError> {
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
    let env = group_env(base, study, group).ok_or_else(|| {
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
    let base_updates = group.updates_at(budget_name, budget);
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
    Ok((own, schedule.series_keys()))
}

/// ` (did you mean `NAME`?)` for the candidate nearest `name` when it is a plausible typo,
/// else nothing: every name a study file looks up (budgets, groups, evaluations, agents,
/// series) is refused with it.
pub(super) fn near<'a>(name: &str, candidates: impl IntoIterator<Item = &'a str>) -> String {
    crate::diag::did_you_mean(name, candidates)
        .map_or(String::new(), |n| format!(" (did you mean `{n}`?)"))
}

/// Config keys the runner passes as `rpgc train` flags of its own (`--updates`, `--seed`): a
/// study that set them in a config would be silently overridden.
pub(super) const RUNNER_KEYS: [&str; 2] = ["updates", "seed"];

/// Refuse `value` at `field` unless [`is_safe_name`].
pub(super) fn safe_name(path: &Path, field: &str, value: &str) -> Result<(), StudyError> {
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
pub(super) fn is_key(s: &str) -> bool {
    s.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Config keys, param names and sweep keys are plain keys; none is a key the runner sets
/// itself; the budget's config does not override a key the group sweeps.
pub(super) fn check_keys(
    path: &Path,
    g: usize,
    group: &Group,
    budget: &Budget,
) -> Result<(), StudyError> {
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
pub(super) fn config_key(path: &Path, field: &str, key: &str) -> Result<(), StudyError> {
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
pub(super) fn check_budget(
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
    let envs: std::collections::BTreeSet<String> =
        (study.runs.iter()).filter_map(|g| group_env(base, study, g)).collect();
    for env in envs {
        // An env that cannot be made is reported by its group's check.
        let Ok(probe) = crate::env::make(&env, 1, 0, &Default::default()) else { continue };
        if let Err(crate::train::MemoryError { need_gib: gib, max_gib: limit, .. }) =
            crate::train::memory::check_evaluation(probe.spec(), b.episodes, EVAL_MEMORY_GIB)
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
pub(super) fn check_config(
    path: &Path,
    field: &str,
    config: &BTreeMap<String, ron::Value>,
    note: &str,
) -> Result<(), StudyError> {
    config_of(config)
        .map(drop)
        .map_err(|e| StudyError::at(path, field, format!("{}{note}", e.code)))
}

/// Compile `spec` with `sets`; its errors become the study's at `field`.
pub(super) fn compile_group(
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
pub(super) fn check_every_swept_value(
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
pub(super) fn first_of_sweeps(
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
pub(super) fn check_loads(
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

pub(super) fn number(path: &Path, field: &str, v: &ron::Value) -> Result<f64, StudyError> {
    v.clone().into_rust::<f64>().map_err(|_| StudyError::at(path, field, "params take numbers"))
}

/// A value as a short id fragment.
pub(super) fn fragment(v: &ron::Value) -> String {
    let s = ron::to_string(v).unwrap_or_default();
    s.chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '.' || c == '_' { c } else { '_' })
        .collect()
}

/// Evaluations name agents every run of their groups has, and tables and figures name
/// return series the groups' runs write, at a seat that exists (before anything trains).
pub(super) fn check_report_names(
    plan: &Plan,
    agents: &[Vec<(String, Role)>],
    series: &[Vec<crate::compile::SeriesKey>],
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
            let known: Vec<String> = known.iter().map(ToString::to_string).collect();
            return Err(StudyError::at(
                &plan.path,
                &field,
                format!(
                    "group `{group}` writes no series `{}`{}; it writes {}",
                    x.group,
                    near(&x.group.to_string(), known.iter().map(String::as_str)),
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
pub(super) fn figure_files(f: &Figure) -> (&str, Vec<String>) {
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
pub(super) fn check_output_names(plan: &Plan) -> Result<(), StudyError> {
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
/// The reward-shaping factor some run of `group` trains with, where one does (its config's
/// `shaped_reward_factor`, else its env's default: Overcooked's 1): its training returns then
/// count more than the game's reward.
fn shaping_of(plan: &Plan, group: &str) -> Option<f32> {
    plan.runs_of(group).into_iter().find_map(|i| {
        let run = &plan.runs[i];
        let factor = match run.config.shaped_reward_factor() {
            Some(f) => f,
            None => {
                crate::env::make(&run.env, 1, 0, &Default::default())
                    .ok()?
                    .spec()
                    .default_shaped_reward_factor
            }
        };
        (factor != 0.0).then_some(factor)
    })
}

pub(super) fn check_report(plan: &Plan) -> Result<(), StudyError> {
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
        for g in c.training_against_evaluations() {
            if let Some(factor) = shaping_of(plan, g) {
                return Err(StudyError::at(
                    &plan.path,
                    &f,
                    format!(
                        "claim `{}` compares group `{g}`'s training return, which counts the \
                         reward shaping its runs train with (`shaped_reward_factor` {factor}), \
                         with an evaluation, which counts the game's reward alone: compare an \
                         evaluation of the group (its self-play in a `Population`) instead",
                        c.name
                    ),
                ));
            }
        }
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
