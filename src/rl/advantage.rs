//! Generalized advantage estimation over a rollout's `[T][B]` scalars, and the joint
//! normalization of advantages.

/// The discounts of GAE.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Discount {
    /// γ.
    pub gamma: f32,
    /// λ of GAE.
    pub lambda: f32,
}

/// Generalized advantage estimation over `[T, B]` rows of `envs` columns (`dones[t][b]`: the
/// episode ended with step t; `T = dones.len() / envs`). `values` has T+1 rows; the last is
/// the critic at the state after the rollout, the bootstrap of every episode the rollout cut
/// (a done cuts the bootstrap instead). Writes advantages and λ-returns (`adv + value`).
pub(crate) fn gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[bool],
    envs: usize,
    discount: Discount,
    adv: &mut [f32],
    returns: &mut [f32],
) {
    let Discount { gamma, lambda } = discount;
    let steps = dones.len().checked_div(envs).unwrap_or(0);
    for b in 0..envs {
        let mut last = 0.0;
        for t in (0..steps).rev() {
            let i = t * envs + b;
            let nonterminal = if dones[i] { 0.0 } else { 1.0 };
            let next_value = values[(t + 1) * envs + b];
            let delta = rewards[i] + gamma * next_value * nonterminal - values[i];
            last = delta + gamma * lambda * nonterminal * last;
            adv[i] = last;
            returns[i] = last + values[i];
        }
    }
}

/// Normalize in place to zero mean and unit standard deviation (one value: centred only).
pub(crate) fn normalize(values: &mut [f32]) {
    let n = values.len();
    if n == 0 {
        return;
    }
    let mean = values.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
    let var = values.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n as f64;
    let scale = 1.0 / (var.sqrt() + 1e-8);
    for v in values.iter_mut() {
        *v = ((*v as f64 - mean) * scale) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const D: Discount = Discount { gamma: 0.9, lambda: 0.8 };

    #[test]
    fn gae_matches_a_hand_worked_two_step_episode() {
        // One env, rewards 1 then 2, episode ends at t=1; values 0.5, 0.25, bootstrap 9 (ignored).
        let (mut adv, mut ret) = ([0.0; 2], [0.0; 2]);
        gae(&[1.0, 2.0], &[0.5, 0.25, 9.0], &[false, true], 1, D, &mut adv, &mut ret);
        let d1 = 2.0 - 0.25;
        let d0 = 1.0 + 0.9 * 0.25 - 0.5;
        assert!((adv[1] - d1).abs() < 1e-6);
        assert!((adv[0] - (d0 + 0.9 * 0.8 * d1)).abs() < 1e-6);
        assert!((ret[0] - (adv[0] + 0.5)).abs() < 1e-6);
    }

    #[test]
    fn normalization_gives_zero_mean_unit_std() {
        let mut v = [1.0, 2.0, 3.0, 6.0];
        normalize(&mut v);
        let mean: f32 = v.iter().sum::<f32>() / 4.0;
        let var: f32 = v.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / 4.0;
        assert!(mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-4);
    }
}
