//! A run dir's trained policies, read back for playing: which agent a `RUN[:AGENT]` argument
//! names ([`AgentSource`]), which agent to take when none is named ([`pick_agent`]), the
//! policies a run's checkpoint holds ([`RunPolicies`]) and a policy's action probabilities
//! for a batch of observation rows ([`action_probs`]). Evaluation, viewing and `--load` read
//! policies through here; the files themselves stay [`RunDir`]'s.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use ndarray::{Array2, ArrayView2};

use super::{RunDir, TrainError};
use crate::nn::{categorical, MlpSpec, Params, Workspace};
use crate::rl::{Features, PolicyShape};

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
    pub fn load(dir: &Path) -> Result<Self, TrainError> {
        let ck = RunDir::new(dir).checkpoint()?;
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
            .collect::<Result<_, TrainError>>()?;
        Ok(RunPolicies {
            dir: dir.to_path_buf(),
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

/// The action probabilities of policy `params` (network `spec`, feature layout `features`)
/// for `n` observation rows: `obs` is `[n, obs_dim]`, `legal` `[n, actions]`. Each row is the
/// softmax of the network's logits over its legal actions, 0 on illegal ones (NaN for a row
/// with no legal action). The caller checks the shapes against `features`.
pub fn action_probs(
    spec: &MlpSpec,
    params: &Params<f32>,
    features: Features,
    obs: ArrayView2<'_, f32>,
    legal: ArrayView2<'_, bool>,
    workspace: &mut Workspace<f32>,
) -> Array2<f32> {
    let mut x = Array2::zeros((obs.nrows(), features.len()));
    for ((o, l), mut out) in obs.rows().into_iter().zip(legal.rows()).zip(x.rows_mut()) {
        let (o, l) = (o.to_vec(), l.to_vec());
        features.write(&o, &l, out.as_slice_mut().expect("standard layout"));
    }
    let logits = spec.forward_plain(params, x.view(), workspace);
    let mask = legal.to_owned();
    let mut log_probs = Array2::zeros((0, 0));
    categorical::log_probs_plain(logits.view(), Some(mask.view()), &mut log_probs);
    log_probs.mapv(f32::exp)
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
