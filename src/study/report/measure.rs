//! The report's first phase: everything that reads runs, evaluates or plays. Each finished
//! run's curves, policies and manipulator steps are read, every evaluation (and each env's
//! uniform-random pair) is run or read back from its cache under `eval/` (keyed by a hash of
//! its inputs), and each `Episodes` figure's episodes are played and chosen; the result is
//! [`Data`], from which the rest of the report is computed without touching a run.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use super::super::file::{Evaluation, Figure};
use super::super::identity::Standing;
use super::super::plan::Plan;
use super::super::{write_output, StudyError};
use super::data::{Data, Policies, RelativeSteps};
use super::{Scope, UnfinishedRun};
use crate::eval::{self, AgentRef, Cell, RunAgents};
use crate::run::{Dir as RunDir, PolicyPaths};

/// The name of the random pair's evaluation (`eval/random.csv`) and of its agent.
const RANDOM: &str = "random";

/// A run's final policies from its summary (matrix games; empty elsewhere).
fn read_policies(dir: &Path) -> Result<Policies, StudyError> {
    Ok(RunDir::new(dir).summary()?.policies)
}

/// Cells per env.
type EnvCells = BTreeMap<String, Vec<Cell>>;

/// The uniform-random pair of every env the study's runs play, evaluated as the trained
/// pairs are: the networks of the env's first run with every parameter zero (zero logits:
/// uniform over the legal actions), cached like the other evaluations, as `eval/random.csv`
/// for the first run's env and `eval/random-ENV.csv` (the env's name made a file name) for
/// every other, so a study over several envs (or without evaluations, as the matrix games)
/// judges each run against a random pair of its own env. Where that run trained with reward
/// shaping (Overcooked), the pair's returns are also counted with it
/// ([`eval::Metric::ReturnShapedRow`]), so training returns, which count the shaping, are
/// judged against a random pair's counted the same way; the second map is that factor per env.
fn random_baselines(plan: &Plan) -> Result<(EnvCells, BTreeMap<String, f32>), StudyError> {
    let (mut out, mut shaping) = (BTreeMap::new(), BTreeMap::new());
    for (i, r) in plan.runs.iter().enumerate() {
        if out.contains_key(&r.env) {
            continue;
        }
        let mut run = eval::load_run_on(&plan.runs[i].dir, RANDOM, &r.env)?;
        let Some(zero) = run.uniform_random() else { continue };
        run.agents = vec![(RANDOM.to_string(), zero)];
        // Its cache key names no checkpoint: the zero networks depend only on the shapes.
        run.checkpoint_sha256 = format!("uniform {:?} {:?}", run.shape, run.features);
        let pair = ((0, RANDOM.to_string()), (0, RANDOM.to_string()));
        let name = if out.is_empty() {
            RANDOM.to_string()
        } else {
            let slug: String =
                r.env.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '-' }).collect();
            format!("{RANDOM}-{slug}")
        };
        let shaped = (run.shaped_factor != 0.0).then_some(run.shaped_factor);
        shaping.insert(r.env.clone(), run.shaped_factor);
        out.insert(r.env.clone(), cached_evaluation(plan, &name, &[run], &[pair], shaped)?);
    }
    Ok((out, shaping))
}

/// Read every run, run (or read back) every evaluation and play every figure's episodes:
/// of every run done or, with [`Scope::SoFar`], of every run started, each unfinished one at
/// its latest checkpoint.
///
/// # Errors
/// Missing runs (the study has not finished; with [`Scope::SoFar`], a run not started or not
/// checked yet), unreadable run dirs, unwritable caches, agents that cannot be loaded or
/// played.
pub(crate) fn measure(plan: &Plan, scope: Scope) -> Result<Data<'_>, StudyError> {
    // Where the runs stand is read once, by the survey `study status` prints. Evaluations are
    // cached by the content hash of the checkpoint they read, so a partial report's cells
    // never stand for the finished run's.
    let survey = super::super::identity::survey(plan)?;
    let left: Vec<usize> = match scope {
        Scope::Finished => survey.unfinished(),
        // A partial run is reported only once checked to be the run the study asks for (a
        // run whose sources are unfinished is not checked yet).
        Scope::SoFar => (survey.unfinished().into_iter())
            .filter(|&i| match survey.runs[i].standing {
                Standing::Partial => !survey.runs[i].current,
                Standing::TrainsFurther { .. } => false,
                _ => true,
            })
            .collect(),
    };
    if !left.is_empty() {
        let stale = match survey.stale.len() {
            0 => String::new(),
            k => format!(", and {k} stale"),
        };
        let reason = match scope {
            Scope::Finished => format!(
                "{} runs are not finished ({}…){stale}: run `rpgc study run` first (`rpgc study \
                 status` lists them), or report the study so far with `--partial`",
                left.len(),
                plan.runs[left[0]].id
            ),
            Scope::SoFar => format!(
                "{} runs cannot be reported yet ({}…){stale}: a partial report needs every run \
                 started and its sources finished (`rpgc study status` lists them)",
                left.len(),
                plan.runs[left[0]].id
            ),
        };
        return Err(StudyError::Io { path: plan.out.display().to_string(), reason });
    }
    for sub in ["eval", "csv", "figures", "report.md"] {
        plan.check_inside_out(&plan.out.join(sub))?;
    }
    // Only the runs the study asks for are reported.
    if !survey.stale.is_empty() {
        return Err(super::super::identity::refusal(plan, &survey.stale));
    }
    // The updates each run is read at: its checkpoint's. A run still training may have
    // records past its checkpoint; they are left out, so records and evaluations are of one
    // moment.
    let mut unfinished = Vec::new();
    let mut reads_at = Vec::with_capacity(plan.runs.len());
    for (i, r) in plan.runs.iter().enumerate() {
        let at = match survey.runs[i].standing {
            Standing::Done => r.updates,
            _ => {
                let trained = super::super::identity::trained_updates(&r.dir)?;
                unfinished.push(UnfinishedRun { run: r.id.clone(), trained, updates: r.updates });
                trained
            }
        };
        reads_at.push(at);
    }
    let mut curves = Vec::new();
    for (r, &at) in plan.runs.iter().zip(&reads_at) {
        let run = RunDir::new(&r.dir);
        let mut c = run.return_curves()?;
        if at < r.updates {
            for points in c.values_mut() {
                points.retain(|(u, _)| *u < at);
            }
        }
        // A run holds one record per update; fewer (an emptied or cut file) would silently
        // shorten its curves and training tables, so the report refuses instead.
        let recorded = c.values().flatten().map(|(u, _)| *u).collect::<BTreeSet<_>>().len();
        if recorded < at {
            return Err(StudyError::Io {
                path: run.metrics_path().display().to_string(),
                reason: format!(
                    "holds the records of {recorded} of the run's {at} updates, so its curves \
                     and training tables would be cut short; the records cannot be made \
                     again: remove {} and run `rpgc study run` to train the run again",
                    r.dir.display()
                ),
            });
        }
        curves.push(c);
    }
    let mut evals = BTreeMap::new();
    for e in &plan.file.evaluations {
        evals.insert(e.name().to_string(), evaluation(plan, e)?);
    }
    let (random, random_shaping) = random_baselines(plan)?;
    // What each run's training returns count beyond the game's reward.
    let shaping = (plan.runs.iter())
        .map(|r| {
            let run = RunDir::new(&r.dir);
            Ok(if run.has_config() { run.config()?.rollout.shaped_reward_factor } else { 0.0 })
        })
        .collect::<Result<_, StudyError>>()?;
    // An unfinished run has no summary, so no final policies (matrix games' policy claims
    // are not run on it).
    let policies = (plan.runs.iter().zip(&reads_at))
        .map(|(r, &at)| match at < r.updates {
            true => Ok(Policies::new()),
            false => read_policies(&r.dir),
        })
        .collect::<Result<_, _>>()?;
    let policy_paths = (plan.runs.iter().zip(&reads_at))
        .map(|(r, &at)| match r.records_policies() {
            true => RunDir::new(&r.dir).policy_paths().map(|mut paths| {
                paths.values_mut().for_each(|rows| rows.truncate(at));
                paths
            }),
            false => Ok(PolicyPaths::new()),
        })
        .collect::<Result<_, _>>()?;
    let relative_steps = (plan.runs.iter().zip(&reads_at))
        .map(|(r, &at)| relative_steps(&r.dir, at))
        .collect::<Result<_, _>>()?;
    let mut episodes = BTreeMap::new();
    for f in &plan.file.figures {
        if let Figure::Episodes { name, eval: e } = f {
            if let Some(played) = super::super::figures::play_episodes(plan, name, e, &evals[e])? {
                episodes.insert(name.clone(), played);
            }
        }
    }
    Ok(Data {
        plan,
        curves,
        evals,
        random,
        random_shaping,
        shaping,
        policies,
        policy_paths,
        relative_steps,
        episodes,
        unfinished,
    })
}

/// What decides an evaluation's cells: every pair with the content hash of the checkpoint
/// each agent is read from, the env, the episodes and the evaluation seed.
fn evaluation_key(
    plan: &Plan,
    loaded: &[RunAgents],
    pairs: &[(AgentRef, AgentRef)],
) -> serde_json::Value {
    let agent = |(k, name): &AgentRef| {
        serde_json::json!({
            "run": loaded[*k].label,
            "agent": name,
            "checkpoint_sha256": loaded[*k].checkpoint_sha256,
            "env": loaded[*k].env,
        })
    };
    let pairs: Vec<serde_json::Value> =
        pairs.iter().map(|(a, b)| serde_json::json!([agent(a), agent(b)])).collect();
    serde_json::json!({
        "semantics": crate::run::record::TRAINING_SEMANTICS,
        "episodes": plan.budget.episodes,
        "eval_seed": eval::DEFAULT_EVAL_SEED,
        "pairs": pairs,
    })
}

/// The cells of evaluation `e`: from its CSV when an earlier report evaluated exactly these
/// inputs (its key file `eval/NAME.key.json` holds their hash), else evaluated now.
fn evaluation(plan: &Plan, e: &Evaluation) -> Result<Vec<Cell>, StudyError> {
    // On the env the study names now (the run's game by its path today), which the survey
    // found to be the run's.
    let load = |i: usize| eval::load_run_on(&plan.runs[i].dir, &plan.runs[i].id, &plan.runs[i].env);
    let runs_of =
        |groups: &[String]| -> Vec<usize> { groups.iter().flat_map(|g| plan.runs_of(g)).collect() };
    let mut loaded: Vec<RunAgents> = Vec::new();
    let mut pairs: Vec<(AgentRef, AgentRef)> = Vec::new();
    match e {
        Evaluation::Population { groups, .. } => {
            for i in runs_of(groups) {
                loaded.push(load(i)?);
            }
            let refs: Vec<AgentRef> = loaded
                .iter()
                .enumerate()
                .flat_map(|(k, r)| r.agents.iter().map(move |(n, _)| (k, n.clone())))
                .collect();
            for (k, a) in refs.iter().enumerate() {
                pairs.extend(refs[k..].iter().map(|b| (a.clone(), b.clone())));
            }
        }
        Evaluation::Within { groups, row, col, .. } => {
            for (k, i) in runs_of(groups).into_iter().enumerate() {
                loaded.push(load(i)?);
                pairs.push(((k, row.clone()), (k, col.clone())));
            }
        }
        Evaluation::Cross { rows, row_agent, cols, col_agent, same_seed, .. } => {
            let (r, c) = (runs_of(rows), runs_of(cols));
            for &i in r.iter().chain(&c) {
                loaded.push(load(i)?);
            }
            for (a, &i) in r.iter().enumerate() {
                for (b, &j) in c.iter().enumerate() {
                    if !*same_seed || plan.runs[i].seed == plan.runs[j].seed {
                        pairs.push(((a, row_agent.clone()), (r.len() + b, col_agent.clone())));
                    }
                }
            }
        }
    }
    cached_evaluation(plan, e.name(), &loaded, &pairs, None)
}

/// The cells of `pairs` of `loaded` runs, read from `eval/NAME.csv` when its key file says it
/// holds exactly these inputs, else evaluated and cached.
///
/// With `shaped` (the random pair of an env whose runs train with reward shaping at that
/// factor), the first pair's returns counted with the shaping are added
/// ([`eval::shaped_self_play`]), and the factor is among the cache's inputs.
fn cached_evaluation(
    plan: &Plan,
    name: &str,
    loaded: &[RunAgents],
    pairs: &[(AgentRef, AgentRef)],
    shaped: Option<f32>,
) -> Result<Vec<Cell>, StudyError> {
    let path = plan.out.join("eval").join(format!("{name}.csv"));
    let key_path = plan.out.join("eval").join(format!("{name}.key.json"));
    let mut inputs = evaluation_key(plan, loaded, pairs);
    if let Some(factor) = shaped {
        inputs["shaped_reward_factor"] = serde_json::json!(factor);
    }
    let key = crate::run::checkpoint::sha256(&serde_json::to_vec(&inputs).unwrap_or_default());
    let record = crate::io::read_capped(&key_path, crate::io::MAX_INPUT_BYTES)
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok());
    // The cache holds when its key names these inputs and the CSV is the one written under
    // it (its content hash): a truncated, edited or swapped CSV is evaluated again.
    if let Some(record) = record.filter(|v| v["sha256"] == key) {
        if let Ok(text) = crate::io::read_text(&path, crate::io::MAX_RUN_FILE_BYTES) {
            let content = crate::run::checkpoint::sha256(text.as_bytes());
            if record["csv_sha256"] == content.as_str() {
                if let Ok(cells) = eval::from_csv(&text) {
                    return Ok(cells);
                }
            }
        }
    }
    let (episodes, seed) = (plan.budget.episodes, eval::DEFAULT_EVAL_SEED);
    let mut cells = eval::evaluate(loaded, pairs, episodes, seed)?;
    if let (Some(_), Some(((k, agent), _))) = (shaped, pairs.first()) {
        cells.extend(eval::shaped_self_play(&loaded[*k], agent, episodes, seed)?);
    }
    // The key after the CSV: a kill between the two leaves a key that does not match.
    let _ = std::fs::remove_file(&key_path);
    let csv = eval::to_csv(&cells);
    write_output(&path, csv.as_bytes())?;
    let content = crate::run::checkpoint::sha256(csv.as_bytes());
    let record = serde_json::json!({ "sha256": key, "csv_sha256": content, "inputs": inputs });
    write_output(&key_path, serde_json::to_string_pretty(&record).unwrap_or_default().as_bytes())?;
    Ok(cells)
}

/// Each manipulator's step relative to a full Adam step over run `dir`'s updates before `until`
/// (`relative_steps`, docs/training.md "Manipulator influence"); empty for a run without
/// manipulators or recorded without the metric.
fn relative_steps(dir: &Path, until: usize) -> Result<RelativeSteps, StudyError> {
    let mut by_manipulator = RelativeSteps::new();
    for m in RunDir::new(dir).metrics()? {
        if m.update >= until {
            break;
        }
        for (name, r) in &m.relative_steps {
            let points = by_manipulator.entry(name.clone()).or_default();
            points.push((m.update as f64, f64::from(*r)));
        }
    }
    Ok(by_manipulator)
}
