//! rpgc — Rational Policy Gradient, as a compiler.
//!
//! An adversarial multi-agent algorithm is written as a graph in a small language
//! (`.rpg` files). The graph is parsed, checked for the self-sabotage risk the paper calls
//! irrationality, compiled into a training schedule, and run by a built-in autodiff trainer
//! against vectorized environments (matrix games, repeated matrix games, STORM, Overcooked,
//! Hanabi).
//!
//! The modules follow the data flow, each talking only to the stages before it:
//!
//! ```text
//! spec ─▶ graph ─▶ compile ─▶ train ◀─ env
//!                               ▲  ▲
//!                   autodiff ─▶ nn ─▶ rl
//! train ─▶ run ─▶ eval ─▶ study (launches `rpgc train` processes); view (watch and play);
//! cli and python drive them all
//! ```
//!
//! `train` is the interpreter alone; `run` is the run dir as a stage of its own: the one
//! place that knows the files a run dir holds ([`run::Dir`]), the record, checkpoint and
//! lock, the planner and the driver that starts, resumes and observes a run. `eval`,
//! `view`, Python and `train --load` read a run's trained policies one way, through
//! [`run::trained`] (`RUN[:AGENT]` arguments, the agents a checkpoint holds,
//! [`run::TrainedPolicy`] and its action probabilities).

pub mod autodiff;
pub mod bench;
pub mod cli;
pub mod compile;
pub mod diag;
pub mod env;
pub mod eval;
pub mod graph;
pub mod io;
pub mod nn;
pub mod plot;
pub mod rl;
pub mod run;
pub mod spec;
pub mod study;
pub mod train;
pub mod view;
