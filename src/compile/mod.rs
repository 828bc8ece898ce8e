//! Compile: the checked algorithm graph becomes a [`Schedule`], the plain typed plan of one
//! training update that the trainer interprets. This module's types are the interface
//! between the language (spec → graph → compile) and the trainer.

pub mod schedule;

pub use schedule::*;
