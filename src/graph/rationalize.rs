//! Rationalize.
