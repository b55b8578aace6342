//! Order statistics: medians and percentiles of error and latency samples. One quantile rule
//! for every number the bench and `fuzzyloc eval` report: linear interpolation between closest
//! ranks (numpy's default), so the same sample gives the same number in both.

use serde::Serialize;

/// Median, 95th percentile and maximum of a sample (the error summaries of report.json).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MedianP95Max {
    pub median: f64,
    pub p95: f64,
    pub max: f64,
}

/// Median, 99th percentile and maximum (cycle times).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MedianP99Max {
    pub median: f64,
    pub p99: f64,
    pub max: f64,
}

/// Median and 99th percentile (end-to-end latency).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MedianP99 {
    pub median: f64,
    pub p99: f64,
}

/// The `q`-quantile (0 ≤ q ≤ 1) of an ascending-sorted, NaN-free sample, by linear interpolation
/// between closest ranks (the "R-7" definition used by numpy's default), `None` when empty.
pub fn quantile_sorted(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let q = q.clamp(0.0, 1.0);
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let frac = pos - lo as f64;
    Some(sorted[lo] + (sorted[hi] - sorted[lo]) * frac)
}

/// Sorts a copy of the finite values of `values` (NaN and infinities are dropped: they are
/// counted elsewhere, never silently folded into a percentile).
pub fn sorted_finite(values: &[f64]) -> Vec<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(|a, b| a.partial_cmp(b).expect("finite values compare"));
    v
}

pub fn median_p95_max(values: &[f64]) -> Option<MedianP95Max> {
    let s = sorted_finite(values);
    Some(MedianP95Max {
        median: quantile_sorted(&s, 0.5)?,
        p95: quantile_sorted(&s, 0.95)?,
        max: *s.last()?,
    })
}

pub fn median_p99_max(values: &[f64]) -> Option<MedianP99Max> {
    let s = sorted_finite(values);
    Some(MedianP99Max {
        median: quantile_sorted(&s, 0.5)?,
        p99: quantile_sorted(&s, 0.99)?,
        max: *s.last()?,
    })
}

pub fn median_p99(values: &[f64]) -> Option<MedianP99> {
    let s = sorted_finite(values);
    Some(MedianP99 {
        median: quantile_sorted(&s, 0.5)?,
        p99: quantile_sorted(&s, 0.99)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn quantiles_of_one_to_hundred_one() {
        let v: Vec<f64> = (1..=101).map(f64::from).collect();
        let s = median_p95_max(&v).unwrap();
        assert_eq!(s.median, 51.0);
        assert_eq!(s.p95, 96.0);
        assert_eq!(s.max, 101.0);
        let c = median_p99_max(&v).unwrap();
        assert_eq!(c.p99, 100.0);
    }

    #[test]
    fn interpolates_between_ranks() {
        assert_eq!(quantile_sorted(&[0.0, 1.0], 0.5), Some(0.5));
        assert!((quantile_sorted(&[0.0, 10.0, 20.0, 30.0], 0.95).unwrap() - 28.5).abs() < 1e-12);
    }

    /// The values numpy's default (`method="linear"`) gives.
    #[test]
    fn quantiles_match_numpy_linear() {
        let close = |got: Option<f64>, want: f64| (got.unwrap() - want).abs() < 1e-12;
        // numpy.quantile([1, 2, 3, 4], [0.5, 0.95]) = [2.5, 3.85].
        assert!(close(quantile_sorted(&[1.0, 2.0, 3.0, 4.0], 0.5), 2.5));
        assert!(close(quantile_sorted(&[1.0, 2.0, 3.0, 4.0], 0.95), 3.85));
        // numpy.quantile([15, 20, 35, 40, 50], 0.4) = 29.0.
        assert!(close(
            quantile_sorted(&[15.0, 20.0, 35.0, 40.0, 50.0], 0.4),
            29.0
        ));
        // numpy.quantile([1, 3, 4, 7, 11], 0.3) = 3.2; of one value, that value.
        assert!(close(
            quantile_sorted(&[1.0, 3.0, 4.0, 7.0, 11.0], 0.3),
            3.2
        ));
        assert_eq!(quantile_sorted(&[2.0], 0.99), Some(2.0));
        assert_eq!(quantile_sorted(&[], 0.5), None);
    }

    #[test]
    fn empty_and_non_finite() {
        assert_eq!(median_p95_max(&[]), None);
        assert_eq!(median_p99(&[f64::NAN, f64::INFINITY]), None);
        let s = median_p95_max(&[f64::NAN, 2.0, 4.0]).unwrap();
        assert_eq!((s.median, s.max), (3.0, 4.0));
    }

    proptest! {
        #[test]
        fn quantiles_are_ordered_and_within_range(
            v in proptest::collection::vec(-1e3f64..1e3, 1..200)
        ) {
            let s = median_p95_max(&v).unwrap();
            let min = v.iter().copied().fold(f64::INFINITY, f64::min);
            prop_assert!(min <= s.median && s.median <= s.p95 && s.p95 <= s.max);
            prop_assert_eq!(s.max, v.iter().copied().fold(f64::NEG_INFINITY, f64::max));
        }
    }
}
