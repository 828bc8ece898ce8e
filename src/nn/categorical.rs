//! The masked categorical distribution over discrete actions: log-probabilities, the
//! log-probability of taken actions, entropy, probabilities, on the tape and off it.

use ndarray::{Array2, ArrayView2};
use rand::{Rng, RngExt};

use super::NnError;
use crate::autodiff::{kernels, Indices, Mask, Real, Var};

/// Row-wise log-probabilities of the legal actions (`mask`: `rows × actions`; `None`: all
/// legal). Illegal actions get [`Real::MASKED_LOG_PROB`] (finite, `exp` of it is 0).
pub fn log_probs<'t, F: Real>(logits: Var<'t, F>, mask: Option<&Mask>) -> Var<'t, F> {
    logits.log_softmax(mask)
}

/// Log-probability of the action each row took (`rows × 1`).
pub fn log_prob<'t, F: Real>(log_probs: Var<'t, F>, actions: &Indices) -> Var<'t, F> {
    log_probs.gather(actions)
}

/// Probabilities (`exp` of the log-probabilities; exactly 0 on illegal actions).
pub fn probs<'t, F: Real>(log_probs: Var<'t, F>) -> Var<'t, F> {
    log_probs.exp()
}

/// Entropy of each row's distribution over its legal actions (`rows × 1`).
pub fn entropy<'t, F: Real>(log_probs: Var<'t, F>, mask: Option<&Mask>) -> Var<'t, F> {
    let plogp = log_probs.exp() * log_probs;
    let plogp = match mask {
        Some(m) => plogp.keep(m, false),
        None => plogp,
    };
    -plogp.sum_axis(1)
}

/// Tape-free log-probabilities into `out` (reused), the same numbers as [`log_probs`].
pub fn log_probs_plain<F: Real>(
    logits: ArrayView2<F>,
    mask: Option<ArrayView2<bool>>,
    out: &mut Array2<F>,
) {
    kernels::log_softmax_into(logits, mask, out);
}

/// Sample one action per row from tape-free log-probabilities (inverse CDF on one uniform
/// draw per row). Only actions with positive probability are chosen; a row with none (every
/// action masked) is an error naming the row.
pub fn sample<F: Real, R: Rng + ?Sized>(
    log_probs: ArrayView2<F>,
    rng: &mut R,
    out: &mut [usize],
) -> Result<(), NnError> {
    if out.len() != log_probs.nrows() {
        return Err(NnError::SampleRows { rows: log_probs.nrows(), out: out.len() });
    }
    for (row_index, (row, slot)) in log_probs.rows().into_iter().zip(out.iter_mut()).enumerate() {
        let u = F::of(rng.random::<f64>());
        let mut cumulative = F::zero();
        let mut last_possible = None;
        let mut chosen = None;
        for (a, &lp) in row.iter().enumerate() {
            let p = lp.exp();
            if p > F::zero() {
                last_possible = Some(a);
                cumulative += p;
                if u < cumulative {
                    chosen = Some(a);
                    break;
                }
            }
        }
        // Rounding can leave the cumulative sum just below u: take the last possible action.
        *slot = chosen.or(last_possible).ok_or(NnError::NoLegalAction { row: row_index })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::Tape;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use std::rc::Rc;

    #[test]
    fn huge_logits_and_all_but_one_masked_stay_finite() {
        let tape = Tape::<f32>::new();
        let logits = tape.leaf(
            Array2::from_shape_vec((3, 3), vec![1e4, -1e4, 0.0, -1e4, -1e4, 1e4, 5.0, 1e4, -1e4])
                .unwrap(),
        );
        let mask: Mask = Rc::new(
            Array2::from_shape_vec(
                (3, 3),
                vec![true, true, true, false, true, false, true, false, false],
            )
            .unwrap(),
        );
        for m in [None, Some(&mask)] {
            let lp = log_probs(logits, m);
            let h = entropy(lp, m);
            let loss = (h.sum() + lp.gather(&Rc::from(vec![0usize, 1, 0])).sum()).scale(0.5);
            let g = tape.grad(loss, &[logits])[0];
            let gg = tape.grad(g.square().sum(), &[logits])[0];
            for v in lp
                .value()
                .iter()
                .chain(h.value().iter())
                .chain(g.value().iter())
                .chain(gg.value().iter())
            {
                assert!(v.is_finite(), "non-finite value with mask {:?}", m.is_some());
            }
        }
        let lp = log_probs(logits, Some(&mask));
        let h = entropy(lp, Some(&mask)).value();
        // Rows 1 and 2 have one legal action: log-prob 0 there, entropy 0.
        assert_eq!(lp.value()[(1, 1)], 0.0);
        assert_eq!(lp.value()[(2, 0)], 0.0);
        assert_eq!(h[(1, 0)], 0.0);
        assert_eq!(h[(2, 0)], 0.0);
        // Row 0: logits 1e4, −1e4, 0: all mass on action 0.
        assert!(lp.value()[(0, 0)].abs() < 1e-6);
    }

    #[test]
    fn entropy_of_uniform_legal_distribution_is_log_count() {
        let tape = Tape::<f64>::new();
        let logits = tape.leaf(Array2::from_elem((1, 4), 0.3));
        let mask: Mask =
            Rc::new(Array2::from_shape_vec((1, 4), vec![true, false, true, true]).unwrap());
        let h = entropy(log_probs(logits, Some(&mask)), Some(&mask)).item();
        assert!((h - 3f64.ln()).abs() < 1e-12);
    }

    #[test]
    fn sampling_follows_the_probabilities_and_skips_masked_actions() {
        let logits = Array2::from_shape_vec((1, 3), vec![0.0f64, 2f64.ln(), 5.0]).unwrap();
        let mask = Array2::from_shape_vec((1, 3), vec![true, true, false]).unwrap();
        let mut lp = Array2::zeros((0, 0));
        log_probs_plain(logits.view(), Some(mask.view()), &mut lp);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut counts = [0usize; 3];
        let mut out = [0usize];
        for _ in 0..30_000 {
            sample(lp.view(), &mut rng, &mut out).unwrap();
            counts[out[0]] += 1;
        }
        assert_eq!(counts[2], 0);
        let frac = counts[1] as f64 / 30_000.0;
        assert!((frac - 2.0 / 3.0).abs() < 0.015, "P(action 1) ≈ {frac}");
        let none = Array2::from_elem((1, 2), f64::MASKED_LOG_PROB);
        assert!(matches!(
            sample(none.view(), &mut rng, &mut out),
            Err(NnError::NoLegalAction { row: 0 })
        ));
    }
}
