//! The `graph` stage (not built yet: its issue owns this folder).
