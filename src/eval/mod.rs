//! The `eval` stage (not built yet: its issue owns this folder).
pub mod plot;
