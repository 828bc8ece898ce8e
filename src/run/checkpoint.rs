//! The checkpoint: one self-describing safetensors file, `checkpoints/latest.safetensors`,
//! holding a [`TrainState`] whole, written to a temp file and renamed (a kill leaves the old
//! one or the new one, never a mix), verified by a SHA-256 on every read.
//!
//! Naming scheme (every reader goes through this module; readable from Python with
//! `safetensors.safe_open(path, "np")`, `f.metadata()`):
//! - `agent/{name}/{param}`: policy parameters of agent `name`, `{param}` being the MLP's
//!   `layers.{i}.weight` (`[in, out]`) or `layers.{i}.bias` (`[1, out]`), f32;
//! - `agent/{name}/{slot}/{param}`: its optimizer state, `{slot}` `adam_m` and `adam_v`
//!   (Adam's moments) or `prev_grad` (optimistic GD's previous gradient); none with SGD;
//! - `critic/{group}/{param}` and `critic/{group}/{slot}/{param}`: the same for the critic
//!   of rollout group `{group}` (0-based, the schedule's order; the critics of the groups
//!   with a switch step, which the manifest's `switching` lists, also read the switch flag);
//! - `env/{group}`: that group's envs (games, random streams) as UTF-8 JSON bytes, u8;
//! - `episodes/{group}`: `[2, B]` f32, per seat and env the return so far of the episode in
//!   progress after the group's last rollout (what `continue_episodes` goes on counting),
//!   for every group (groups with a switch step included; a checkpoint that holds only the
//!   others' resumes those as new episodes); whether the next rollout continues those
//!   episodes is the manifest's `continues`;
//! - one metadata entry, `rpgc`: JSON `{"format": "rpgc-checkpoint/4", "sha256": …,
//!   "manifest": {…}}`, the [`Manifest`] holding the update counter, agents and roles,
//!   network shapes, optimizer kinds and step counts and the identity hash of the run's `run.json`;
//!   `sha256` (hex) covers the format, the manifest (as compact JSON) and every tensor's
//!   name, dtype, shape and bytes in name order. One entry keeps the file's bytes a function
//!   of its content (safetensors writes metadata maps in hash order).
//!
//! A published run ([`encode_policies`], `rpgc study publish`) keeps a checkpoint of format
//! [`POLICIES_FORMAT`] in the same place: every agent's policy parameters and the manifest
//! of the checkpoint they were taken from, no optimizer state, critics, envs or episodes.
//! Its header also holds `source_sha256`, that checkpoint's content hash, which is what a
//! run loading an agent from it records and what evaluation caches are keyed by: the agents
//! are those of the run that trained them. It is read like any checkpoint, and a resume from
//! it is refused ([`Checkpoint::state`]).
//!
//! Older formats are still read, and read as format 4 ([`Checkpoint::decode`] migrates
//! them). Format 3 held the groups with a switch step apart: `mixed_critic/{m}/…` and
//! `mixed_env/{m}` for the `{m}`-th of them, schedule group `m` after the last group without
//! one (the manifest's `mixed_critics`), `critic/{g}` and `env/{g}` for the others, which the
//! schedule numbers first; so its groups read in schedule order as the plain ones, then the
//! mixed ones. Format 2 (before episodes and mixed-play state were saved): its agents load as
//! before, and it resumes a run with neither mixed-play groups nor `continue_episodes` (it
//! holds all such a run needs); any other resume from it is refused
//! ([`crate::train::Trainer::set_state`]).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use ndarray::Array2;
use safetensors::{Dtype, SafeTensors};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::{Dir, RunError};
use crate::compile::GroupId;
use crate::env::NUM_AGENTS;
use crate::nn::{MlpSpec, Params};
use crate::rl::{EpisodeCarry, Features, PolicyShape};
use crate::train::state::{
    AgentRole, AgentState, GroupSnapshot, NetShape, NetState, OptimizerState, TrainState,
};
use crate::train::TrainError;

/// The `format` metadata this version writes.
pub const FORMAT: &str = "rpgc-checkpoint/4";
/// Format 3: every group's critic and envs, those of the groups with a switch step apart.
const FORMAT_3: &str = "rpgc-checkpoint/3";
/// The formats this version reads: its own, the two before it, and the final policies of
/// a published run.
pub const FORMATS_READ: [&str; 4] = [FORMAT, FORMAT_3, "rpgc-checkpoint/2", POLICIES_FORMAT];
/// The `format` of a published run's checkpoint: the final policies alone.
pub const POLICIES_FORMAT: &str = "rpgc-policies/1";

/// An optimizer as the manifest names it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum OptimizerEntry {
    /// No state.
    Sgd,
    /// `adam_m`, `adam_v` tensors and the step count.
    Adam {
        /// Steps taken.
        steps: u64,
    },
    /// `prev_grad` tensors.
    Optimistic,
}

/// One agent as the manifest names it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentEntry {
    /// The spec's name.
    pub name: String,
    /// What it is.
    pub role: AgentRole,
    /// Its optimizer.
    pub optimizer: OptimizerEntry,
}

/// The `manifest` metadata of a checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// `algorithm NAME` of the spec.
    pub algorithm: String,
    /// Env registry name.
    pub env: String,
    /// Updates done when it was written.
    pub update: usize,
    /// Network shapes.
    pub shape: NetShape,
    /// Agents in schedule order.
    pub agents: Vec<AgentEntry>,
    /// The optimizer of each rollout group's critic, in schedule order (as written by
    /// formats 2 and 3: of the groups without a switch step).
    pub critics: Vec<OptimizerEntry>,
    /// Per rollout group: its next rollout continues the episodes its envs hold (else it
    /// resets them). Empty in format 2.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub continues: Vec<bool>,
    /// Format 3 only: the optimizer of each group with a switch step, which that format held
    /// apart from `critics`. Empty once read ([`Checkpoint::decode`] moves them to
    /// `critics`), and never written.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub mixed_critics: Vec<OptimizerEntry>,
    /// The rollout groups with a switch step (mixed play), whose critics also read the
    /// switch flag.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub switching: Vec<GroupId>,
    /// The identity hash of the run dir's `run.json` the checkpoint belongs to
    /// ([`super::record::RunRecord::identity`]).
    pub run: String,
}

/// The `rpgc` metadata entry.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    format: String,
    sha256: String,
    manifest: Manifest,
    /// [`POLICIES_FORMAT`] only: the content hash of the checkpoint the policies come from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    source_sha256: Option<String>,
}

/// The metadata key of the [`Header`].
const META_KEY: &str = "rpgc";

/// Lower-case hex of a digest.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 of `bytes` in hex.
pub fn sha256(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

fn entry(opt: &OptimizerState) -> OptimizerEntry {
    match opt {
        OptimizerState::Sgd => OptimizerEntry::Sgd,
        OptimizerState::Adam { steps, .. } => OptimizerEntry::Adam { steps: *steps },
        OptimizerState::Optimistic { .. } => OptimizerEntry::Optimistic,
    }
}

/// A tensor to write: name, dtype, shape, little-endian bytes.
type Raw = (String, Dtype, Vec<usize>, Vec<u8>);

fn push_net(out: &mut Vec<Raw>, prefix: &str, net: &NetState) {
    let f32s = |a: &Array2<f32>| a.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    for (name, value) in &net.params.entries {
        let shape = vec![value.nrows(), value.ncols()];
        out.push((format!("{prefix}/{name}"), Dtype::F32, shape, f32s(value)));
    }
    for (slot, values) in net.opt.slots() {
        for ((name, _), value) in net.params.entries.iter().zip(values) {
            let shape = vec![value.nrows(), value.ncols()];
            out.push((format!("{prefix}/{slot}/{name}"), Dtype::F32, shape, f32s(value)));
        }
    }
}

/// The content hash: format, manifest, then every tensor in name order, length-prefixed.
fn content_hash<'a>(
    format: &str,
    manifest: &str,
    tensors: impl Iterator<Item = (&'a str, Dtype, &'a [usize], &'a [u8])>,
) -> String {
    let mut sorted: Vec<_> = tensors.collect();
    sorted.sort_by(|a, b| a.0.cmp(b.0));
    let mut h = Sha256::new();
    let mut field = |bytes: &[u8]| {
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(bytes);
    };
    field(format.as_bytes());
    field(manifest.as_bytes());
    for (name, dtype, shape, bytes) in sorted {
        field(name.as_bytes());
        field(format!("{dtype:?}{shape:?}").as_bytes());
        field(bytes);
    }
    hex(&h.finalize())
}

/// The checkpoint file's bytes for `state` of the run whose `run.json` hashes to `run`.
pub fn encode(state: &TrainState, run: &str) -> Result<Vec<u8>, String> {
    encode_as(FORMAT, state, run)
}

/// [`encode`] with format tag `format` (tests write format 2 files this way: a state with
/// no episodes and no mixed-play groups encodes as format 2 did).
fn encode_as(format: &str, state: &TrainState, run: &str) -> Result<Vec<u8>, String> {
    // The manifest's `continues` and the `episodes/{g}` tensors number the groups that hold
    // episodes from 0: those must lead.
    let episodes: Vec<&EpisodeCarry> =
        state.groups.iter().map_while(|s| s.episodes.as_ref()).collect();
    if let Some(g) = state.groups.iter().skip(episodes.len()).position(|s| s.episodes.is_some()) {
        return Err(format!(
            "group {} holds its episodes but group {} before it does not",
            episodes.len() + g,
            episodes.len()
        ));
    }
    let manifest = Manifest {
        algorithm: state.algorithm.clone(),
        env: state.env.clone(),
        update: state.update,
        shape: state.shape.clone(),
        agents: state
            .agents
            .iter()
            .map(|a| AgentEntry {
                name: a.name.clone(),
                role: a.role,
                optimizer: entry(&a.net.opt),
            })
            .collect(),
        critics: state.groups.iter().map(|s| entry(&s.critic.opt)).collect(),
        continues: episodes.iter().map(|e| e.continues).collect(),
        mixed_critics: Vec::new(),
        switching: state.switching(),
        run: run.to_string(),
    };
    let manifest_value = manifest;
    let manifest = serde_json::to_string(&manifest_value).map_err(|e| e.to_string())?;
    let mut raw: Vec<Raw> = Vec::new();
    for a in &state.agents {
        push_net(&mut raw, &format!("agent/{}", a.name), &a.net);
    }
    for (g, s) in state.groups.iter().enumerate() {
        push_net(&mut raw, &format!("critic/{g}"), &s.critic);
    }
    for (g, s) in state.groups.iter().enumerate() {
        raw.push((format!("env/{g}"), Dtype::U8, vec![s.envs.len()], s.envs.clone()));
    }
    for (g, e) in episodes.iter().enumerate() {
        let bytes = e.returns.iter().flat_map(|x| x.to_le_bytes()).collect();
        let shape = vec![NUM_AGENTS, e.returns.len() / NUM_AGENTS];
        raw.push((format!("episodes/{g}"), Dtype::F32, shape, bytes));
    }
    seal(format, manifest_value, &manifest, &raw, None)
}

/// The safetensors bytes of tensors `raw` under a header of `format` and `manifest`
/// (`manifest_text`, its compact JSON, is what the content hash covers), naming `source` as
/// the checkpoint the tensors came from where there is one.
fn seal(
    format: &str,
    manifest: Manifest,
    manifest_text: &str,
    raw: &[Raw],
    source: Option<String>,
) -> Result<Vec<u8>, String> {
    let sha256 = content_hash(
        format,
        manifest_text,
        raw.iter().map(|(n, d, s, b)| (n.as_str(), *d, &s[..], &b[..])),
    );
    let header = Header { format: format.into(), sha256, manifest, source_sha256: source };
    let views = raw
        .iter()
        .map(|(n, d, s, b)| {
            safetensors::tensor::TensorView::new(*d, s.clone(), b).map(|v| (n.clone(), v))
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| e.to_string())?;
    let header = serde_json::to_string(&header).map_err(|e| e.to_string())?;
    let meta = HashMap::from([(META_KEY.to_string(), header)]);
    safetensors::serialize(views, Some(meta)).map_err(|e| e.to_string())
}

/// The checkpoint bytes of a published run: `ck`'s policy parameters of every agent under
/// its manifest, in format [`POLICIES_FORMAT`], naming `ck`'s content hash as their source
/// (a published checkpoint's source stays the original's).
pub fn encode_policies(ck: &Checkpoint) -> Result<Vec<u8>, String> {
    let manifest = serde_json::to_string(&ck.manifest).map_err(|e| e.to_string())?;
    let mut raw: Vec<Raw> = Vec::new();
    for a in &ck.manifest.agents {
        let prefix = format!("agent/{}/", a.name);
        // The parameters only: an optimizer slot's tensors are one level further down.
        let mut params: Vec<&String> = (ck.tensors.keys())
            .filter(|k| k.strip_prefix(&prefix).is_some_and(|rest| !rest.contains('/')))
            .collect();
        params.sort();
        for name in params {
            let (shape, values) = &ck.tensors[name];
            let bytes = values.iter().flat_map(|x| x.to_le_bytes()).collect();
            raw.push((name.clone(), Dtype::F32, shape.clone(), bytes));
        }
    }
    seal(POLICIES_FORMAT, ck.manifest.clone(), &manifest, &raw, Some(ck.sha256.clone()))
}

/// Write `state` as run dir `dir`'s checkpoint, refusing any non-finite tensor (the previous
/// checkpoint is then kept).
pub fn write(dir: &Dir, state: &TrainState, run: &str) -> Result<(), RunError> {
    if let Some(tensor) = state.first_non_finite() {
        return Err(RunError::Train(TrainError::NonFinite {
            update: state.update.saturating_sub(1),
            term: format!("{tensor} (not written to the checkpoint)"),
        }));
    }
    let path = dir.checkpoint_path();
    let bytes = encode(state, run)
        .map_err(|reason| RunError::Io { path: path.display().to_string(), reason })?;
    // Through no link below the run dir, even one made after the run's start-up check.
    Ok(dir.write_checkpoint_file(&bytes)?)
}

impl Dir {
    /// The checkpoint, read and hash-checked.
    ///
    /// # Errors
    /// A missing, corrupt or foreign checkpoint, naming it.
    pub fn checkpoint(&self) -> Result<Checkpoint, RunError> {
        Checkpoint::read(self)
    }

    /// Write this finished run's published form into the empty or absent dir `to`: its
    /// record, config, spec and summary as they are, the final policies alone as its
    /// checkpoint ([`encode_policies`]), and each update's returns and manipulator steps as
    /// gzipped metrics. Each file is written atomically.
    ///
    /// # Errors
    /// A file of the run cannot be read (a run without its summary is not finished), or one
    /// of `to` cannot be written.
    pub fn publish(&self, to: &Dir) -> Result<(), RunError> {
        self.copy_published_files(to)?;
        let ck = self.checkpoint()?;
        let path = to.checkpoint_path();
        let bytes = encode_policies(&ck)
            .map_err(|reason| RunError::Io { path: path.display().to_string(), reason })?;
        Ok(to.write_checkpoint_file(&bytes)?)
    }
}

/// A checkpoint read back and verified.
#[derive(Clone, Debug)]
pub struct Checkpoint {
    /// The file.
    pub path: PathBuf,
    /// Its manifest.
    pub manifest: Manifest,
    /// Its content hash (what a run that loads an agent from it records); of a published
    /// run's, the hash of the checkpoint its policies were taken from (its own content is
    /// verified on read all the same).
    pub sha256: String,
    /// Every f32 tensor by name: shape and values (all finite).
    pub tensors: HashMap<String, (Vec<usize>, Vec<f32>)>,
    /// Each rollout group's env state, in schedule order.
    pub envs: Vec<Vec<u8>>,
    /// A published run's ([`POLICIES_FORMAT`]): policies only, nothing to resume from.
    pub policies_only: bool,
}

impl Checkpoint {
    /// Read and verify the checkpoint of run dir `dir`: errors name the file.
    pub fn read(dir: &Dir) -> Result<Self, RunError> {
        let path = dir.checkpoint_path();
        let bytes = super::dir::read_run_file_or(
            &path,
            crate::io::MAX_RUN_FILE_BYTES,
            " (is this a run dir?)",
        )?;
        Self::decode(&path, &bytes)
    }

    /// Verify and decode checkpoint `bytes` read from `path`.
    pub fn decode(path: &Path, bytes: &[u8]) -> Result<Self, RunError> {
        let bad = |reason: String| RunError::file(path, reason);
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| bad(format!("corrupt checkpoint (not safetensors): {e}")))?;
        let (_, header) = SafeTensors::read_metadata(bytes)
            .map_err(|e| bad(format!("corrupt checkpoint (not safetensors): {e}")))?;
        let meta = header.metadata().clone().unwrap_or_default();
        let Some(text) = meta.get(META_KEY) else {
            return Err(bad(format!(
                "not a `{FORMAT}` checkpoint (no `{META_KEY}` metadata): written by another \
                 rpgc version"
            )));
        };
        let header: Header = serde_json::from_str(text)
            .map_err(|e| bad(format!("corrupt checkpoint header: {e}")))?;
        if !FORMATS_READ.contains(&header.format.as_str()) {
            return Err(bad(format!(
                "not a `{FORMAT}` checkpoint (format `{}`): written by another rpgc version \
                 (this one reads {FORMATS_READ:?})",
                header.format
            )));
        }
        let manifest_text = serde_json::to_string(&header.manifest).unwrap_or_default();
        let views = st.tensors();
        let hash = content_hash(
            &header.format,
            &manifest_text,
            views.iter().map(|(n, v)| (n.as_str(), v.dtype(), v.shape(), v.data())),
        );
        if hash != header.sha256 {
            return Err(bad(
                "content hash mismatch: the checkpoint is corrupt or was edited".into()
            ));
        }
        let mut manifest = header.manifest;
        let mut tensors = HashMap::new();
        let (mut envs, mut mixed_envs) = (BTreeMap::new(), BTreeMap::new());
        for (name, view) in views {
            let env = name.strip_prefix("env/").map(|g| (g, &mut envs));
            let env = env.or_else(|| name.strip_prefix("mixed_env/").map(|g| (g, &mut mixed_envs)));
            match (view.dtype(), env) {
                (Dtype::U8, Some((g, into))) => {
                    let g: usize = g.parse().map_err(|_| bad(format!("bad tensor `{name}`")))?;
                    into.insert(g, view.data().to_vec());
                }
                (Dtype::F32, None) => {
                    let values: Vec<f32> = view
                        .data()
                        .chunks_exact(4)
                        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                        .collect();
                    if values.iter().any(|x| !x.is_finite()) {
                        return Err(bad(format!("tensor `{name}` holds NaN or infinite values")));
                    }
                    tensors.insert(name, (view.shape().to_vec(), values));
                }
                _ => return Err(bad(format!("tensor `{name}` has an unexpected dtype"))),
            }
        }
        if envs.keys().copied().ne(0..envs.len())
            || mixed_envs.keys().copied().ne(0..mixed_envs.len())
        {
            return Err(bad("env groups are not numbered 0..n".into()));
        }
        let mut envs: Vec<Vec<u8>> = envs.into_values().collect();
        // A no-op on formats 4 and 2, which hold no groups apart.
        format_3_groups(&mut manifest, &mut tensors, &mut envs, mixed_envs.into_values());
        let path = path.to_path_buf();
        let policies_only = header.format == POLICIES_FORMAT;
        let sha256 = match (policies_only, header.source_sha256) {
            (true, Some(source)) => source,
            (true, None) => return Err(bad("a published checkpoint without its source".into())),
            (false, _) => hash,
        };
        Ok(Checkpoint { path, manifest, sha256, tensors, envs, policies_only })
    }

    /// The network shapes and feature layout of the checkpoint's policies.
    pub fn policy(&self) -> (PolicyShape, Features) {
        let s = &self.manifest.shape;
        let f = Features { obs_dim: s.obs_dim, append_legal: s.append_legal, actions: s.actions };
        let shape = PolicyShape {
            actions: s.actions,
            features: s.features,
            hidden: s.hidden.clone(),
            activation: s.activation,
        };
        (shape, f)
    }

    /// The kept agents (bases and fixed), in schedule order.
    pub fn kept_agents(&self) -> Vec<&str> {
        let kept = self.manifest.agents.iter().filter(|a| a.role.is_kept());
        kept.map(|a| a.name.as_str()).collect()
    }

    /// The parameters of network `spec` stored under `prefix/` (`agent/{name}`,
    /// `critic/{group}`, or with a state slot `agent/{name}/adam_m`), checked against `spec`.
    pub fn params(&self, prefix: &str, spec: &MlpSpec) -> Result<Params<f32>, RunError> {
        let mut entries = Vec::new();
        for (name, (r, c)) in spec.param_shapes() {
            let key = format!("{prefix}/{name}");
            let values = match self.tensors.get(&key) {
                Some((shape, v)) if shape[..] == [r, c] => v.clone(),
                Some((shape, _)) => {
                    return Err(RunError::file(
                        &self.path,
                        format!(
                            "tensor `{key}` has shape {shape:?}, this network needs [{r}, {c}]"
                        ),
                    ))
                }
                None => {
                    return Err(RunError::file(&self.path, format!("tensor `{key}` is missing")))
                }
            };
            let array = Array2::from_shape_vec((r, c), values)
                .map_err(|e| RunError::file(&self.path, e.to_string()))?;
            entries.push((name, array));
        }
        let params = Params::from_entries(entries);
        spec.check(&params)?;
        Ok(params)
    }

    /// The policy parameters of agent `name`.
    pub fn agent_params(&self, name: &str, spec: &MlpSpec) -> Result<Params<f32>, RunError> {
        self.params(&format!("agent/{name}"), spec)
    }

    fn net(
        &self,
        prefix: &str,
        opt: &OptimizerEntry,
        spec: &MlpSpec,
    ) -> Result<NetState, RunError> {
        let params = self.params(prefix, spec)?;
        let slot = |s: &str| self.params(&format!("{prefix}/{s}"), spec).map(|p| p.arrays());
        let opt = match opt {
            OptimizerEntry::Sgd => OptimizerState::Sgd,
            OptimizerEntry::Adam { steps } => {
                OptimizerState::Adam { steps: *steps, m: slot("adam_m")?, v: slot("adam_v")? }
            }
            OptimizerEntry::Optimistic => {
                OptimizerState::Optimistic { prev_grad: slot("prev_grad")? }
            }
        };
        Ok(NetState { params, opt })
    }

    /// The whole training state, its policies shaped `policy` and critics `critic`.
    ///
    /// # Errors
    /// A tensor is missing or misshapen, or the checkpoint is a published run's, which holds
    /// the final policies alone.
    pub fn state(&self, policy: &MlpSpec, critic: &MlpSpec) -> Result<TrainState, RunError> {
        if self.policies_only {
            return Err(RunError::file(
                &self.path,
                "holds a published run's final policies only (no optimizer, critic or env \
                 state): it can be evaluated, watched and loaded from, not resumed; train the \
                 run again into another folder to go on",
            ));
        }
        let m = &self.manifest;
        let agents = m
            .agents
            .iter()
            .map(|a| {
                let net = self.net(&format!("agent/{}", a.name), &a.optimizer, policy)?;
                Ok(AgentState { name: a.name.clone(), role: a.role, net })
            })
            .collect::<Result<Vec<_>, RunError>>()?;
        let bad = |what: String| RunError::file(&self.path, what);
        let (critics, envs, continues) = (m.critics.len(), self.envs.len(), m.continues.len());
        if critics != envs || continues > critics {
            return Err(bad(format!(
                "holds {envs} env groups, the critics of {critics} and the episodes of \
                 {continues}: one of each per rollout group"
            )));
        }
        if let Some(g) = m.switching.iter().find(|&&g| g >= critics) {
            return Err(bad(format!(
                "names group {g} as one with a switch step, of {critics} rollout groups"
            )));
        }
        let s = &m.shape;
        let switching = crate::rl::switching_critic_spec(s.features, &s.hidden, s.activation);
        let episodes = |g: usize, continues: bool| {
            let key = format!("episodes/{g}");
            match self.tensors.get(&key) {
                Some((shape, returns)) if shape.first() == Some(&NUM_AGENTS) => {
                    Ok(EpisodeCarry { continues, returns: returns.clone(), clock: None })
                }
                Some((shape, _)) => Err(bad(format!(
                    "tensor `{key}` has shape {shape:?}, not [{NUM_AGENTS}, envs]"
                ))),
                None => Err(bad(format!("tensor `{key}` is missing"))),
            }
        };
        let groups = (m.critics.iter().zip(&self.envs).enumerate())
            .map(|(g, (opt, envs))| {
                let has_switch = m.switching.contains(&g);
                let spec = if has_switch { &switching } else { critic };
                Ok(GroupSnapshot {
                    critic: self.net(&format!("critic/{g}"), opt, spec)?,
                    has_switch,
                    envs: envs.clone(),
                    episodes: m.continues.get(g).map(|&c| episodes(g, c)).transpose()?,
                })
            })
            .collect::<Result<Vec<_>, RunError>>()?;
        Ok(TrainState {
            algorithm: m.algorithm.clone(),
            env: m.env.clone(),
            update: m.update,
            shape: m.shape.clone(),
            agents,
            groups,
        })
    }
}

/// Read format 3's groups as format 4 holds them: its groups with a switch step (critics
/// `mixed_critic/{m}`, envs `mixed_env/{m}`) are schedule groups `P + m`, after its `P`
/// others, because the schedule numbers the groups without a switch step first.
fn format_3_groups(
    manifest: &mut Manifest,
    tensors: &mut HashMap<String, (Vec<usize>, Vec<f32>)>,
    envs: &mut Vec<Vec<u8>>,
    mixed_envs: impl Iterator<Item = Vec<u8>>,
) {
    envs.extend(mixed_envs);
    if manifest.mixed_critics.is_empty() {
        return;
    }
    let plain = manifest.critics.len();
    let mixed = std::mem::take(&mut manifest.mixed_critics);
    manifest.switching = (plain..plain + mixed.len()).collect();
    manifest.critics.extend(mixed);
    let renamed: Vec<String> =
        tensors.keys().filter(|k| k.starts_with("mixed_critic/")).cloned().collect();
    for name in renamed {
        let Some(rest) = name.strip_prefix("mixed_critic/") else { continue };
        let (m, param) = rest.split_once('/').unwrap_or((rest, ""));
        // A name that is no group number stays as it is; the read then finds the tensor
        // it needs missing and says so.
        let Ok(m) = m.parse::<usize>() else { continue };
        if let Some(value) = tensors.remove(&name) {
            tensors.insert(format!("critic/{}/{param}", plain + m), value);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::{Config, Trainer};

    /// A trainer of shipped spec `spec` (`sets`) on STORM with tiny networks.
    fn trainer(spec: &str, sets: &[(&str, f64)], continue_episodes: bool) -> Trainer {
        let sets: Vec<(String, f64)> = sets.iter().map(|(k, v)| (k.to_string(), *v)).collect();
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("specs/{spec}.rpg"));
        let schedule = crate::compile::compile_file(&path, &sets).unwrap();
        let mut config = Config::defaults("storm", 0.0);
        config.rollout.num_envs = 3;
        config.rollout.rollout_len = Some(4);
        config.network.hidden = vec![4];
        config.rollout.continue_episodes = continue_episodes;
        Trainer::new(schedule, config, "storm").unwrap()
    }

    /// `trainer`'s state after one update, written as format 2 wrote it (no episodes, no
    /// mixed-play state) and read back.
    fn as_format_2(t: &mut Trainer) -> TrainState {
        t.update().unwrap();
        let mut state = t.state().unwrap();
        // The groups with a switch step come last (the schedule numbers them so).
        state.groups.retain(|s| !s.has_switch);
        state.groups.iter_mut().for_each(|s| s.episodes = None);
        let bytes = encode_as("rpgc-checkpoint/2", &state, "run").unwrap();
        let text = String::from_utf8_lossy(&bytes);
        assert!(!text.contains("continues") && !text.contains("episodes/"), "{text}");
        let ck = Checkpoint::decode(Path::new("old.safetensors"), &bytes).unwrap();
        assert_eq!(ck.manifest.agents.len(), state.agents.len());
        ck.state(&t.policy, &t.critic).unwrap()
    }

    #[test]
    fn the_new_state_round_trips_with_episodes_and_mixed_play_groups() {
        let mut t = trainer("comedi", &[("k", 1.0)], true);
        t.update().unwrap();
        let state = t.state().unwrap();
        assert_eq!((state.groups.len(), &state.switching()[..]), (4, &[3][..]));
        assert!(state.groups.iter().all(|s| s.episodes.as_ref().is_some_and(|e| e.continues)));
        assert!(state.groups.iter().all(|s| s.episodes.as_ref().unwrap().returns.len() == 6));
        let bytes = encode(&state, "run").unwrap();
        let ck = Checkpoint::decode(Path::new("new.safetensors"), &bytes).unwrap();
        assert_eq!(ck.state(&t.policy, &t.critic).unwrap(), state);
    }

    /// A format 3 checkpoint (the fixture: CoMeDi's second convention on STORM after one
    /// update, written by the version that wrote format 3) reads as the state this version
    /// reaches by the same update, its mixed-play group's critic and envs in their schedule
    /// place, and restores a trainer to that state.
    #[test]
    fn format_3_reads_as_the_same_state_in_schedule_order() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/checkpoint/comedi_storm.format3.safetensors");
        let ck = Checkpoint::decode(&path, &std::fs::read(&path).unwrap()).unwrap();
        assert!(ck.manifest.mixed_critics.is_empty(), "{:?}", ck.manifest);
        assert!(!ck.tensors.keys().any(|k| k.starts_with("mixed_")));
        let mut t = trainer("comedi", &[("k", 1.0)], true);
        let old = ck.state(&t.policy, &t.critic).unwrap();
        t.update().unwrap();
        let now = t.state().unwrap();
        assert_eq!(old.switching(), vec![3]);
        assert_eq!(old, now);
        let mut resumed = trainer("comedi", &[("k", 1.0)], true);
        resumed.set_state(old).unwrap();
        let again = resumed.state().unwrap();
        assert_eq!(again.agents, now.agents);
        for (a, n) in again.groups.iter().zip(&now.groups) {
            assert_eq!((&a.critic, a.has_switch, &a.envs), (&n.critic, n.has_switch, &n.envs));
        }
        // The mixed-play group's episodes restart: no checkpoint holds its switch clocks.
        assert_eq!(again.groups[..3], now.groups[..3]);
        assert!(!again.groups[3].episodes.as_ref().unwrap().continues);
    }

    /// The format numbers the groups that hold episodes from 0, so a state whose first
    /// group lacks them but a later one holds them is refused rather than misnumbered.
    #[test]
    fn episodes_after_a_group_without_are_refused() {
        let mut t = trainer("comedi", &[("k", 1.0)], true);
        t.update().unwrap();
        let mut state = t.state().unwrap();
        state.groups[0].episodes = None;
        let err = encode(&state, "run").unwrap_err();
        assert!(err.contains("group 1") && err.contains("group 0"), "{err}");
        state.groups.iter_mut().for_each(|s| s.episodes = None);
        let ck = Checkpoint::decode(Path::new("none"), &encode(&state, "run").unwrap()).unwrap();
        assert!(ck.manifest.continues.is_empty());
        assert_eq!(ck.state(&t.policy, &t.critic).unwrap(), state);
    }

    /// Format 2 still resumes what it holds all of, and refuses, saying why, a run with
    /// mixed-play groups or continued episodes.
    #[test]
    fn format_2_resumes_plain_runs_and_refuses_what_it_lacks() {
        let mut plain = trainer("sp", &[], false);
        let old = as_format_2(&mut plain);
        trainer("sp", &[], false).set_state(old.clone()).unwrap();
        let err = trainer("sp", &[], true).set_state(old).unwrap_err().to_string();
        assert!(err.contains("continue_episodes") && err.contains("rpgc-checkpoint/2"), "{err}");
        let old = as_format_2(&mut trainer("comedi", &[("k", 1.0)], false));
        let err = trainer("comedi", &[("k", 1.0)], false).set_state(old).unwrap_err().to_string();
        assert!(err.contains("mixed-play") && err.contains("rpgc-checkpoint/2"), "{err}");
    }

    /// A published checkpoint holds every agent's policy parameters, bit for bit, and
    /// nothing else; it names its source's hash as its own, is verified on read like any
    /// checkpoint, and refuses to resume.
    #[test]
    fn published_policies_are_the_source_parameters_alone() {
        let mut t = trainer("ad_rpg", &[], true);
        t.update().unwrap();
        let full =
            Checkpoint::decode(Path::new("full"), &encode(&t.state().unwrap(), "run").unwrap())
                .unwrap();
        let bytes = encode_policies(&full).unwrap();
        let slim = Checkpoint::decode(Path::new("slim"), &bytes).unwrap();
        assert!(slim.policies_only && !full.policies_only);
        assert_eq!((&slim.sha256, &slim.manifest), (&full.sha256, &full.manifest));
        assert!(slim.envs.is_empty());
        let params: Vec<&String> = full
            .tensors
            .keys()
            .filter(|k| k.starts_with("agent/") && k.matches('/').count() == 2)
            .collect();
        assert_eq!(slim.tensors.len(), params.len(), "{:?}", slim.tensors.keys());
        for name in params {
            assert_eq!(slim.tensors[name], full.tensors[name], "{name}");
        }
        for a in &full.manifest.agents {
            assert_eq!(
                slim.agent_params(&a.name, &t.policy).unwrap(),
                full.agent_params(&a.name, &t.policy).unwrap()
            );
        }
        let err = slim.state(&t.policy, &t.critic).unwrap_err().to_string();
        assert!(err.contains("final policies only"), "{err}");
        // One flipped byte of a parameter is caught.
        let mut edited = bytes.clone();
        let last = edited.len() - 1;
        edited[last] ^= 1;
        let err = Checkpoint::decode(Path::new("slim"), &edited).unwrap_err().to_string();
        assert!(err.contains("content hash mismatch"), "{err}");
    }
}
