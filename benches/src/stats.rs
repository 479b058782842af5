//! Small statistics for the report binaries: median and spread of repeated timings, the
//! least-squares slope on log–log axes, the Pareto front of (time, error) points and a
//! STREAM-style triad for the machine's memory bandwidth.

use rayon::prelude::*;
use std::time::Instant;

/// Median, minimum and maximum of a sample.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Spread {
    /// The median (upper median for an even count).
    pub median: f64,
    /// The smallest value.
    pub min: f64,
    /// The largest value.
    pub max: f64,
}

impl Spread {
    /// The spread of `v` (all zeros when `v` is empty).
    pub fn of(v: &[f64]) -> Self {
        if v.is_empty() {
            return Self::default();
        }
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        Self { median: s[s.len() / 2], min: s[0], max: s[s.len() - 1] }
    }
}

/// Least-squares slope of ln y against ln x: the exponent b of y ≈ a·xᵇ. Points with a
/// non-positive coordinate are left out; `None` with fewer than two distinct x.
pub fn log_log_slope(points: &[(f64, f64)]) -> Option<f64> {
    let p: Vec<(f64, f64)> = points
        .iter()
        .filter(|(x, y)| *x > 0.0 && *y > 0.0)
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    let n = p.len() as f64;
    let (mx, my) = (p.iter().map(|q| q.0).sum::<f64>() / n, p.iter().map(|q| q.1).sum::<f64>() / n);
    let sxx: f64 = p.iter().map(|q| (q.0 - mx) * (q.0 - mx)).sum();
    let sxy: f64 = p.iter().map(|q| (q.0 - mx) * (q.1 - my)).sum();
    (p.len() >= 2 && sxx > 0.0).then(|| sxy / sxx)
}

/// Which points of `(time, error)` are on the Pareto front: no other point is at least as good
/// in both and strictly better in one (both minimised).
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<bool> {
    points
        .iter()
        .map(|&(t, e)| !points.iter().any(|&(t2, e2)| t2 <= t && e2 <= e && (t2 < t || e2 < e)))
        .collect()
}

/// STREAM triad `a[i] = b[i] + s·c[i]` over three arrays of `bytes_per_array` bytes of f64 on the
/// current rayon pool: the best of `reps` passes in GB/s (10⁹ bytes), counting 3 × 8 bytes
/// per element (two reads and one write, as STREAM does; the write-allocate read is not
/// counted).
pub fn triad_gb_per_s(bytes_per_array: usize, reps: usize) -> f64 {
    let n = bytes_per_array / 8;
    let mut a = vec![0.0f64; n];
    let b: Vec<f64> = (0..n).into_par_iter().map(|i| i as f64).collect();
    let c: Vec<f64> = (0..n).into_par_iter().map(|i| (n - i) as f64).collect();
    let s = std::hint::black_box(3.0);
    let mut best = f64::INFINITY;
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        a.par_chunks_mut(1 << 16).zip(b.par_chunks(1 << 16)).zip(c.par_chunks(1 << 16)).for_each(
            |((a, b), c)| {
                for ((a, b), c) in a.iter_mut().zip(b).zip(c) {
                    *a = b + s * c;
                }
            },
        );
        best = best.min(t.elapsed().as_secs_f64());
        std::hint::black_box(&a);
    }
    3.0 * 8.0 * n as f64 / best * 1e-9
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_is_median_min_max() {
        let s = Spread::of(&[3.0, 1.0, 2.0, 10.0, 4.0]);
        assert_eq!(s, Spread { median: 3.0, min: 1.0, max: 10.0 });
        assert_eq!(Spread::of(&[]), Spread::default());
    }

    #[test]
    fn slope_of_a_power_law_is_its_exponent() {
        let p: Vec<(f64, f64)> =
            [1e4f64, 1e5, 1e6, 1e7].iter().map(|&x| (x, 3.0 * x.powf(0.9))).collect();
        assert!((log_log_slope(&p).unwrap() - 0.9).abs() < 1e-9);
        assert_eq!(log_log_slope(&[(1.0, 2.0)]), None);
        assert_eq!(log_log_slope(&[(1.0, 2.0), (1.0, 3.0)]), None);
    }

    #[test]
    fn pareto_front_keeps_the_undominated_points() {
        let p = [(1.0, 5.0), (2.0, 2.0), (3.0, 2.0), (4.0, 0.5), (2.5, 3.0), (1.0, 5.0)];
        assert_eq!(pareto_front(&p), [true, true, false, true, false, true]);
    }

    #[test]
    fn triad_gives_a_positive_finite_bandwidth() {
        let g = triad_gb_per_s(1 << 20, 2);
        assert!(g.is_finite() && g > 0.0);
    }
}
