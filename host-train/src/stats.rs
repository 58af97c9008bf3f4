//! Summary statistics: over episodes (mean and t-interval), and across
//! training seeds (bootstrap interval, interquartile mean, Welch's t-test,
//! an exact permutation test), as the experiment reports use them.

use serde::Serialize;

/// Mean, sample standard deviation and the 95 % confidence half-width of
/// the mean (Student's t), with the range.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// Number of samples.
    pub n: usize,
    /// Sample mean.
    pub mean: f64,
    /// Sample standard deviation (`n - 1` in the denominator; 0 for `n = 1`).
    pub std: f64,
    /// Half-width of the 95 % confidence interval of the mean
    /// (`t_{0.975, n-1} std / sqrt(n)`; 0 for `n = 1`).
    pub ci95: f64,
    /// Smallest sample.
    pub min: f64,
    /// Largest sample.
    pub max: f64,
}

/// Two-sided 97.5 % quantiles of Student's t for 1..=30 degrees of freedom.
const T975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
    2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
    2.052, 2.048, 2.045, 2.042,
];

/// `t_{0.975, df}`: the table up to 30, then the Cornish-Fisher expansion
/// `z + (z^3 + z) / (4 df)` (error below 1e-3 for df > 30).
pub fn t975(df: usize) -> f64 {
    match df {
        0 => f64::NAN,
        1..=30 => T975[df - 1],
        _ => {
            let z = 1.959_964;
            z + (z * z * z + z) / (4.0 * df as f64)
        }
    }
}

/// Summarises `xs`; `None` for an empty slice.
pub fn summarize(xs: &[f64]) -> Option<Summary> {
    let n = xs.len();
    if n == 0 {
        return None;
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    let (std, ci95) = if n > 1 {
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        let std = var.sqrt();
        (std, t975(n - 1) * std / (n as f64).sqrt())
    } else {
        (0.0, 0.0)
    };
    Some(Summary {
        n,
        mean,
        std,
        ci95,
        min: xs.iter().copied().fold(f64::INFINITY, f64::min),
        max: xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    })
}

/// Percentile bootstrap confidence interval of the mean: `resamples`
/// resamples of `xs` with replacement, drawn from a generator seeded with
/// `seed`, and the `(1 - level) / 2` and `(1 + level) / 2` quantiles of their
/// means (linear interpolation between order statistics). `None` for an
/// empty slice; a single value gives the degenerate interval `[x, x]`.
pub fn bootstrap_ci(xs: &[f64], level: f64, resamples: usize, seed: u64) -> Option<(f64, f64)> {
    use rand_core::RngCore;
    let n = xs.len();
    if n == 0 || resamples == 0 {
        return None;
    }
    let mut rng = aerocharge_core::rng::seeded(seed);
    let mut means: Vec<f64> = (0..resamples)
        .map(|_| {
            let mut sum = 0.0;
            for _ in 0..n {
                // Lemire's multiply-shift: unbiased enough for n << 2^32
                let i = ((rng.next_u32() as u64 * n as u64) >> 32) as usize;
                sum += xs[i];
            }
            sum / n as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    Some(central_interval(&means, level))
}

/// The `(1 - level) / 2` and `(1 + level) / 2` quantiles of `sorted` (a
/// non-empty ascending slice), interpolating linearly between order
/// statistics: a percentile bootstrap's interval.
fn central_interval(sorted: &[f64], level: f64) -> (f64, f64) {
    let q = |p: f64| {
        let h = p * (sorted.len() - 1) as f64;
        let (lo, frac) = (h.floor() as usize, h - h.floor());
        let hi = (lo + 1).min(sorted.len() - 1);
        sorted[lo] + frac * (sorted[hi] - sorted[lo])
    };
    (q((1.0 - level) / 2.0), q((1.0 + level) / 2.0))
}

/// Interquartile mean: the mean of what is left after dropping
/// `floor(n / 4)` values from each end of the sorted sample (SciPy's
/// `trim_mean(x, 0.25)`, as rliable reports it). For `n < 4` nothing is
/// dropped and it is the mean. `None` for an empty slice.
pub fn iqm(xs: &[f64]) -> Option<f64> {
    if xs.is_empty() {
        return None;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let k = v.len() / 4;
    let kept = &v[k..v.len() - k];
    Some(kept.iter().sum::<f64>() / kept.len() as f64)
}

/// Welch's two-sample t-test of equal means.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Welch {
    /// `t = (mean_a - mean_b) / sqrt(s_a^2 / n_a + s_b^2 / n_b)`.
    pub t: f64,
    /// Welch-Satterthwaite degrees of freedom.
    pub df: f64,
    /// Two-sided p-value, `I_{df / (df + t^2)}(df / 2, 1 / 2)`.
    pub p: f64,
}

/// Welch's t-test of `a` against `b`; `None` unless both have at least two
/// values and not both have zero variance.
pub fn welch(a: &[f64], b: &[f64]) -> Option<Welch> {
    let (sa, sb) = (summarize(a)?, summarize(b)?);
    if sa.n < 2 || sb.n < 2 {
        return None;
    }
    let (va, vb) = (sa.std * sa.std / sa.n as f64, sb.std * sb.std / sb.n as f64);
    if va + vb == 0.0 {
        return None;
    }
    let t = (sa.mean - sb.mean) / (va + vb).sqrt();
    let df = (va + vb).powi(2) / (va * va / (sa.n - 1) as f64 + vb * vb / (sb.n - 1) as f64);
    let p = incomplete_beta(df / 2.0, 0.5, df / (df + t * t)).clamp(0.0, 1.0);
    Some(Welch { t, df, p })
}

/// Exact two-sided permutation test of equal means: the fraction of all
/// `C(n_a + n_b, n_a)` splits of the pooled values whose
/// `|mean_a - mean_b|` is at least the observed one (the observed split
/// included, so the smallest possible p is `2 / C(n_a + n_b, n_a)` for
/// distinct values). `None` for an empty side or more than 20 values.
pub fn permutation_p(a: &[f64], b: &[f64]) -> Option<f64> {
    let (na, n) = (a.len(), a.len() + b.len());
    if a.is_empty() || b.is_empty() || n > 20 {
        return None;
    }
    let pooled: Vec<f64> = a.iter().chain(b).copied().collect();
    let total: f64 = pooled.iter().sum();
    let diff = |sum_a: f64| (sum_a / na as f64 - (total - sum_a) / (n - na) as f64).abs();
    let observed = diff(a.iter().sum());
    let (mut hits, mut splits) = (0u64, 0u64);
    for mask in 0u32..(1 << n) {
        if mask.count_ones() as usize != na {
            continue;
        }
        let sum_a: f64 = (0..n)
            .filter(|i| mask >> i & 1 == 1)
            .map(|i| pooled[i])
            .sum();
        splits += 1;
        // a relative tolerance keeps the observed split itself counted
        if diff(sum_a) >= observed * (1.0 - 1e-12) {
            hits += 1;
        }
    }
    Some(hits as f64 / splits as f64)
}

/// Monte-Carlo two-sided permutation test of equal means, for samples too
/// large to enumerate: `resamples` random splits of the pooled values (a
/// seeded Fisher-Yates shuffle), and `(hits + 1) / (resamples + 1)` with the
/// observed split counted (Phipson and Smyth 2010: never 0). `None` for an
/// empty side or no resamples.
pub fn permutation_p_mc(a: &[f64], b: &[f64], resamples: usize, seed: u64) -> Option<f64> {
    use rand_core::RngCore;
    let (na, n) = (a.len(), a.len() + b.len());
    if a.is_empty() || b.is_empty() || resamples == 0 {
        return None;
    }
    let mut pooled: Vec<f64> = a.iter().chain(b).copied().collect();
    let total: f64 = pooled.iter().sum();
    let diff = |sum_a: f64| (sum_a / na as f64 - (total - sum_a) / (n - na) as f64).abs();
    let observed = diff(a.iter().sum());
    let mut rng = aerocharge_core::rng::seeded(seed);
    let mut hits = 0u64;
    for _ in 0..resamples {
        // the first na of a partial Fisher-Yates shuffle are a uniform split
        for i in 0..na {
            let j = i + ((rng.next_u32() as u64 * (n - i) as u64) >> 32) as usize;
            pooled.swap(i, j);
        }
        if diff(pooled[..na].iter().sum()) >= observed * (1.0 - 1e-12) {
            hits += 1;
        }
    }
    Some((hits + 1) as f64 / (resamples + 1) as f64)
}

/// The permutation test's two-sided p: exact where the pooled sample has at
/// most 20 values ([`permutation_p`]), otherwise Monte-Carlo with 100 000
/// splits ([`permutation_p_mc`]); with which of the two it is.
pub fn permutation_test(a: &[f64], b: &[f64], seed: u64) -> Option<(f64, &'static str)> {
    if a.len() + b.len() <= 20 {
        permutation_p(a, b).map(|p| (p, "exact"))
    } else {
        permutation_p_mc(a, b, 100_000, seed).map(|p| (p, "Monte-Carlo"))
    }
}

/// Percentile bootstrap interval of the relative difference of means,
/// `100 (mean a / mean b - 1)` %: each sample resampled with replacement on
/// its own (the two arms are independent), `resamples` times from a
/// generator seeded with `seed`. `None` for an empty side.
pub fn bootstrap_ratio_ci(
    a: &[f64],
    b: &[f64],
    level: f64,
    resamples: usize,
    seed: u64,
) -> Option<(f64, f64)> {
    use rand_core::RngCore;
    if a.is_empty() || b.is_empty() || resamples == 0 {
        return None;
    }
    let mut rng = aerocharge_core::rng::seeded(seed);
    let mut mean_of = |xs: &[f64]| {
        let n = xs.len();
        let mut sum = 0.0;
        for _ in 0..n {
            sum += xs[((rng.next_u32() as u64 * n as u64) >> 32) as usize];
        }
        sum / n as f64
    };
    let mut ratios: Vec<f64> = (0..resamples)
        .map(|_| {
            let ma = mean_of(a);
            100.0 * (ma / mean_of(b) - 1.0)
        })
        .collect();
    ratios.sort_by(f64::total_cmp);
    Some(central_interval(&ratios, level))
}

/// Student's t cumulative distribution `P(T <= t)` with `df` degrees of
/// freedom: `1 - I_{df / (df + t^2)}(df / 2, 1 / 2) / 2` for `t >= 0`.
pub fn t_cdf(t: f64, df: f64) -> f64 {
    let tail = 0.5 * incomplete_beta(df / 2.0, 0.5, df / (df + t * t));
    if t >= 0.0 {
        1.0 - tail
    } else {
        tail
    }
}

/// The `p` quantile of Student's t with `df` (real) degrees of freedom, by
/// bisection on [`t_cdf`] (to 1e-10, except within 1e-8 of the median, where
/// `df / (df + t^2)` rounds to 1).
pub fn t_quantile(p: f64, df: f64) -> f64 {
    if !(0.0..1.0).contains(&p) || p == 0.0 || df <= 0.0 {
        return f64::NAN;
    }
    let (mut lo, mut hi) = (-1e3, 1e3);
    while hi - lo > 1e-10 {
        let mid = 0.5 * (lo + hi);
        if t_cdf(mid, df) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The smallest difference of means that Welch's two-sided test at level
/// `alpha` detects with probability `power`, for samples of these sizes and
/// spreads: `(t_{1 - alpha/2, df} + t_{power, df}) sqrt(s_a^2/n_a + s_b^2/n_b)`
/// with Welch's df (the normal-approximation power formula with t
/// quantiles). `None` unless both sides have two values.
pub fn detectable_difference(a: &[f64], b: &[f64], alpha: f64, power: f64) -> Option<f64> {
    let (sa, sb) = (summarize(a)?, summarize(b)?);
    if sa.n < 2 || sb.n < 2 {
        return None;
    }
    let (va, vb) = (sa.std * sa.std / sa.n as f64, sb.std * sb.std / sb.n as f64);
    let se = (va + vb).sqrt();
    let df = if va + vb == 0.0 {
        (sa.n + sb.n - 2) as f64
    } else {
        (va + vb).powi(2) / (va * va / (sa.n - 1) as f64 + vb * vb / (sb.n - 1) as f64)
    };
    Some((t_quantile(1.0 - alpha / 2.0, df) + t_quantile(power, df)) * se)
}

/// `ln Gamma(x)` for `x > 0` (Lanczos, g = 7, 9 terms; about 15 digits).
fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // reflection
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = G[0];
    let t = x + 7.5;
    for (i, g) in G.iter().enumerate().skip(1) {
        a += g / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// The regularised incomplete beta function `I_x(a, b)` by its continued
/// fraction (modified Lentz), with the symmetry
/// `I_x(a, b) = 1 - I_{1-x}(b, a)` where that converges faster.
pub fn incomplete_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let front =
        (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    if x > (a + 1.0) / (a + b + 2.0) {
        return 1.0 - incomplete_beta(b, a, 1.0 - x);
    }
    const TINY: f64 = 1e-300;
    let (mut c, mut d) = (1.0, 1.0 - (a + b) * x / (a + 1.0));
    if d.abs() < TINY {
        d = TINY;
    }
    d = 1.0 / d;
    let mut f = d;
    for m in 1..300 {
        let m = m as f64;
        for num in [
            m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m)),
            -(a + m) * (a + b + m) * x / ((a + 2.0 * m) * (a + 2.0 * m + 1.0)),
        ] {
            d = 1.0 + num * d;
            if d.abs() < TINY {
                d = TINY;
            }
            c = 1.0 + num / c;
            if c.abs() < TINY {
                c = TINY;
            }
            d = 1.0 / d;
            f *= c * d;
        }
        if (c * d - 1.0).abs() < 1e-15 {
            break;
        }
    }
    front * f / a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_sample() {
        // 2, 4, 4, 4, 5, 5, 7, 9: mean 5, sample var 32 / 7
        let s = summarize(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]).unwrap();
        assert_eq!(s.mean, 5.0);
        assert!((s.std - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
        assert!((s.ci95 - 2.365 * s.std / 8f64.sqrt()).abs() < 1e-12);
        assert_eq!((s.min, s.max), (2.0, 9.0));
        assert!(summarize(&[]).is_none());
        assert_eq!(summarize(&[3.0]).unwrap().ci95, 0.0);
    }

    #[test]
    fn t_quantiles() {
        assert_eq!(t975(1), 12.706);
        // t_{0.975, 60} = 2.000, t_{0.975, 120} = 1.980
        assert!((t975(60) - 2.000).abs() < 2e-3);
        assert!((t975(120) - 1.980).abs() < 1e-3);
    }

    #[test]
    fn incomplete_beta_known_values() {
        // I_x(1, 1) = x; I_x(a, 1) = x^a; I_0.5(a, a) = 0.5
        assert!((incomplete_beta(1.0, 1.0, 0.3) - 0.3).abs() < 1e-13);
        assert!((incomplete_beta(2.5, 1.0, 0.4) - 0.4f64.powf(2.5)).abs() < 1e-13);
        assert!((incomplete_beta(3.7, 3.7, 0.5) - 0.5).abs() < 1e-13);
    }

    #[test]
    fn welch_against_published_t_tables() {
        // two-sided p of t with df: the t-distribution's tables
        // (t = 2.776, df = 4: 0.05; t = 2.228, df = 10: 0.05; t = 1.0, df = 1: 0.5)
        for (t, df, p) in [
            (2.776_445, 4.0, 0.05),
            (2.228_139, 10.0, 0.05),
            (1.0, 1.0, 0.5),
        ] {
            let got = incomplete_beta(df / 2.0, 0.5, df / (df + t * t));
            assert!((got - p).abs() < 1e-5, "t {t} df {df}: {got}");
        }
        // a = 1..5, b = 3..7: means 3 and 5, variances 2.5 each: t = -2, df = 8,
        // p = 0.08052 (R: t.test(1:5, 3:7)$p.value)
        let w = welch(&[1.0, 2.0, 3.0, 4.0, 5.0], &[3.0, 4.0, 5.0, 6.0, 7.0]).unwrap();
        assert!((w.t + 2.0).abs() < 1e-12 && (w.df - 8.0).abs() < 1e-12);
        assert!((w.p - 0.080_516).abs() < 1e-5, "{}", w.p);
        assert!(welch(&[1.0], &[2.0, 3.0]).is_none());
        assert!(welch(&[1.0, 1.0], &[2.0, 2.0]).is_none());
    }

    #[test]
    fn permutation_exact() {
        // 3 vs 3 fully separated: only the observed split and its mirror
        // reach the observed |difference|: p = 2 / 20
        let p = permutation_p(&[10.0, 11.0, 12.0], &[1.0, 2.0, 3.0]).unwrap();
        assert!((p - 0.1).abs() < 1e-12);
        // identical samples: every split is at least as extreme
        assert_eq!(permutation_p(&[1.0, 1.0], &[1.0, 1.0]), Some(1.0));
        assert!(permutation_p(&[], &[1.0]).is_none());
    }

    #[test]
    fn bootstrap_and_iqm() {
        let xs = [1.0, 2.0, 3.0, 4.0, 100.0];
        let (lo, hi) = bootstrap_ci(&xs, 0.95, 10_000, 1).unwrap();
        let mean = 22.0;
        assert!(
            lo < mean && mean < hi && lo >= 1.0 && hi <= 100.0,
            "{lo} {hi}"
        );
        // seeded: the same interval twice, another seed another one
        assert_eq!(bootstrap_ci(&xs, 0.95, 10_000, 1), Some((lo, hi)));
        // (a sample whose resample means rarely tie, so the seed shows)
        let ys = [1.13, 2.77, 3.19, 4.47, 100.9, 7.71, 0.31];
        assert_ne!(
            bootstrap_ci(&ys, 0.95, 10_000, 1),
            bootstrap_ci(&ys, 0.95, 10_000, 2)
        );
        assert_eq!(bootstrap_ci(&[7.0], 0.95, 100, 0), Some((7.0, 7.0)));
        // n = 5 drops one from each end: mean of 2, 3, 4
        assert_eq!(iqm(&xs), Some(3.0));
        assert_eq!(iqm(&[1.0, 2.0, 6.0]), Some(3.0));
        assert_eq!(iqm(&[]), None);
    }

    #[test]
    fn t_quantiles_by_bisection() {
        // t_{0.975, 10} = 2.228139, t_{0.8, 10} = 0.879058, t_{0.8, 18} = 0.862049
        // (SciPy: t.ppf)
        assert!((t_quantile(0.975, 10.0) - 2.228_139).abs() < 1e-5);
        assert!((t_quantile(0.8, 10.0) - 0.879_058).abs() < 1e-5);
        assert!((t_quantile(0.8, 18.0) - 0.862_049).abs() < 1e-5);
        // (below |t| ~ 1e-8, df / (df + t^2) rounds to 1: the median to 1e-7)
        assert!((t_quantile(0.5, 7.0)).abs() < 1e-7);
        assert!((t_cdf(-2.228_139, 10.0) - 0.025).abs() < 1e-6);
        assert!(t_quantile(1.0, 5.0).is_nan());
    }

    #[test]
    fn detectable_difference_by_hand() {
        // 1..5 and 3..7: s^2 = 2.5 each, se = 1, df = 8:
        // t_{0.975, 8} + t_{0.8, 8} = 2.306004 + 0.888890 = 3.194894 (SciPy)
        let d = detectable_difference(
            &[1.0, 2.0, 3.0, 4.0, 5.0],
            &[3.0, 4.0, 5.0, 6.0, 7.0],
            0.05,
            0.8,
        )
        .unwrap();
        assert!((d - 3.194_894).abs() < 1e-5, "{d}");
        // four times the seeds: half the detectable difference, near enough
        let a: Vec<f64> = (0..20).map(|i| (1 + i % 5) as f64).collect();
        let b: Vec<f64> = a.iter().map(|x| x + 2.0).collect();
        let d4 = detectable_difference(&a, &b, 0.05, 0.8).unwrap();
        assert!(d4 < 0.5 * d && d4 > 0.4 * d, "{d4}");
        assert!(detectable_difference(&[1.0], &[1.0, 2.0], 0.05, 0.8).is_none());
    }

    #[test]
    fn monte_carlo_permutation_agrees_with_the_exact_one() {
        let a = [10.2, 11.0, 9.7, 12.3, 10.9, 11.8];
        let b = [9.1, 10.4, 8.8, 10.0, 9.5, 11.1];
        let exact = permutation_p(&a, &b).unwrap();
        let mc = permutation_p_mc(&a, &b, 200_000, 3).unwrap();
        // binomial standard error at p ~ 0.03 and 2e5 draws: 4e-4
        assert!((mc - exact).abs() < 2e-3, "{mc} vs {exact}");
        assert_eq!(permutation_test(&a, &b, 3).unwrap().1, "exact");
        let big: Vec<f64> = (0..11).map(|i| i as f64).collect();
        let (p, how) = permutation_test(&big, &big, 3).unwrap();
        assert_eq!((p, how), (1.0, "Monte-Carlo"));
    }

    #[test]
    fn ratio_interval_covers_the_ratio() {
        let a = [110.0, 112.0, 108.0, 111.0];
        let b = [100.0, 101.0, 99.0, 100.0];
        let (lo, hi) = bootstrap_ratio_ci(&a, &b, 0.95, 10_000, 1).unwrap();
        // the point estimate 100 (110.25 / 100 - 1) = 10.25 % lies inside,
        // and the interval within the extremes (108/101, 112/99)
        assert!(lo < 10.25 && 10.25 < hi, "{lo} {hi}");
        assert!(lo >= 100.0 * (108.0 / 101.0 - 1.0) && hi <= 100.0 * (112.0 / 99.0 - 1.0));
        assert!(bootstrap_ratio_ci(&[], &b, 0.95, 10, 1).is_none());
    }
}
