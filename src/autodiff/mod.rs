//! The `autodiff` stage (not built yet: its issue owns this folder).
