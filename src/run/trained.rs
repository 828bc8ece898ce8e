//! A run dir's trained policies, read back for playing: which agent a `RUN[:AGENT]` argument
//! names ([`AgentSource`]), which agent to take when none is named ([`pick_agent`]), the
//! policies a run's checkpoint holds ([`RunPolicies`]), and one agent's policy with its
//! action probabilities for a batch of observation rows ([`TrainedPolicy`]). Evaluation,
//! viewing, Python and `--load` read policies through here; the files themselves stay
//! [`Dir`]'s.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use ndarray::{Array2, ArrayView2};

use super::{Dir, RunError};
use crate::nn::{MlpSpec, Params, Workspace};
use crate::rl::{Features, PolicyShape};
use crate::train::trainer::action_probs;

/// An agent of a run dir as arguments name it: `RUN` or `RUN:AGENT`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AgentSource {
    /// The run dir.
    pub run: PathBuf,
    /// The agent, when named.
    pub agent: Option<String>,
}

impl FromStr for AgentSource {
    type Err = AgentError;

    /// Split `RUN[:AGENT]` at its last `:`, unless the whole text is an existing path (a run
    /// dir whose name holds a `:`).
    fn from_str(text: &str) -> Result<Self, AgentError> {
        let malformed = |why| AgentError::Malformed { input: text.to_string(), why };
        if text.is_empty() {
            return Err(malformed("it is empty"));
        }
        match text.rsplit_once(':') {
            Some(_) if Path::new(text).exists() => Ok(AgentSource::run(text)),
            Some(("", _)) => Err(malformed("it names no run dir before the `:`")),
            Some((_, "")) => Err(malformed("it names no agent after the `:`")),
            Some((run, agent)) => {
                Ok(AgentSource { run: PathBuf::from(run), agent: Some(agent.to_string()) })
            }
            None => Ok(AgentSource::run(text)),
        }
    }
}

impl AgentSource {
    /// Run dir `run`, no agent named.
    pub fn run(run: impl Into<PathBuf>) -> Self {
        AgentSource { run: run.into(), agent: None }
    }

    /// Agent `agent` of run dir `run`.
    pub fn agent(run: impl Into<PathBuf>, agent: impl Into<String>) -> Self {
        AgentSource { run: run.into(), agent: Some(agent.into()) }
    }
}

impl std::fmt::Display for AgentSource {
    /// `RUN` or `RUN:AGENT`, as arguments name it (what [`AgentSource::from_str`] reads).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.agent {
            Some(agent) => write!(f, "{}:{agent}", self.run.display()),
            None => write!(f, "{}", self.run.display()),
        }
    }
}

/// A fixed agent of a run and the trained agent it is loaded from, as `--load` names it:
/// `AGENT=RUN[:AGENT]`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FixedLoad {
    /// The fixed agent of the run's spec.
    pub agent: String,
    /// Where its parameters come from.
    pub source: AgentSource,
}

impl FixedLoad {
    /// Fixed agent `agent` loaded from `source`.
    pub fn new(agent: impl Into<String>, source: AgentSource) -> Self {
        FixedLoad { agent: agent.into(), source }
    }
}

impl FromStr for FixedLoad {
    type Err = AgentError;

    /// Split `AGENT=RUN[:AGENT]` at its first `=` (both sides trimmed and non-empty), the
    /// source as [`AgentSource::from_str`] reads it.
    fn from_str(text: &str) -> Result<Self, AgentError> {
        match text.split_once('=') {
            Some((agent, source)) if !agent.trim().is_empty() && !source.trim().is_empty() => {
                Ok(FixedLoad::new(agent.trim(), source.trim().parse()?))
            }
            _ => Err(AgentError::MalformedLoad { input: text.to_string() }),
        }
    }
}

impl std::fmt::Display for FixedLoad {
    /// `AGENT=RUN[:AGENT]`, as `--load` takes it (what [`FixedLoad::from_str`] reads).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}={}", self.agent, self.source)
    }
}

/// Why an agent of a run dir could not be named or found.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AgentError {
    /// The argument is not `RUN[:AGENT]`.
    #[error("`{input}` is not RUN[:AGENT]: {why}")]
    Malformed {
        /// The argument as given.
        input: String,
        /// What is wrong with it.
        why: &'static str,
    },
    /// The argument is not `NAME=RUN[:AGENT]`.
    #[error("`{input}` is not of the form NAME=RUN_DIR (or NAME=RUN_DIR:AGENT)")]
    MalformedLoad {
        /// The argument as given.
        input: String,
    },
    /// The run dir has no agent of that name.
    #[error(
        "{} has no agent `{name}`{} (agents: {})",
        dir.display(),
        crate::diag::did_you_mean(name, agents.iter().map(String::as_str))
            .map_or(String::new(), |n| format!("; did you mean `{n}`?")),
        agents.join(", ")
    )]
    Unknown {
        /// The run dir.
        dir: PathBuf,
        /// The name asked for.
        name: String,
        /// The agents it has.
        agents: Vec<String>,
    },
    /// No agent is named and the run dir keeps more than one (or none).
    #[error("{} has agents {}: pick one with {}:AGENT", dir.display(), agents.join(", "), dir.display())]
    Ambiguous {
        /// The run dir.
        dir: PathBuf,
        /// Its kept agents.
        agents: Vec<String>,
    },
    /// Observation rows or legal masks of another shape than the policy was trained on.
    #[error(
        "{label} takes observations of {obs_dim} values and legal masks of {actions} actions; \
         got {obs:?} and {legal:?}"
    )]
    Shape {
        /// The policy, `run/agent`.
        label: String,
        /// The observation length it was trained on.
        obs_dim: usize,
        /// The action count it was trained on.
        actions: usize,
        /// The shape of the observation rows given.
        obs: (usize, usize),
        /// The shape of the legal masks given.
        legal: (usize, usize),
    },
}

/// The agent to take from run dir `dir`: `wanted` when it is one of `named`, else, when none
/// is wanted, the only one of `kept`.
///
/// # Errors
/// `wanted` is not among `named`, or nothing is wanted and `kept` has not exactly one agent;
/// each error lists the agents there are.
pub fn pick_agent(
    dir: &Path,
    wanted: Option<&str>,
    named: &[&str],
    kept: &[&str],
) -> Result<String, AgentError> {
    let owned = |names: &[&str]| names.iter().map(|n| n.to_string()).collect();
    match wanted {
        Some(n) if named.contains(&n) => Ok(n.to_string()),
        Some(n) => Err(AgentError::Unknown {
            dir: dir.to_path_buf(),
            name: n.to_string(),
            agents: owned(named),
        }),
        None => match kept {
            [one] => Ok(one.to_string()),
            _ => Err(AgentError::Ambiguous { dir: dir.to_path_buf(), agents: owned(kept) }),
        },
    }
}

/// One agent's trained policy parameters.
#[derive(Clone, Debug)]
pub struct TrainedAgent {
    /// Its name in the run's schedule.
    pub name: String,
    /// Whether the run keeps it (a base or fixed agent, not a manipulator).
    pub kept: bool,
    /// Its policy parameters.
    pub params: Params<f32>,
}

/// The policies of every agent a run dir's checkpoint holds, with the network and feature
/// layout they share.
#[derive(Clone, Debug)]
pub struct RunPolicies {
    /// The run dir.
    pub dir: PathBuf,
    /// The env it was trained on.
    pub env: String,
    /// Network shapes.
    pub shape: PolicyShape,
    /// The policy network (`shape.policy()`).
    pub spec: MlpSpec,
    /// Feature layout.
    pub features: Features,
    /// Every agent, in schedule order.
    pub agents: Vec<TrainedAgent>,
    /// The content hash of the checkpoint the agents were read from.
    pub checkpoint_sha256: String,
}

impl RunPolicies {
    /// Read the policies of run dir `dir` from its checkpoint (hash-checked).
    ///
    /// # Errors
    /// A missing or malformed checkpoint, naming the file.
    pub fn load(dir: &Dir) -> Result<Self, RunError> {
        let ck = dir.checkpoint()?;
        let (shape, features) = ck.policy();
        let spec = shape.policy();
        let agents = ck
            .manifest
            .agents
            .iter()
            .map(|a| {
                let params = ck.agent_params(&a.name, &spec)?;
                Ok(TrainedAgent { name: a.name.clone(), kept: a.role.is_kept(), params })
            })
            .collect::<Result<_, RunError>>()?;
        Ok(RunPolicies {
            dir: dir.root().to_path_buf(),
            env: ck.manifest.env.clone(),
            shape,
            spec,
            features,
            agents,
            checkpoint_sha256: ck.sha256.clone(),
        })
    }

    /// The names of the kept agents, in schedule order.
    pub fn kept(&self) -> Vec<&str> {
        self.agents.iter().filter(|a| a.kept).map(|a| a.name.as_str()).collect()
    }

    /// Agent `wanted` (any agent, manipulators included), or the only kept one.
    ///
    /// # Errors
    /// As [`pick_agent`].
    pub fn pick(&self, wanted: Option<&str>) -> Result<&TrainedAgent, AgentError> {
        let named: Vec<&str> = self.agents.iter().map(|a| a.name.as_str()).collect();
        let name = pick_agent(&self.dir, wanted, &named, &self.kept())?;
        Ok(self.agents.iter().find(|a| a.name == name).expect("picked among the agents"))
    }
}

impl RunPolicies {
    /// Agent `name` (any agent, manipulators included) as a [`TrainedPolicy`].
    ///
    /// # Errors
    /// As [`pick_agent`].
    pub fn policy(&self, wanted: Option<&str>) -> Result<TrainedPolicy, AgentError> {
        let agent = self.pick(wanted)?;
        let run = self.dir.file_name().map(|n| n.to_string_lossy().into_owned());
        let label = match run.filter(|n| !n.is_empty()) {
            Some(run) => format!("{run}/{}", agent.name),
            None => agent.name.clone(),
        };
        Ok(TrainedPolicy {
            label,
            name: agent.name.clone(),
            env: self.env.clone(),
            shape: self.shape.clone(),
            spec: self.spec.clone(),
            features: self.features,
            params: agent.params.clone(),
        })
    }
}

/// One agent's trained policy: the one way eval, view, Python and the examples load a policy
/// and compute its action probabilities.
#[derive(Clone, Debug)]
pub struct TrainedPolicy {
    /// `run/agent` (the agent alone for a run dir without a name).
    pub label: String,
    /// The agent's name in its run.
    pub name: String,
    /// The env it was trained on.
    pub env: String,
    /// Network shapes.
    pub shape: PolicyShape,
    /// The policy network (`shape.policy()`).
    pub spec: MlpSpec,
    /// Feature layout.
    pub features: Features,
    /// Its parameters.
    pub params: Params<f32>,
}

impl TrainedPolicy {
    /// Read agent `source` (named, any agent, manipulators included; or the run's only
    /// kept agent) from its run dir's checkpoint.
    ///
    /// # Errors
    /// An unreadable checkpoint, or no such agent (the error lists the agents there are).
    pub fn load(source: &AgentSource) -> Result<Self, RunError> {
        let run = RunPolicies::load(&Dir::new(&source.run))?;
        Ok(run.policy(source.agent.as_deref())?)
    }

    /// The action probabilities of `n` rows (0 on illegal actions): `obs` is `[n, obs_dim]`,
    /// `legal` `[n, actions]` (a row with no legal action gets NaN).
    ///
    /// # Errors
    /// When the shapes are not the policy's.
    pub fn probs(
        &self,
        obs: ArrayView2<'_, f32>,
        legal: ArrayView2<'_, bool>,
    ) -> Result<Array2<f32>, AgentError> {
        let (n, f) = (obs.nrows(), &self.features);
        if obs.ncols() != f.obs_dim || legal.dim() != (n, f.actions) {
            return Err(AgentError::Shape {
                label: self.label.clone(),
                obs_dim: f.obs_dim,
                actions: f.actions,
                obs: obs.dim(),
                legal: legal.dim(),
            });
        }
        let mut workspace = Workspace::new();
        Ok(action_probs(&self.spec, &self.params, *f, obs, legal, &mut workspace))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<AgentSource, AgentError> {
        text.parse()
    }

    #[test]
    fn sources_split_at_the_last_colon_unless_the_path_exists() {
        let named = AgentSource { run: "runs/x".into(), agent: Some("adv".into()) };
        assert_eq!(parse("runs/x:adv"), Ok(named));
        assert_eq!(parse("runs/x"), Ok(AgentSource::run("runs/x")));
        assert_eq!(parse("a:b:c").map(|s| s.agent), Ok(Some("c".into())));
        let dir = std::env::temp_dir().join(format!("rpgc-source-{}:x", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let whole = parse(dir.to_str().unwrap());
        std::fs::remove_dir(&dir).unwrap();
        assert_eq!(whole, Ok(AgentSource::run(dir)));
    }

    #[test]
    fn malformed_sources_name_the_argument() {
        for bad in ["", "runs/x:", ":adv"] {
            let e = parse(bad).unwrap_err();
            assert!(matches!(e, AgentError::Malformed { .. }), "{bad}: {e}");
            assert!(e.to_string().contains(&format!("`{bad}`")), "{e}");
        }
    }

    #[test]
    fn the_only_kept_agent_is_picked_and_otherwise_the_agents_are_listed() {
        let dir = Path::new("runs/x");
        let (all, kept) = (["base", "adv", "man"], ["base", "adv"]);
        assert_eq!(pick_agent(dir, Some("man"), &all, &kept), Ok("man".into()));
        assert_eq!(pick_agent(dir, None, &all, &["base"]), Ok("base".into()));
        let e = pick_agent(dir, None, &all, &kept).unwrap_err();
        assert_eq!(e.to_string(), "runs/x has agents base, adv: pick one with runs/x:AGENT");
        let e = pick_agent(dir, Some("nope"), &kept, &kept).unwrap_err();
        assert_eq!(e.to_string(), "runs/x has no agent `nope` (agents: base, adv)");
    }
}
