//! The statistics tables print: mean and standard error over episodes, and the mean with a 95%
//! percentile-bootstrap interval over seeds (few values, no normality assumed).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Resamples of the bootstrap.
pub(crate) const BOOTSTRAP_RESAMPLES: usize = 2000;

/// Mean and standard error of a sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct MeanSe {
    /// The mean (NaN when empty).
    pub mean: f64,
    /// Standard error of the mean (sample sd / √n; 0 for one value, NaN when empty).
    pub stderr: f64,
    /// Sample size.
    pub n: usize,
}

impl MeanSe {
    /// Of `xs`.
    pub(crate) fn of(xs: &[f64]) -> Self {
        let n = xs.len();
        if n == 0 {
            return MeanSe { mean: f64::NAN, stderr: f64::NAN, n };
        }
        let mean = xs.iter().sum::<f64>() / n as f64;
        let stderr = if n > 1 {
            let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            (var / n as f64).sqrt()
        } else {
            0.0
        };
        MeanSe { mean, stderr, n }
    }

    /// Of consecutive, autocorrelated values (a training curve's updates): the mean, with
    /// the standard error of batch means, the spread of the means of [`BATCHES`] consecutive
    /// blocks (the first `n mod BATCHES` values join no block), which counts the
    /// correlation within a block that [`MeanSe::of`] would treat as independent samples.
    /// Below two values per block, [`MeanSe::of`] itself.
    pub(crate) fn of_series(xs: &[f64]) -> Self {
        let n = xs.len();
        let per = n / BATCHES;
        if per < 2 {
            return MeanSe::of(xs);
        }
        let skip = n - per * BATCHES;
        let means: Vec<f64> =
            xs[skip..].chunks(per).map(|c| c.iter().sum::<f64>() / per as f64).collect();
        let batches = MeanSe::of(&means);
        MeanSe { mean: MeanSe::of(xs).mean, stderr: batches.stderr, n }
    }
}

/// Blocks of [`MeanSe::of_series`].
pub(crate) const BATCHES: usize = 10;

/// A mean with its 95% bootstrap interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct MeanCi {
    /// The mean.
    pub mean: f64,
    /// 2.5% quantile of the resampled means.
    pub low: f64,
    /// 97.5% quantile.
    pub high: f64,
    /// Sample size.
    pub n: usize,
}

impl MeanCi {
    /// `mean [low, high] (n)`, or `–` when there is nothing.
    pub(crate) fn render(&self) -> String {
        if self.n == 0 || !self.mean.is_finite() {
            return "–".into();
        }
        format!("{:.3} [{:.3}, {:.3}] (n={})", self.mean, self.low, self.high, self.n)
    }
}

/// Seeds below which a table shows each seed's value rather than an interval: a bootstrap
/// over two or three values has no meaning as an interval.
pub(crate) const MIN_SEEDS_FOR_INTERVAL: usize = 5;

/// Values over seeds as a table shows them: each seed's value (`s0 0.123, s1 0.456`) below
/// [`MIN_SEEDS_FOR_INTERVAL`] seeds, the mean with its bootstrap interval from there; `–`
/// when there is none. NaN values are dropped.
pub(crate) fn render_seeds(xs: &[(u64, f64)]) -> String {
    let xs: Vec<(u64, f64)> = xs.iter().copied().filter(|(_, x)| x.is_finite()).collect();
    if xs.is_empty() {
        return "–".into();
    }
    if xs.len() < MIN_SEEDS_FOR_INTERVAL {
        let parts: Vec<String> = xs.iter().map(|(s, x)| format!("s{s} {x:.3}")).collect();
        return parts.join(", ");
    }
    let values: Vec<f64> = xs.iter().map(|(_, x)| *x).collect();
    bootstrap_ci(&values).render()
}

/// Mean of `xs` with a 95% percentile-bootstrap interval ([`BOOTSTRAP_RESAMPLES`] resamples
/// drawn from a fixed seed, so a report is reproducible). NaN values are dropped.
pub(crate) fn bootstrap_ci(xs: &[f64]) -> MeanCi {
    let xs: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    let n = xs.len();
    if n == 0 {
        return MeanCi { mean: f64::NAN, low: f64::NAN, high: f64::NAN, n };
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    let mut rng = ChaCha8Rng::seed_from_u64(0x0b00_7575);
    let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| (0..n).map(|_| xs[rng.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    let q = |p: f64| means[((p * (means.len() - 1) as f64).round() as usize).min(means.len() - 1)];
    MeanCi { mean, low: q(0.025), high: q(0.975), n }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn few_seeds_show_each_value_and_many_an_interval() {
        assert_eq!(render_seeds(&[(0, 0.1234), (3, f64::NAN), (4, 0.5)]), "s0 0.123, s4 0.500");
        assert_eq!(render_seeds(&[]), "–");
        let five: Vec<(u64, f64)> = (0..5).map(|s| (s, s as f64)).collect();
        let shown = render_seeds(&five);
        assert!(shown.starts_with("2.000 [") && shown.ends_with("(n=5)"), "{shown}");
    }

    #[test]
    fn batch_means_count_the_correlation_of_consecutive_values() {
        // A step from ten 0s to ten 1s: blocks of two have means 0,0,0,0,0,1,1,1,1,1, whose
        // sample variance is 2.5/9, so the error is sqrt(2.5/90); as independent values the
        // twenty give sqrt(5/19/20), too small.
        let step: Vec<f64> = (0..20).map(|i| if i < 10 { 0.0 } else { 1.0 }).collect();
        let s = MeanSe::of_series(&step);
        assert_eq!((s.mean, s.n), (0.5, 20));
        assert!((s.stderr - (2.5f64 / 90.0).sqrt()).abs() < 1e-12, "{}", s.stderr);
        assert!((MeanSe::of(&step).stderr - (5.0f64 / 19.0 / 20.0).sqrt()).abs() < 1e-12);
        // The first 23 mod 10 = 3 values join no block; below 20 values, plain.
        let mut late = vec![9.0; 3];
        late.extend(&step);
        assert!((MeanSe::of_series(&late).stderr - s.stderr).abs() < 1e-12);
        assert_eq!(MeanSe::of_series(&step[..19]).stderr, MeanSe::of(&step[..19]).stderr);
    }

    #[test]
    fn mean_and_standard_error_match_a_hand_computation() {
        // 1, 2, 3, 4: mean 2.5, sample variance 5/3, stderr sqrt(5/12).
        let s = MeanSe::of(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(s.mean, 2.5);
        assert!((s.stderr - (5.0f64 / 12.0).sqrt()).abs() < 1e-12);
        assert_eq!(MeanSe::of(&[7.0]).stderr, 0.0);
        assert!(MeanSe::of(&[]).mean.is_nan());
    }

    #[test]
    fn bootstrap_interval_of_a_constant_is_the_point_and_widens_like_the_normal_one() {
        let c = bootstrap_ci(&[0.5; 5]);
        assert_eq!((c.mean, c.low, c.high, c.n), (0.5, 0.5, 0.5, 5));
        // For many values the percentile interval approaches mean ± 1.96 sd/√n
        // (sd of the bootstrap means is the plug-in sd/√n).
        let xs: Vec<f64> = (0..400).map(|i| f64::from((i * 37) % 101) / 100.0).collect();
        let ci = bootstrap_ci(&xs);
        let n = xs.len() as f64;
        let var = xs.iter().map(|x| (x - ci.mean).powi(2)).sum::<f64>() / n;
        let half = 1.96 * (var / n).sqrt();
        assert!(((ci.high - ci.low) / 2.0 - half).abs() < 0.15 * half, "{ci:?} vs ±{half}");
        assert!(ci.low < ci.mean && ci.mean < ci.high);
    }
}
