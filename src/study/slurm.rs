//! SLURM: a study at one budget as sbatch job arrays (one array task per run, one array per
//! wave, or several one after another where a wave is longer than the cluster's
//! `MaxArraySize`, each wave after the previous one with `afterok`, then the report), and [`run_one`],
//! what each array task runs. The runs themselves are the same `rpgc train` processes and run
//! dirs as `rpgc study run`'s, so a study started on a cluster can be finished on a laptop.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use super::identity::{state, RunState};
use super::plan::Plan;
use super::runner;
use super::{write_output, StudyError};

/// The job-array script, submitted once per wave.
pub const TASK_SCRIPT: &str = "task.sbatch";
/// The report's job script.
pub const REPORT_SCRIPT: &str = "report.sbatch";
/// The script that submits the waves and the report.
pub const SUBMIT_SCRIPT: &str = "submit.sh";
/// Array index → run id, command and wave.
pub const MANIFEST: &str = "manifest.json";

/// What the SLURM files could not be written or a run could not be run for.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum SlurmError {
    /// The plan or an output file.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Study(#[from] StudyError),
    /// A value that would break the scripts' lines.
    #[error("{what} `{value}`: {reason}")]
    #[diagnostic(code(rpgc::study::slurm::value))]
    Value {
        /// Which value (a path, `--partition`, ...).
        what: String,
        /// The value.
        value: String,
        /// Why it cannot go into a script.
        reason: String,
    },
    /// `run-one` of a run id the plan does not have.
    #[error("study {study} at budget {budget} has no run `{id}`; its runs: {known}")]
    #[diagnostic(code(rpgc::study::slurm::run))]
    UnknownRun {
        /// The study.
        study: String,
        /// The budget.
        budget: String,
        /// The id asked for.
        id: String,
        /// The first few ids it has.
        known: String,
    },
    /// `run-one` of a run whose fixed agents' runs have not finished.
    #[error("run {id} loads from run {source_run}, which is not done: run that one first")]
    #[diagnostic(code(rpgc::study::slurm::order))]
    NotReady {
        /// The run asked for.
        id: String,
        /// The run it loads from.
        source_run: String,
    },
    /// `submit.sh` failed (an `sbatch` call failed, or bash could not run it).
    #[error("{script} failed ({status}): {stderr}{submitted}")]
    #[diagnostic(code(rpgc::study::slurm::submit))]
    Submit {
        /// The script.
        script: String,
        /// Its exit status.
        status: String,
        /// What it printed on stderr, on one line: the failing `sbatch` call and its error.
        stderr: String,
        /// `; submitted before it: …` naming the jobs already queued, or nothing.
        submitted: String,
    },
}

/// How the jobs are asked of SLURM.
#[derive(Clone, Debug)]
pub struct SlurmOptions {
    /// CPUs of each array task (`--cpus-per-task`); the run's thread pool gets exactly these.
    pub cpus_per_task: usize,
    /// `--partition`.
    pub partition: Option<String>,
    /// `--time` of each task (SLURM's formats, e.g. `2:00:00`).
    pub time: Option<String>,
    /// `--mem` of each task (e.g. `4G`).
    pub mem: Option<String>,
    /// At most this many tasks of a wave at once (the array's `%N`).
    pub max_running: Option<usize>,
    /// The cluster's `MaxArraySize`: array indices stay below it, so a wave of more runs is
    /// split into several arrays ([`DEFAULT_MAX_ARRAY_SIZE`], or [`cluster_max_array_size`]).
    pub max_array_size: usize,
    /// More `#SBATCH` options as written after `#SBATCH ` (e.g. `--qos=long`).
    pub sbatch: Vec<String>,
    /// The rpgc executable the nodes run (an absolute path on the cluster's shared disk).
    pub rpgc: PathBuf,
    /// The folder jobs start in; the plan's relative paths are taken from it.
    pub workdir: PathBuf,
}

/// SLURM's default `MaxArraySize`.
pub const DEFAULT_MAX_ARRAY_SIZE: usize = 1001;

/// The cluster's `MaxArraySize`, from `scontrol show config`; `None` when `scontrol` is not
/// there or does not say.
pub fn cluster_max_array_size() -> Option<usize> {
    let out = Command::new("scontrol")
        .args(["show", "config"])
        .stdin(Stdio::null())
        .stderr(Stdio::null())
        .output()
        .ok()?;
    parse_max_array_size(&String::from_utf8_lossy(&out.stdout))
}

/// `MaxArraySize = N` of `scontrol show config`'s output (N ≥ 1).
pub fn parse_max_array_size(config: &str) -> Option<usize> {
    config
        .lines()
        .find_map(|line| {
            let (key, value) = line.split_once('=')?;
            (key.trim() == "MaxArraySize").then(|| value.trim().parse().ok()).flatten()
        })
        .filter(|&n| n >= 1)
}

/// A word for bash, single-quoted (a `'` inside written `'\''`): nothing in it expands.
pub fn shell_quote(word: &str) -> String {
    format!("'{}'", word.replace('\'', "'\\''"))
}

/// Words for bash, each quoted, joined by spaces.
fn shell_words<S: AsRef<str>>(words: &[S]) -> String {
    words.iter().map(|w| shell_quote(w.as_ref())).collect::<Vec<_>>().join(" ")
}

/// The files [`write`] wrote.
#[derive(Clone, Debug)]
pub struct SlurmFiles {
    /// Their folder.
    pub dir: PathBuf,
    /// `submit.sh`: run it (with bash) to submit the study.
    pub submit: PathBuf,
}

/// The default folder of the SLURM files: `slurm/` in the study's output folder.
pub fn default_dir(plan: &Plan) -> PathBuf {
    plan.out.join("slurm")
}

/// A plan's SLURM scripts and manifest, with every path absolute (the jobs may start
/// anywhere the cluster puts them).
pub struct Scripts<'a> {
    plan: &'a Plan,
    opts: &'a SlurmOptions,
    dir: PathBuf,
}

impl<'a> Scripts<'a> {
    /// The scripts of `plan` with `opts`, to be written into `dir`.
    ///
    /// # Errors
    /// A path or option with characters the scripts' lines cannot carry (whitespace, quotes,
    /// `$`, a backslash or a control character).
    pub fn new(plan: &'a Plan, opts: &'a SlurmOptions, dir: &Path) -> Result<Self, SlurmError> {
        let s = Scripts { plan, opts, dir: absolute(&opts.workdir, dir) };
        for (what, p) in [
            ("study file", s.abs(&plan.path)),
            ("output folder", s.abs(&plan.out)),
            ("slurm folder", s.dir.clone()),
            ("rpgc executable", opts.rpgc.clone()),
            ("work folder", opts.workdir.clone()),
        ] {
            plain(what, &p.display().to_string())?;
        }
        plain("budget", &plan.budget_name)?;
        plain("study name", &plan.name)?;
        for (what, v) in
            [("--partition", &opts.partition), ("--time", &opts.time), ("--mem", &opts.mem)]
        {
            if let Some(v) = v {
                plain(what, v)?;
            }
        }
        for o in &opts.sbatch {
            plain("--sbatch", o)?;
        }
        Ok(s)
    }

    fn abs(&self, p: &Path) -> PathBuf {
        absolute(&self.opts.workdir, p)
    }

    /// `FILE --budget B --out OUT`, the study's arguments every command shares.
    fn study_args(&self) -> Vec<String> {
        vec![
            self.abs(&self.plan.path).display().to_string(),
            "--budget".into(),
            self.plan.budget_name.clone(),
            "--out".into(),
            self.abs(&self.plan.out).display().to_string(),
        ]
    }

    /// The command an array task runs for run `id`.
    pub fn run_one_command(&self, id: &str) -> Vec<String> {
        let mut c = vec![self.opts.rpgc.display().to_string(), "study".into(), "run-one".into()];
        c.extend(self.study_args());
        c.extend(["--run".into(), id.into()]);
        c
    }

    /// The command of the report job.
    pub fn report_command(&self) -> Vec<String> {
        let mut c = vec![self.opts.rpgc.display().to_string(), "study".into(), "report".into()];
        c.extend(self.study_args());
        c
    }

    /// `#SBATCH` lines both job scripts share; `output` is the log's file pattern.
    fn directives(&self, output: &str) -> String {
        let mut d = vec![
            format!("--cpus-per-task={}", self.opts.cpus_per_task),
            format!("--chdir={}", self.opts.workdir.display()),
            format!("--output={}", self.dir.join("logs").join(output).display()),
        ];
        for (flag, v) in [
            ("partition", &self.opts.partition),
            ("time", &self.opts.time),
            ("mem", &self.opts.mem),
        ] {
            if let Some(v) = v {
                d.push(format!("--{flag}={v}"));
            }
        }
        d.extend(self.opts.sbatch.iter().cloned());
        d.iter().map(|l| format!("#SBATCH {l}\n")).collect()
    }

    /// Header comment naming the study.
    fn banner(&self, role: &str) -> String {
        format!(
            "#!/bin/bash\n# Generated by `rpgc study slurm`: {role} of study {} at budget {}.\n",
            self.plan.name, self.plan.budget_name
        )
    }

    /// The job-array script: task `SLURM_ARRAY_TASK_ID` of wave `RPGC_WAVE` runs one run.
    pub fn task_script(&self) -> String {
        let mut s = self.banner("one array task per run");
        s.push_str("# submit.sh submits it once per wave, with RPGC_WAVE set.\n");
        s.push_str(&self.directives("%x-%A_%a.out"));
        s.push_str("set -euo pipefail\ncase \"${RPGC_WAVE:?set by submit.sh}\" in\n");
        for (w, wave) in self.plan.waves.iter().enumerate() {
            let ids: Vec<&str> = wave.iter().map(|&i| self.plan.runs[i].id.as_str()).collect();
            s.push_str(&format!("    {w}) runs=({}) ;;\n", shell_words(&ids)));
        }
        s.push_str("    *) echo \"no wave $RPGC_WAVE in this study\" >&2; exit 2 ;;\nesac\n");
        s.push_str("# A wave longer than the cluster's MaxArraySize is several arrays, each from its offset.\n");
        s.push_str("run=${runs[$((SLURM_ARRAY_TASK_ID + ${RPGC_OFFSET:-0}))]}\n");
        s.push_str("# The run's thread pool uses exactly the CPUs SLURM gave the task.\n");
        s.push_str(&format!(
            "export RAYON_NUM_THREADS=${{SLURM_CPUS_PER_TASK:-{}}}\n",
            self.opts.cpus_per_task
        ));
        let mut cmd = self.run_one_command("RUN");
        cmd.pop();
        s.push_str(&format!("exec {} \"$run\"\n", shell_words(&cmd)));
        s
    }

    /// The report's job script.
    pub fn report_script(&self) -> String {
        let mut s = self.banner("the report");
        s.push_str(&self.directives("%x-%j.out"));
        s.push_str("set -euo pipefail\n");
        s.push_str(&format!(
            "export RAYON_NUM_THREADS=${{SLURM_CPUS_PER_TASK:-{}}}\n",
            self.opts.cpus_per_task
        ));
        s.push_str(&format!("exec {}\n", shell_words(&self.report_command())));
        s
    }

    /// The script that submits each wave as an array after the previous wave, then the
    /// report; it prints `jobs: ID...` last.
    pub fn submit_script(&self) -> String {
        let mut s = self.banner("submits the waves and the report");
        s.push_str(
            "# Wave w is one job array (a task per run) that starts when every task of wave w-1\n\
             # succeeded (afterok); a failed run cancels what depends on it (kill-on-invalid-dep).\n\
             # A wave longer than MaxArraySize is several arrays; with --max-running N each is %N\n\
             # and each starts after the one before it ended (afterany), so at most N tasks of a\n\
             # wave run at once. Runs already done finish at once, so submitting again resumes\n\
             # the study.\n",
        );
        s.push_str(&format!(
            "set -euo pipefail\ncd {}\n",
            shell_quote(&self.dir.display().to_string())
        ));
        s.push_str(&format!(
            "mkdir -p {}\n",
            shell_quote(&self.dir.join("logs").display().to_string())
        ));
        s.push_str(JOB_FUNCTION);
        let name = format!("rpgc-{}-{}", self.plan.name, self.plan.budget_name);
        let mut after: Option<String> = None;
        let mut vars = Vec::new();
        for (w, wave) in self.plan.waves.iter().enumerate() {
            let throttle = self.opts.max_running.map(|m| format!("%{m}")).unwrap_or_default();
            let chunks = self.chunks(wave.len());
            let mut jobs: Vec<String> = Vec::new();
            for (c, &(offset, len)) in chunks.iter().enumerate() {
                let var = if chunks.len() == 1 { format!("w{w}") } else { format!("w{w}_{c}") };
                let job_name = shell_quote(&format!("{name}-w{w}"));
                // `%N` throttles one array only: under --max-running the arrays of a wave run
                // one after another (afterany: a failed run does not hold back the rest), so
                // at most N tasks of the wave run at once.
                let previous = jobs.last().filter(|_| self.opts.max_running.is_some());
                let dep = dependency(after.as_deref(), previous.map(String::as_str));
                s.push_str(&format!(
                    "{var}=$(job --job-name={job_name} --array=0-{}{throttle}{dep} --export=ALL,RPGC_WAVE={w},RPGC_OFFSET={offset} {TASK_SCRIPT})\n",
                    len - 1
                ));
                jobs.push(format!("${var}"));
            }
            s.push_str(&format!(
                "echo \"wave {w}: job {}, {} runs\"\n",
                jobs.join(" "),
                wave.len()
            ));
            after = Some(jobs.join(":"));
            vars.extend(jobs);
        }
        let dep = dependency(after.as_deref(), None);
        let job_name = shell_quote(&format!("{name}-report"));
        s.push_str(&format!("report=$(job --job-name={job_name}{dep} {REPORT_SCRIPT})\n"));
        s.push_str("echo \"report: job $report\"\n");
        vars.push("$report".into());
        s.push_str(&format!("echo \"jobs: {}\"\n", vars.join(" ")));
        s
    }

    /// A wave of `n` runs as arrays of at most `max_array_size` tasks: `(offset, length)`.
    fn chunks(&self, n: usize) -> Vec<(usize, usize)> {
        let size = self.opts.max_array_size.max(1);
        (0..n).step_by(size).map(|o| (o, size.min(n - o))).collect()
    }

    /// The manifest: per wave, array index → run id, its dir and its command; the report.
    pub fn manifest(&self) -> serde_json::Value {
        let waves: Vec<serde_json::Value> = (self.plan.waves.iter().enumerate())
            .map(|(w, wave)| {
                let tasks: Vec<serde_json::Value> = (wave.iter().enumerate())
                    .map(|(index, &i)| {
                        let run = &self.plan.runs[i];
                        let loads: Vec<&str> =
                            run.loads.iter().map(|l| self.plan.runs[l.run].id.as_str()).collect();
                        serde_json::json!({
                            "index": index,
                            "run": run.id,
                            "wave": w,
                            "dir": self.abs(&run.dir),
                            "loads": loads,
                            "command": self.run_one_command(&run.id),
                        })
                    })
                    .collect();
                let arrays: Vec<serde_json::Value> = (self.chunks(wave.len()).into_iter())
                    .map(|(offset, len)| serde_json::json!({ "offset": offset, "array": format!("0-{}", len - 1) }))
                    .collect();
                serde_json::json!({ "wave": w, "array": format!("0-{}", wave.len() - 1), "arrays": arrays, "tasks": tasks })
            })
            .collect();
        serde_json::json!({
            "study": self.plan.name,
            "file": self.abs(&self.plan.path),
            "budget": self.plan.budget_name,
            "out": self.abs(&self.plan.out),
            "cpus_per_task": self.opts.cpus_per_task,
            "scripts": { "submit": SUBMIT_SCRIPT, "task": TASK_SCRIPT, "report": REPORT_SCRIPT },
            "waves": waves,
            "report": { "command": self.report_command(), "path": self.abs(&self.plan.report_path()) },
        })
    }

    /// Write the scripts and the manifest (each atomically).
    ///
    /// # Errors
    /// A file that cannot be written.
    pub fn write(&self) -> Result<SlurmFiles, SlurmError> {
        let files = [
            (TASK_SCRIPT, self.task_script()),
            (REPORT_SCRIPT, self.report_script()),
            (SUBMIT_SCRIPT, self.submit_script()),
            (MANIFEST, format!("{:#}\n", self.manifest())),
        ];
        for (name, text) in &files {
            let path = self.dir.join(name);
            write_output(&path, text.as_bytes())?;
            if name.ends_with(".sh") || name.ends_with(".sbatch") {
                set_executable(&path)?;
            }
        }
        Ok(SlurmFiles { dir: self.dir.clone(), submit: self.dir.join(SUBMIT_SCRIPT) })
    }
}

/// ` --dependency=afterok:JOBS,afterany:PREVIOUS --kill-on-invalid-dep=yes` (both must hold):
/// `after`, the jobs that must have succeeded (the wave before), and `previous`, the array
/// that must have ended (the one before in this wave); nothing for a job with neither.
fn dependency(after: Option<&str>, previous: Option<&str>) -> String {
    let conditions: Vec<String> =
        [after.map(|j| format!("afterok:{j}")), previous.map(|j| format!("afterany:{j}"))]
            .into_iter()
            .flatten()
            .collect();
    if conditions.is_empty() {
        String::new()
    } else {
        format!(" --dependency={} --kill-on-invalid-dep=yes", conditions.join(","))
    }
}

/// submit.sh's `job`: submits one job and prints its id. `--parsable` prints `JOBID` or
/// `JOBID;CLUSTER` last (sbatch's warnings on stderr come first; they are passed on). A failed
/// `sbatch` (say the controller cannot be reached) stops the submission: one line naming the
/// call and what sbatch said, exit 1 (bash does not stop a `$(…)` on its own).
const JOB_FUNCTION: &str = r#"# A failed sbatch stops here: one line naming the call and what it said, exit 1.
job() {
    local out id
    if ! out=$(sbatch --parsable "$@" 2>&1); then
        echo "sbatch --parsable $* failed: ${out//$'\n'/ }" >&2
        exit 1
    fi
    id=${out##*$'\n'}
    if [[ $out == *$'\n'* ]]; then echo "${out%$'\n'*}" >&2; fi
    if [[ -z ${id%%;*} ]]; then
        echo "sbatch --parsable $* printed no job id" >&2
        exit 1
    fi
    echo "${id%%;*}"
}
"#;

fn absolute(base: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

/// A value the `#SBATCH` lines carry (sbatch reads them itself, unquoted) and the commands
/// carry quoted: no whitespace, quotes, `$`, backquote, backslash, control characters, glob
/// or brace characters (`*?[]{}`), `~` or SLURM's `%` patterns.
fn plain(what: &str, value: &str) -> Result<(), SlurmError> {
    let bad = value
        .chars()
        .find(|c| c.is_whitespace() || c.is_control() || "'\"$`\\;&|<>()*?!#[]{}~%".contains(*c));
    match bad {
        None if !value.is_empty() => Ok(()),
        None => Err(value_error(what, value, "is empty")),
        Some(c) => Err(value_error(
            what,
            value,
            &format!("has {c:?}, which the SLURM scripts cannot carry unquoted"),
        )),
    }
}

fn value_error(what: &str, value: &str, reason: &str) -> SlurmError {
    SlurmError::Value { what: what.into(), value: value.into(), reason: reason.into() }
}

#[cfg(unix)]
fn set_executable(path: &Path) -> Result<(), SlurmError> {
    use std::os::unix::fs::PermissionsExt as _;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755))
        .map_err(|e| StudyError::io(path, e).into())
}

#[cfg(not(unix))]
fn set_executable(_: &Path) -> Result<(), SlurmError> {
    Ok(())
}

/// Run `submit.sh` with bash; returns what it printed (the job ids last).
///
/// # Errors
/// `sbatch` missing or refusing a job: the script's exit status and stderr.
pub fn submit(files: &SlurmFiles) -> Result<String, SlurmError> {
    let out = Command::new("bash")
        .arg(&files.submit)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| StudyError::io(&files.submit, e))?;
    if !out.status.success() {
        // Jobs submitted before the failing call stay queued: name them, so they can be
        // cancelled or left to run.
        let stdout = String::from_utf8_lossy(&out.stdout);
        let queued: Vec<&str> = stdout.lines().filter(|l| !l.trim().is_empty()).collect();
        return Err(SlurmError::Submit {
            script: files.submit.display().to_string(),
            status: out.status.to_string(),
            stderr: one_line(&String::from_utf8_lossy(&out.stderr)),
            submitted: if queued.is_empty() {
                String::new()
            } else {
                format!("; submitted before it: {}", queued.join("; "))
            },
        });
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// `text`'s non-empty lines, trimmed and joined by `; `: an error message on one line.
fn one_line(text: &str) -> String {
    let lines: Vec<&str> = text.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    lines.join("; ")
}

/// What [`run_one`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunOne {
    /// The run was done already; nothing ran.
    AlreadyDone,
    /// The run ran (or resumed) and is now marked done.
    Finished,
}

/// Run exactly run `id` of `plan` into the study's output folder, as `rpgc study run` would
/// (resuming from its checkpoint when it has one), then mark it done atomically. Its threads
/// are `threads`.
///
/// # Errors
/// An id the plan does not have, a fixed agent whose run is not done, a run that fails (with
/// its log's path; the log's last lines go to stderr, i.e. SLURM's task log).
pub fn run_one(plan: &Plan, id: &str) -> Result<RunOne, SlurmError> {
    let Some(i) = plan.runs.iter().position(|r| r.id == id) else {
        let mut known: Vec<&str> = plan.runs.iter().take(8).map(|r| r.id.as_str()).collect();
        if plan.runs.len() > known.len() {
            known.push("...");
        }
        return Err(SlurmError::UnknownRun {
            study: plan.name.clone(),
            budget: plan.budget_name.clone(),
            id: id.into(),
            known: known.join(", "),
        });
    };
    if state(plan, i) == RunState::Done {
        return Ok(RunOne::AlreadyDone);
    }
    if let Some(l) = plan.runs[i].loads.iter().find(|l| state(plan, l.run) != RunState::Done) {
        return Err(SlurmError::NotReady {
            id: id.into(),
            source_run: plan.runs[l.run].id.clone(),
        });
    }
    let mut child = runner::launch(plan, i, threads())?;
    let log = plan.log_path(i);
    let status = child.wait().map_err(|e| StudyError::io(&log, e))?;
    if !status.success() {
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        let tail: Vec<&str> = text.lines().rev().take(20).collect();
        let mut err = std::io::stderr().lock();
        for line in tail.iter().rev() {
            let _ = writeln!(err, "{line}");
        }
        return Err(StudyError::Run {
            id: id.into(),
            status: status.to_string(),
            log: log.display().to_string(),
        }
        .into());
    }
    runner::mark_done(plan, i)?;
    Ok(RunOne::Finished)
}

/// The run's threads: `RAYON_NUM_THREADS` (the SLURM task sets it from its CPUs), else
/// every core.
fn threads() -> usize {
    std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|t| t.parse().ok())
        .filter(|&t| t > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

#[cfg(test)]
mod tests;
