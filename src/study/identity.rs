//! A study's runs and evaluations known by their content. Each planned run has an expected
//! record (what `rpgc train` would record for it, its fixed agents read from the
//! checkpoints of the runs they come from); a run dir counts for the study only when its
//! recorded identity is that one ([`crate::run::RunRecord::identity`]). A finished
//! run whose identity differs is stale: `study run` refuses it, listing what differs, unless
//! asked to retrain it, and `study report` never reports it.

use std::path::Path;

use super::plan::Plan;
use super::StudyError;
use crate::run::{plan_with_config, AgentSource, Dir, FixedLoad, PlanRequest, RunRecord};

/// Where a run stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunState {
    /// Finished (marker written).
    Done,
    /// Started, with a checkpoint to resume from.
    Partial,
    /// Not started (or started and killed before its first checkpoint).
    Fresh,
}

/// The state of run `i` of `plan`. A run marked done whose summary is missing or
/// cut short (a full disk, a hand edit) counts as partial: resuming the finished run writes
/// the summary again from its checkpoint and metrics without training, so `study run`
/// repairs it and `study report` asks for that instead of failing on the file.
pub fn state(plan: &Plan, i: usize) -> RunState {
    let run = Dir::new(&plan.runs[i].dir);
    if run.is_marked_done() && run.summary_readable() {
        RunState::Done
    } else if run.has_checkpoint() {
        RunState::Partial
    } else {
        RunState::Fresh
    }
}

/// The `rpgc train` request of run `i`: the one place that knows how a planned run becomes
/// a training run, planned in memory by the identity check and written out as the child
/// process's command line by [`super::runner::train_args`].
pub fn request(plan: &Plan, i: usize) -> PlanRequest {
    let run = &plan.runs[i];
    let loads = run
        .loads
        .iter()
        .map(|l| {
            let source =
                AgentSource { run: plan.runs[l.run].dir.clone(), agent: l.source_agent.clone() };
            FixedLoad::new(l.agent.clone(), source)
        })
        .collect();
    PlanRequest {
        spec: run.spec.clone(),
        sets: run.sets.clone(),
        env: run.env.clone(),
        config: plan.config_file(i),
        lookahead: None,
        updates: Some(run.updates),
        seed: Some(run.seed),
        out: Some(run.dir.clone()),
        loads,
        resume: false,
        force: false,
        cfgs: Vec::new(),
    }
}

/// The record run `i` gets when trained now. Its fixed agents' runs must be finished.
/// Nothing is written: the run is planned with the config its `--config` file will hold, so
/// `study status` only reads.
///
/// # Errors
/// The spec, env or config no longer plan, or a source checkpoint cannot be read.
pub fn expected(plan: &Plan, i: usize) -> Result<RunRecord, StudyError> {
    let config = plan.config_file(i).map(|_| plan.runs[i].config.clone());
    let planned = plan_with_config(&request(plan, i), config).map_err(|e| {
        let (dir, run) = (plan.runs[i].dir.display().to_string(), plan.runs[i].id.clone());
        StudyError::Unplannable { dir, run, source: Box::new(e) }
    })?;
    Ok(planned.record()?)
}

/// Why a started run is not the run the study asks for.
#[derive(Clone, Debug, PartialEq)]
pub struct Stale {
    /// Index of the run in the plan.
    pub run: usize,
    /// What differs, one line each.
    pub differences: Vec<String>,
}

/// Whether the run dir of run `i` (started: done or partial) holds the run the study asks
/// for: `None` when it does, the differences when it does not. A finished run with fewer
/// updates than the study asks for is not stale: it is resumed to the new count.
///
/// # Errors
/// The run dir's record or checkpoint cannot be read, or the run no longer plans.
pub fn check(plan: &Plan, i: usize) -> Result<Option<Stale>, StudyError> {
    let dir = &plan.runs[i].dir;
    let run_dir = Dir::new(dir);
    let recorded = match run_dir.record() {
        Ok((r, _)) => r,
        Err(e) => return Ok(Some(Stale { run: i, differences: vec![e.to_string()] })),
    };
    let mut expected = expected(plan, i)?;
    // A spec edited only in comments or layout asks for the same run (compared by parsed
    // content against the text the run dir was trained on).
    let spec_now = &plan.runs[i].spec;
    if let (Ok(then), Ok(now)) =
        (run_dir.spec_text(), crate::io::read_text(spec_now, crate::io::MAX_INPUT_BYTES))
    {
        recorded.adopt_equivalent_spec(&mut expected, &then, &now);
    }
    recorded.adopt_equivalent_game(&mut expected);
    let mut differences = recorded.differences(&expected);
    if recorded.identity() != expected.identity() && differences.is_empty() {
        differences.push(format!(
            "the record's identity ({} was edited)",
            run_dir.record_path().file_name().unwrap_or_default().to_string_lossy()
        ));
    }
    if state(plan, i) == RunState::Done {
        let done = trained_updates(dir)?;
        if done > plan.runs[i].updates {
            differences.push(format!(
                "updates: the run has {done}, the study asks for {}",
                plan.runs[i].updates
            ));
        }
    }
    Ok((!differences.is_empty()).then_some(Stale { run: i, differences }))
}

/// The update count of the checkpoint in `dir`.
pub fn trained_updates(dir: &Path) -> Result<usize, StudyError> {
    Ok(Dir::new(dir).checkpoint()?.manifest.update)
}

/// Where a run stands for the study, as [`survey`] finds it: what `study status` lists and
/// what `study report` requires (every run [`Standing::Done`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Standing {
    /// Finished, at the study's updates, and the run the study asks for.
    Done,
    /// Finished with fewer updates than the study now asks for: resumes to them.
    TrainsFurther {
        /// The updates it has.
        trained: usize,
    },
    /// Started, with a checkpoint to resume from.
    Partial,
    /// Not started (or started and killed before its first checkpoint).
    Fresh,
    /// Finished, but loads from a run that is not: checked once that one is done.
    Waiting,
    /// Its run dir holds another run than the study asks for ([`Survey::stale`] says why).
    Stale,
}

impl Standing {
    /// The word `study status` prints for a run standing so, which asks for `updates`.
    pub fn describe(self, updates: usize) -> String {
        match self {
            Standing::Done => "done".into(),
            Standing::TrainsFurther { trained } => {
                format!("trained {trained} of {updates} updates (will resume)")
            }
            Standing::Partial => "partial (will resume)".into(),
            Standing::Fresh => "not started".into(),
            Standing::Waiting => {
                "finished, waits for its sources (checked once they are done)".into()
            }
            Standing::Stale => "stale (another run than the study asks for)".into(),
        }
    }
}

/// What [`survey`] found: the stale runs, and of every run where it stands and whether it
/// was checked and found current (its sources final), so a caller need not check it again.
pub struct Survey {
    /// Every started run that is not the run the study asks for, in wave order. A run
    /// loading an agent of a stale run, or of a finished run the study trains further, is
    /// stale too (its source's checkpoint will change); a run whose sources are not finished
    /// is not checked yet (the runner checks it when they are).
    pub stale: Vec<Stale>,
    /// Every run of the plan, in plan order.
    pub runs: Vec<Surveyed>,
}

/// One run as [`survey`] found it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Surveyed {
    /// Where it stands.
    pub standing: Standing,
    /// Started, checked, and found to be the run the study asks for.
    pub current: bool,
}

impl Survey {
    /// The runs not done and not stale, in plan order: what a report waits for.
    pub fn unfinished(&self) -> Vec<usize> {
        (self.runs.iter().enumerate())
            .filter(|(_, r)| !matches!(r.standing, Standing::Done | Standing::Stale))
            .map(|(i, _)| i)
            .collect()
    }
}

/// Where every run of `plan` stands, and which are stale: the one reading of the run dirs
/// that `study status`, `study report` and `study run` share. Only reads.
///
/// # Errors
/// As [`check`].
pub fn survey(plan: &Plan) -> Result<Survey, StudyError> {
    let mut stale: Vec<Stale> = Vec::new();
    let fresh = Surveyed { standing: Standing::Fresh, current: false };
    let mut runs = vec![fresh; plan.runs.len()];
    for wave in &plan.waves {
        for &i in wave {
            let st = state(plan, i);
            if st == RunState::Fresh {
                continue;
            }
            runs[i].standing =
                if st == RunState::Done { Standing::Done } else { Standing::Partial };
            let run = &plan.runs[i];
            // A stale source, or a finished one the study asks to train further: its
            // checkpoint will change.
            let changing = run.loads.iter().find(|l| {
                matches!(runs[l.run].standing, Standing::Stale | Standing::TrainsFurther { .. })
            });
            if let Some(l) = changing {
                let stale_source = runs[l.run].standing == Standing::Stale;
                let why = if stale_source { "is stale" } else { "trains further" };
                runs[i].standing = Standing::Stale;
                stale.push(Stale {
                    run: i,
                    differences: vec![format!(
                        "fixed agent `{}`: its source run {} {why}",
                        l.agent, plan.runs[l.run].id
                    )],
                });
                continue;
            }
            if run.loads.iter().any(|l| state(plan, l.run) != RunState::Done) {
                if st == RunState::Done {
                    runs[i].standing = Standing::Waiting;
                }
                continue;
            }
            if let Some(s) = check(plan, i)? {
                runs[i].standing = Standing::Stale;
                stale.push(s);
                continue;
            }
            if st == RunState::Done {
                let trained = trained_updates(&run.dir)?;
                if trained < run.updates {
                    runs[i].standing = Standing::TrainsFurther { trained };
                    continue;
                }
            }
            runs[i].current = true;
        }
    }
    Ok(Survey { stale, runs })
}

/// The error that lists stale runs and how to retrain them.
pub fn refusal(plan: &Plan, stale: &[Stale]) -> StudyError {
    let mut lines = Vec::new();
    for s in stale {
        lines.push(format!("{} ({}):", plan.runs[s.run].id, plan.runs[s.run].dir.display()));
        lines.extend(s.differences.iter().map(|d| format!("    {d}")));
    }
    StudyError::Io {
        path: plan.out.display().to_string(),
        reason: format!(
            "{} runs there are not the runs {} asks for at budget `{}`:\n  {}\nretrain them \
             with `--retrain-stale`, or use another --out",
            stale.len(),
            plan.path.display(),
            plan.budget_name,
            lines.join("\n  ")
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The record a planned run expects is what its file says (seed, updates, config), a run
    /// dir holding exactly it is current, and one that differs in a key the identity hashes
    /// is stale, naming the key; planning it wrote nothing.
    #[test]
    fn a_run_dir_is_current_exactly_when_it_holds_the_expected_record() {
        let tmp = tempfile::tempdir().unwrap();
        let sp = Path::new(env!("CARGO_MANIFEST_DIR")).join("specs/sp.rpg");
        let study = format!(
            r#"Study(title: "t", env: "matrix:demo",
    budgets: {{"b": Budget(updates: 5, episodes: 4, config: {{"num_envs": 8, "base_lr": 0.25}})}},
    runs: [Group(name: "sp", spec: "{}", seeds: [4])])"#,
            sp.display()
        );
        let file = tmp.path().join("t.ron");
        std::fs::write(&file, study).unwrap();
        let out = tmp.path().join("out");
        let plan = crate::study::plan::plan(&file, "b", Some(&out)).unwrap();
        let mut record = expected(&plan, 0).unwrap();
        assert!(!out.exists(), "planning and the expected record write nothing");
        assert_eq!((record.seed, record.config.rollout.num_envs), (4, 8));
        assert_eq!(record.config.updates, 5);
        let dir = Dir::new(&plan.runs[0].dir);
        std::fs::create_dir_all(dir.root()).unwrap();
        record.write(&dir).unwrap();
        assert!(check(&plan, 0).unwrap().is_none(), "the expected record is current");
        record.config.optimizer.base_lr = 0.5;
        record.write(&dir).unwrap();
        let stale = check(&plan, 0).unwrap().expect("stale");
        assert!(stale.differences.iter().any(|d| d.contains("base_lr")), "{stale:?}");
    }
}
