//! An agent's feature row: its observation, optionally followed by its legal mask as 0/1
//! (as the paper's Hanabi agents read it).

/// Writes an agent's feature row from its observation and legal mask.
#[derive(Clone, Copy, Debug)]
pub struct Features {
    /// Observation length.
    pub obs_dim: usize,
    /// Append the legal mask (as 0/1) after the observation, as the paper's Hanabi agents do.
    pub append_legal: bool,
    /// Action count.
    pub actions: usize,
}

impl Features {
    /// Feature length.
    pub fn len(&self) -> usize {
        self.obs_dim + if self.append_legal { self.actions } else { 0 }
    }

    /// Whether rows are empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Write the row of one agent into `out` (length [`Features::len`]).
    pub(crate) fn write(&self, obs: &[f32], legal: &[bool], out: &mut [f32]) {
        out[..self.obs_dim].copy_from_slice(obs);
        if self.append_legal {
            for (o, &l) in out[self.obs_dim..].iter_mut().zip(legal) {
                *o = if l { 1.0 } else { 0.0 };
            }
        }
    }
}
