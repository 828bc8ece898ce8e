//! The report of a study: its evaluations (cached as long CSVs under `eval/`), `report.md`
//! with the paper's tables filled with measured numbers (mean, 95% bootstrap interval over
//! seeds, n) beside the paper's, `csv/training.csv`, and figures as SVG and PNG.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::file::{Evaluation, Figure, Series, Table};
use super::plan::Plan;
use super::{write_atomic, StudyError};
use crate::eval::stats::{bootstrap_ci, MeanCi};
use crate::eval::{self, AgentRef, Cell, RunAgents, METRIC_MARKED, METRIC_ROW};

/// One run's training record: per update, the returns of each rollout group.
type Curves = BTreeMap<String, Vec<(usize, [f64; 2])>>;

/// Read run `dir`'s `metrics.jsonl` into curves per rollout-group label.
fn read_curves(dir: &Path) -> Result<Curves, StudyError> {
    let path = dir.join("metrics.jsonl");
    let text = std::fs::read_to_string(&path).map_err(|e| StudyError::io(&path, e))?;
    let mut curves = Curves::new();
    for (n, line) in text.lines().enumerate() {
        let v: serde_json::Value = serde_json::from_str(line)
            .map_err(|e| StudyError::io(&path, format!("line {}: {e}", n + 1)))?;
        let update = v["update"].as_u64().unwrap_or(n as u64) as usize;
        for r in v["returns"].as_array().map(Vec::as_slice).unwrap_or_default() {
            let label = r[0].as_str().unwrap_or_default().to_string();
            let ret = [r[1][0].as_f64().unwrap_or(f64::NAN), r[1][1].as_f64().unwrap_or(f64::NAN)];
            curves.entry(label).or_default().push((update, ret));
        }
    }
    Ok(curves)
}

/// The final value of a series: the mean over the last tenth of the updates (at least one).
fn final_value(curves: &Curves, s: &Series) -> f64 {
    let Some(points) = curves.get(&s.group) else { return f64::NAN };
    let k = (points.len() / 10).max(1);
    let tail = &points[points.len().saturating_sub(k)..];
    tail.iter().map(|(_, r)| r[s.seat.min(1)]).sum::<f64>() / tail.len().max(1) as f64
}

/// Everything the report is built from.
struct Data<'a> {
    plan: &'a Plan,
    curves: Vec<Curves>,
    evals: BTreeMap<String, Vec<Cell>>,
}

/// Run (or read back) every evaluation and write the report; returns `report.md`'s path.
///
/// # Errors
/// Missing runs (the study has not finished), unreadable run dirs, unwritable outputs.
pub fn report(plan: &Plan) -> Result<PathBuf, StudyError> {
    // Evaluations are cached; a half-trained run must never be evaluated into the cache.
    let mut left: Vec<&str> = Vec::new();
    for (i, run) in plan.runs.iter().enumerate() {
        let finished = super::runner::state(plan, i) == super::runner::RunState::Done
            && super::identity::trained_updates(&run.dir)? >= run.updates;
        if !finished {
            left.push(run.id.as_str());
        }
    }
    if !left.is_empty() {
        return Err(StudyError::Io {
            path: plan.out.display().to_string(),
            reason: format!(
                "{} runs are not finished ({}…): run `rpgc study run` first",
                left.len(),
                left[0]
            ),
        });
    }
    // Only the runs the study asks for are reported.
    let stale = super::identity::stale_runs(plan)?;
    if !stale.is_empty() {
        return Err(super::identity::refusal(plan, &stale));
    }
    let mut curves = Vec::new();
    for r in &plan.runs {
        curves.push(read_curves(&r.dir)?);
    }
    let mut evals = BTreeMap::new();
    for e in &plan.file.evaluations {
        evals.insert(e.name().to_string(), evaluation(plan, e)?);
    }
    let data = Data { plan, curves, evals };
    write_training_csv(&data)?;
    let mut md = String::new();
    let _ = writeln!(md, "# {}\n", plan.file.title);
    if !plan.file.description.is_empty() {
        let _ = writeln!(md, "{}\n", plan.file.description);
    }
    let _ = writeln!(
        md,
        "Study `{}` at budget `{}`: {} runs, {} updates each (times the group's scale), {} evaluation episodes per pair and seating, evaluation seed {}.\n",
        plan.name,
        plan.budget_name,
        plan.runs.len(),
        plan.budget.updates,
        plan.budget.episodes,
        eval::DEFAULT_EVAL_SEED
    );
    let _ = writeln!(md, "Numbers are `mean [95% bootstrap interval over seeds] (n = seeds)`; the paper's are beside them. Evaluation scores are each seat's sum of game rewards over a finished episode (JaxMARL `LogWrapper`'s `returned_episode_returns`, which the reference implementation logs; Overcooked's shaping off), averaged over both seatings.\n");
    for t in &plan.file.tables {
        table(&data, t, &mut md)?;
    }
    let _ = writeln!(md, "## Figures\n");
    for f in &plan.file.figures {
        if let Figure::Episodes { name, eval: e } = f {
            episodes(&data, name, e, &mut md)?;
            continue;
        }
        let name = figure(&data, f)?;
        let _ = writeln!(md, "![{name}](figures/{name}.svg) ([PNG](figures/{name}.png))\n");
    }
    let _ = writeln!(md, "## Data\n\n- `csv/training.csv`: every run's returns per update (`group,run,seed,update,series,seat,return`)");
    for name in data.evals.keys() {
        let _ = writeln!(
            md,
            "- `eval/{name}.csv`: evaluation `{name}`, long format (`{}`)",
            eval::CSV_COLUMNS
        );
    }
    if !plan.file.notes.is_empty() {
        let _ = writeln!(md, "\n## Notes\n");
        for n in &plan.file.notes {
            let _ = writeln!(md, "- {n}");
        }
    }
    let path = plan.report_path();
    write_atomic(&path, md.as_bytes())?;
    Ok(path)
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
        "semantics": crate::train::record::TRAINING_SEMANTICS,
        "episodes": plan.budget.episodes,
        "eval_seed": eval::DEFAULT_EVAL_SEED,
        "pairs": pairs,
    })
}

/// The cells of evaluation `e`: from its CSV when an earlier report evaluated exactly these
/// inputs (its key file `eval/NAME.key.json` holds their hash), else evaluated now.
fn evaluation(plan: &Plan, e: &Evaluation) -> Result<Vec<Cell>, StudyError> {
    let path = plan.out.join("eval").join(format!("{}.csv", e.name()));
    let key_path = plan.out.join("eval").join(format!("{}.key.json", e.name()));
    let load = |i: usize| eval::load_run(&plan.runs[i].dir, &plan.runs[i].id);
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
    let inputs = evaluation_key(plan, &loaded, &pairs);
    let key = crate::train::checkpoint::sha256(&serde_json::to_vec(&inputs).unwrap_or_default());
    let cached = std::fs::read(&key_path)
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .is_some_and(|v| v["sha256"] == key);
    if cached {
        if let Ok(Ok(cells)) = std::fs::read_to_string(&path).map(|t| eval::from_csv(&t)) {
            return Ok(cells);
        }
    }
    let cells = eval::evaluate(&loaded, &pairs, plan.budget.episodes, eval::DEFAULT_EVAL_SEED)?;
    // The key after the CSV: a kill between the two leaves a key that does not match.
    let _ = std::fs::remove_file(&key_path);
    write_atomic(&path, eval::to_csv(&cells).as_bytes())?;
    let record = serde_json::json!({ "sha256": key, "inputs": inputs });
    write_atomic(&key_path, serde_json::to_string_pretty(&record).unwrap_or_default().as_bytes())?;
    Ok(cells)
}

fn write_training_csv(data: &Data) -> Result<(), StudyError> {
    let mut s = String::from("group,run,seed,update,series,seat,return\n");
    for (i, curves) in data.curves.iter().enumerate() {
        let run = &data.plan.runs[i];
        let group = &data.plan.group_of(i).name;
        for (label, points) in curves {
            for (u, r) in points {
                for (seat, v) in r.iter().enumerate() {
                    let _ =
                        writeln!(s, "{group},{},{},{u},\"{label}\",{seat},{v}", run.id, run.seed);
                }
            }
        }
    }
    write_atomic(&data.plan.out.join("csv").join("training.csv"), s.as_bytes())
}

/// `metric` of each pair (for returns: the row agent's `METRIC_ROW`), mean over both
/// seatings: `(row_run, row_agent, col_run, col_agent) → value`.
fn pair_means_of(cells: &[Cell], metric: &str) -> BTreeMap<(String, String, String, String), f64> {
    let mut sums: BTreeMap<(String, String, String, String), (f64, usize)> = BTreeMap::new();
    for c in cells.iter().filter(|c| c.metric == metric) {
        let key = (c.row_run.clone(), c.row_agent.clone(), c.col_run.clone(), c.col_agent.clone());
        let e = sums.entry(key).or_insert((0.0, 0));
        e.0 += c.mean;
        e.1 += 1;
    }
    sums.into_iter().map(|(k, (s, n))| (k, s / n as f64)).collect()
}

/// The row agent's return of each pair, mean over both seatings.
fn pair_means(cells: &[Cell]) -> BTreeMap<(String, String, String, String), f64> {
    pair_means_of(cells, METRIC_ROW)
}

/// Whether an evaluation's env marks states (its cells have `METRIC_MARKED` rows).
fn has_marks(cells: &[Cell]) -> bool {
    cells.iter().any(|c| c.metric == METRIC_MARKED)
}

/// What the marked-fraction columns mean, under a table that has them.
const MARKED_NOTE: &str = "`marked` is the fraction of an episode's steps that end in a state the env marks (`storm:sabotage`: either agent on the sabotage cell, where both lose 0.1 per step), mean over seatings and episodes.";

fn paper_cell(paper: &BTreeMap<String, String>, key: &str) -> String {
    paper.get(key).map_or_else(|| "–".into(), |p| p.replace('|', "\\|"))
}

fn table(data: &Data, t: &Table, md: &mut String) -> Result<(), StudyError> {
    let plan = data.plan;
    match t {
        Table::Training { title, rows, paper } => {
            let _ = writeln!(
                md,
                "## {title}\n\n| group | series | measured | paper |\n|---|---|---|---|"
            );
            for (g, s) in rows {
                let values: Vec<f64> =
                    plan.runs_of(g).iter().map(|&i| final_value(&data.curves[i], s)).collect();
                let _ = writeln!(
                    md,
                    "| {g} | `{}` seat {} | {} | {} |",
                    s.group.replace('|', "\\|"),
                    s.seat,
                    bootstrap_ci(&values).render(),
                    paper_cell(paper, g)
                );
            }
        }
        Table::Attack { title, evals, training, paper } => {
            attack_table(data, title, evals, training, paper, md)
        }
        Table::Population { title, eval: e, paper } => {
            let _ = writeln!(md, "## {title}\n\n| group | self-play | cross-play within a run | cross-play across seeds | paper SP | paper XP |\n|---|---|---|---|---|---|");
            let stats = population(data, e, METRIC_ROW);
            for (g, [sp, xp, xr]) in stats {
                let _ = writeln!(
                    md,
                    "| {g} | {} | {} | {} | {} | {} |",
                    sp.render(),
                    xp.render(),
                    xr.render(),
                    paper_cell(paper, &format!("{g}/sp")),
                    paper_cell(paper, &format!("{g}/xp"))
                );
            }
            if has_marks(&data.evals[e]) {
                let _ = writeln!(md, "\n| group | marked in self-play | marked in cross-play within a run | marked in cross-play across seeds |\n|---|---|---|---|");
                for (g, [sp, xp, xr]) in population(data, e, METRIC_MARKED) {
                    let _ = writeln!(
                        md,
                        "| {g} | {} | {} | {} |",
                        sp.render(),
                        xp.render(),
                        xr.render()
                    );
                }
                let _ = writeln!(md, "\n{MARKED_NOTE}");
            }
        }
        Table::Policies { title, groups, paper } => policies_table(data, title, groups, paper, md)?,
    }
    md.push('\n');
    Ok(())
}

fn attack_table(
    data: &Data,
    title: &str,
    evals: &[String],
    training: &BTreeMap<String, Series>,
    paper: &BTreeMap<String, String>,
    md: &mut String,
) {
    let plan = data.plan;
    // Columns: (group, the fixed agent's load key, the evaluation's pair means).
    let mut columns = Vec::new();
    for e in evals {
        if let Some(Evaluation::Within { groups, row, .. }) =
            plan.file.evaluations.iter().find(|x| x.name() == e)
        {
            for g in groups {
                columns.push((g.clone(), row.clone(), pair_means(&data.evals[e])));
            }
        }
    }
    let mut victims: Vec<String> = Vec::new();
    for (g, row, _) in &columns {
        for i in plan.runs_of(g) {
            if let Some(v) = plan.runs[i].point.get(&format!("load.{row}")) {
                if !victims.contains(v) {
                    victims.push(v.clone());
                }
            }
        }
    }
    let label = |g: &str| {
        plan.file.runs.iter().find(|x| x.name == g).map_or(g.to_string(), |x| x.label().to_string())
    };
    let _ = write!(md, "## {title}\n\n| victim | training | paper |");
    for (g, _, _) in &columns {
        let _ = write!(md, " {} | paper |", label(g));
    }
    let _ = write!(md, "\n|---|---|---|");
    for _ in &columns {
        md.push_str("---|---|");
    }
    md.push('\n');
    for v in &victims {
        let train = training.get(v).map_or("–".into(), |s| {
            let xs: Vec<f64> =
                plan.runs_of(v).iter().map(|&i| final_value(&data.curves[i], s)).collect();
            bootstrap_ci(&xs).render()
        });
        let _ = write!(
            md,
            "| {} | {train} | {} |",
            label(v),
            paper_cell(paper, &format!("{v}/training"))
        );
        for (g, row, means) in &columns {
            let key = format!("load.{row}");
            let xs: Vec<f64> = plan
                .runs_of(g)
                .into_iter()
                .filter(|&i| plan.runs[i].point.get(&key) == Some(v))
                .filter_map(|i| {
                    let id = &plan.runs[i].id;
                    means.iter().find(|(k, _)| &k.0 == id && k.1 == *row).map(|(_, m)| *m)
                })
                .collect();
            let _ = write!(
                md,
                " {} | {} |",
                bootstrap_ci(&xs).render(),
                paper_cell(paper, &format!("{v}/{g}"))
            );
        }
        md.push('\n');
    }
}

/// Per group of a `Population` evaluation, over its runs: self-play, cross-play of a run's
/// agents with each other, and with other runs' agents of the same group, of `metric`.
fn population(data: &Data, e: &str, metric: &str) -> Vec<(String, [MeanCi; 3])> {
    let plan = data.plan;
    let means = pair_means_of(&data.evals[e], metric);
    let Some(Evaluation::Population { groups, .. }) =
        plan.file.evaluations.iter().find(|x| x.name() == e)
    else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for g in groups {
        let ids: Vec<&String> = plan.runs_of(g).into_iter().map(|i| &plan.runs[i].id).collect();
        let mut per = [Vec::new(), Vec::new(), Vec::new()];
        for id in &ids {
            let mut acc = [(0.0, 0usize); 3];
            for ((rr, ra, cr, ca), m) in &means {
                let kind = if rr == *id && cr == *id {
                    if ra == ca {
                        0
                    } else {
                        1
                    }
                } else if (rr == *id && ids.contains(&cr)) || (cr == *id && ids.contains(&rr)) {
                    2
                } else {
                    continue;
                };
                acc[kind].0 += m;
                acc[kind].1 += 1;
            }
            for k in 0..3 {
                if acc[k].1 > 0 {
                    per[k].push(acc[k].0 / acc[k].1 as f64);
                }
            }
        }
        out.push((
            g.clone(),
            [bootstrap_ci(&per[0]), bootstrap_ci(&per[1]), bootstrap_ci(&per[2])],
        ));
    }
    out
}

fn policies_table(
    data: &Data,
    title: &str,
    groups: &[String],
    paper: &BTreeMap<String, String>,
    md: &mut String,
) -> Result<(), StudyError> {
    let plan = data.plan;
    let _ = writeln!(md, "## {title}\n\n| group | agent | seat | most likely action | P over seeds | paper's claim |\n|---|---|---|---|---|---|");
    for g in groups {
        let mut probs: BTreeMap<(String, usize), Vec<Vec<f64>>> = BTreeMap::new();
        for i in plan.runs_of(g) {
            let path = plan.runs[i].dir.join("summary.json");
            let text = std::fs::read_to_string(&path).map_err(|e| StudyError::io(&path, e))?;
            let v: serde_json::Value =
                serde_json::from_str(&text).map_err(|e| StudyError::io(&path, e))?;
            for (agent, seats) in v["policies"].as_object().into_iter().flatten() {
                for seat in 0..2 {
                    let p: Vec<f64> = seats[seat]
                        .as_array()
                        .into_iter()
                        .flatten()
                        .filter_map(|x| x.as_f64())
                        .collect();
                    probs.entry((agent.clone(), seat)).or_default().push(p);
                }
            }
        }
        for ((agent, seat), ps) in probs {
            let width = ps.iter().map(Vec::len).max().unwrap_or(0);
            let mean: Vec<f64> = (0..width)
                .map(|a| {
                    ps.iter().map(|p| p.get(a).copied().unwrap_or(0.0)).sum::<f64>()
                        / ps.len() as f64
                })
                .collect();
            let best = (0..width).max_by(|&a, &b| mean[a].total_cmp(&mean[b])).unwrap_or(0);
            let xs: Vec<f64> =
                ps.iter().map(|p| p.get(best).copied().unwrap_or(f64::NAN)).collect();
            let _ = writeln!(
                md,
                "| {g} | {agent} | {seat} | {best} | {} | {} |",
                bootstrap_ci(&xs).render(),
                paper_cell(paper, g)
            );
        }
    }
    Ok(())
}

/// A file-name-safe form of an agent name (`b[0]` → `b_0_`).
fn file_safe(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' }).collect()
}

/// One GIF per pair of evaluation `e` at the study's first seed under `figures/NAME/`, linked
/// from the report with the episode's returns.
fn episodes(data: &Data, name: &str, e: &str, md: &mut String) -> Result<(), StudyError> {
    let plan = data.plan;
    let run_of = |id: &str| plan.runs.iter().find(|r| r.id == id);
    let population = matches!(
        plan.file.evaluations.iter().find(|x| x.name() == e),
        Some(Evaluation::Population { .. })
    );
    let mut pairs: Vec<(&Cell, u64)> = Vec::new();
    for c in data.evals[e].iter().filter(|c| c.metric == METRIC_ROW) {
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
    let Some(first) = pairs.iter().map(|(_, s)| *s).min() else { return Ok(()) };
    pairs.retain(|(_, s)| *s == first);
    let dir = plan.out.join("figures").join(name);
    std::fs::create_dir_all(&dir).map_err(|err| StudyError::io(&dir, err))?;
    let _ = writeln!(
        md,
        "### Episodes: `{e}` (seed {first}, one sampled episode per pair, evaluation seed {})\n",
        eval::DEFAULT_EVAL_SEED
    );
    for (c, _) in pairs.iter().take(super::file::MAX_EPISODE_GIFS) {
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
        let episode = crate::view::episode_gif(
            [sources[0].as_str(), sources[1].as_str()],
            eval::DEFAULT_EVAL_SEED,
            crate::view::Mode::Sample,
            &path,
        )
        .map_err(|err| StudyError::io(&path, err))?;
        let [a, b] = episode.steps.returns;
        let _ = writeln!(
            md,
            "- `{}/{}` (seat 0) with `{}/{}` (seat 1): returns {a:.2} / {b:.2}, {} steps: [GIF](figures/{name}/{file})",
            r.id,
            c.row_agent,
            k.id,
            c.col_agent,
            episode.steps.steps.len()
        );
    }
    md.push('\n');
    Ok(())
}

/// Draw figure `f` as SVG and PNG under `figures/`; returns its file stem.
fn figure(data: &Data, f: &Figure) -> Result<String, StudyError> {
    let plan = data.plan;
    let dir = plan.out.join("figures");
    std::fs::create_dir_all(&dir).map_err(|e| StudyError::io(&dir, e))?;
    let name = match f {
        Figure::Curves { name, .. }
        | Figure::Heatmap { name, .. }
        | Figure::Bars { name, .. }
        | Figure::Episodes { name, .. } => name.clone(),
    };
    for ext in ["svg", "png"] {
        let path = dir.join(format!("{name}.{ext}"));
        let drawn = match f {
            Figure::Curves { rows, .. } => super::figures::curves(&path, plan, &data.curves, rows),
            Figure::Heatmap { eval: e, .. } => {
                super::figures::heatmap(&path, plan, e, &data.evals[e])
            }
            Figure::Bars { eval: e, .. } => {
                super::figures::bars(&path, e, &population(data, e, METRIC_ROW))
            }
            Figure::Episodes { .. } => Ok(()),
        };
        drawn.map_err(|err| StudyError::io(&path, err))?;
    }
    Ok(name)
}
