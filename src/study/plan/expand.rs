//! Expansion: a study's groups, in dependency order, become runs: each sweep point and seed
//! one run with its id, env, updates, params, config and the runs its fixed agents load from.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::*;

/// Which groups run at budget `name` ([`Budget::groups`]): each named group exists, and each
/// one that loads agents keeps a source group.
pub(super) fn included_groups(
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
pub(super) fn group_order(path: &Path, study: &StudyFile) -> Result<Vec<usize>, StudyError> {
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

/// A run's config keys as the study file writes them (a group's, its sweep point's and its
/// budget's, the budget's winning), read as the config they set: the study file's RON values
/// become the run's typed config once, here.
pub(super) fn config_of(
    config: &BTreeMap<String, ron::Value>,
) -> Result<ConfigFile, ron::error::SpannedError> {
    crate::train::config::ron_options().from_str(&config_text(config))
}

/// Config keys as one config file's text, each value as the study file wrote it.
fn config_text(config: &BTreeMap<String, ron::Value>) -> String {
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

/// `updates` times a group's `scale`, rounded, at least 1; `None` past [`MAX_UPDATES`].
pub(super) fn scaled_updates(updates: usize, scale: f64) -> Option<usize> {
    let scaled = ((updates as f64) * scale).round().max(1.0);
    (scaled <= MAX_UPDATES as f64).then_some(scaled as usize)
}

/// Param values as `(name, value)`, in the order they are set.
pub(super) type Sets = Vec<(String, f64)>;

/// `sets` with the budget's params over them (each replaced where already set).
pub(super) fn with_budget_sets(sets: &mut Sets, budget: &Budget) {
    for (k, v) in &budget.set {
        sets.retain(|(n, _)| n != k);
        sets.push((k.clone(), *v));
    }
}

/// The env group `group` of `study` (in folder `base`) plays, resolved: its own, else the
/// study's; `None` where neither names one.
pub(super) fn group_env(base: &Path, study: &StudyFile, group: &Group) -> Option<String> {
    group.env.as_deref().or(study.env.as_deref()).map(|e| resolve_env(base, e))
}

/// Env `name` of a study file in folder `base`: a game file's relative path is relative to the
/// study file, like every other path in it.
pub(super) fn resolve_env(base: &Path, name: &str) -> String {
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
pub(super) fn expand_group(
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
    let base_updates = group.updates_at(budget_name, budget);
    // Within the bound: check_group refused the group otherwise.
    let updates = scaled_updates(base_updates, group.scale).unwrap_or(MAX_UPDATES);
    let env = group_env(base, study, group).unwrap_or_default();
    for &seed in seeds {
        for p in &points {
            let mut run = PlannedRun {
                id: group.name.clone(),
                group: g,
                seed,
                spec: base.join(&group.spec),
                env: env.clone(),
                sets: group.set.iter().map(|(k, v)| (k.clone(), *v)).collect(),
                config: ConfigFile::default(),
                loads: Vec::new(),
                updates,
                point: BTreeMap::new(),
                dir: PathBuf::new(),
            };
            let mut config = group.config.clone();
            for ((key, values), &i) in axes.iter().zip(p) {
                let v = &values[i];
                match key {
                    SweepKey::Set(k) => {
                        run.sets.retain(|(n, _)| n != k);
                        run.sets.push((k.clone(), number(path, &key.to_string(), v)?));
                    }
                    SweepKey::Config(k) => {
                        config.insert(k.clone(), v.clone());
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
            config.extend(budget.config.clone());
            // Checked by `check_config` with these same keys: an error here names the group.
            run.config = config_of(&config).map_err(|e| {
                StudyError::at(path, &format!("runs[{g}].config"), e.code.to_string())
            })?;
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
pub(super) fn resolve_loads(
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

/// A run's swept values as a cohort's selector text: `lambda=0.5, base_lr=0.1`.
pub(super) fn point_text(point: &BTreeMap<SweepKey, String>) -> String {
    point.iter().map(|(k, v)| format!("{}={v}", k.name())).collect::<Vec<_>>().join(", ")
}

/// In a study of several envs, give each claim's `Random` the env of what it is compared
/// with, so a claim on one env is never judged against another env's random pair; a
/// `Random` that names its env must name one of the study's. A study of one env keeps
/// `Random` as written (its one random pair).
///
/// # Errors
/// A `Random` compared with no group's quantity or with groups of several envs, or naming an
/// env no group runs on: the study file must name the env.
pub(super) fn resolve_random_envs(
    path: &Path,
    base: &Path,
    study: &mut StudyFile,
) -> Result<(), StudyError> {
    let env_of_group: BTreeMap<String, String> = (study.runs.iter())
        .filter_map(|g| Some((g.name.clone(), group_env(base, study, g)?)))
        .collect();
    let envs: std::collections::BTreeSet<&String> = env_of_group.values().collect();
    let several = envs.len() > 1;
    let known: Vec<String> = envs.into_iter().cloned().collect();
    for (i, claim) in study.claims.iter_mut().enumerate() {
        let field = |part: &str| format!("claims[{i}].{part}");
        let predicates = std::iter::once(("holds", &mut claim.holds))
            .chain(claim.contrast.as_mut().map(|c| ("contrast", c)));
        for (part, predicate) in predicates {
            for (env, partner) in predicate.compared_randoms() {
                if let Some(named) = env.as_mut() {
                    let resolved = resolve_env(base, named);
                    if !known.contains(&resolved) {
                        return Err(StudyError::at(
                            path,
                            &field(part),
                            format!(
                                "`Random` names env `{named}`, on which no group runs; the study's \
                                 envs: {}",
                                known.join(", ")
                            ),
                        ));
                    }
                    *named = resolved;
                    continue;
                }
                if !several {
                    continue;
                }
                let mut on: Vec<&String> = crate::study::claims::groups_of(&partner)
                    .into_iter()
                    .filter_map(|g| env_of_group.get(split_cohort(g).0))
                    .collect();
                on.sort();
                on.dedup();
                match on.as_slice() {
                    [one] => *env = Some((*one).clone()),
                    _ => {
                        return Err(StudyError::at(
                            path,
                            &field(part),
                            format!(
                                "`Random` is compared with {}: in a study of several envs, name \
                                 the env whose random pair it reads (`Random(env: \"…\")`)",
                                if on.is_empty() {
                                    "no group's quantity".to_string()
                                } else {
                                    let on: Vec<&str> = on.iter().map(|e| e.as_str()).collect();
                                    format!("groups on several envs ({})", on.join(", "))
                                }
                            ),
                        ))
                    }
                }
            }
        }
    }
    Ok(())
}
