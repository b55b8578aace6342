//! A fixed-size log-linear latency histogram (no allocation when recording).
//!
//! Values (nanoseconds) are bucketed by their power of two and 32 linear sub-buckets within it,
//! so a reported percentile is within 1/32 ≈ 3 % of the true value; the maximum is exact.

const SUB_BITS: u32 = 5;
const SUB: usize = 1 << SUB_BITS;
/// Octaves covered: values up to 2^49 ns (≈ 6.5 days); larger ones land in the last bucket.
const OCTAVES: usize = 45;

#[derive(Debug, Clone)]
pub struct Histogram {
    counts: Box<[u64]>,
    total: u64,
    max: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    pub fn new() -> Self {
        Histogram {
            counts: vec![0; OCTAVES * SUB].into_boxed_slice(),
            total: 0,
            max: 0,
        }
    }

    fn index(v: u64) -> usize {
        if v < SUB as u64 {
            return v as usize;
        }
        let octave = 63 - v.leading_zeros(); // ≥ SUB_BITS
        let sub = (v >> (octave - SUB_BITS)) as usize & (SUB - 1);
        (((octave - SUB_BITS + 1) as usize) * SUB + sub).min(OCTAVES * SUB - 1)
    }

    /// The middle of bucket `i` (its lower bound for the exact small buckets).
    fn value_of(i: usize) -> u64 {
        if i < SUB {
            return i as u64;
        }
        let octave = (i / SUB) as u32 + SUB_BITS - 1;
        let sub = (i % SUB) as u64;
        let width = 1u64 << (octave - SUB_BITS);
        (1u64 << octave) + sub * width + width / 2
    }

    pub fn record(&mut self, v: u64) {
        self.counts[Self::index(v)] += 1;
        self.total += 1;
        self.max = self.max.max(v);
    }

    pub fn count(&self) -> u64 {
        self.total
    }

    pub fn max(&self) -> u64 {
        self.max
    }

    /// The `q`-quantile (`q` in [0, 1]); 0 when empty. Never above the exact maximum.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.total == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Self::value_of(i).min(self.max);
            }
        }
        self.max
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn empty_is_zero() {
        let h = Histogram::new();
        assert_eq!(
            (h.quantile(0.5), h.quantile(0.99), h.max(), h.count()),
            (0, 0, 0, 0)
        );
    }

    #[test]
    fn known_distribution() {
        let mut h = Histogram::new();
        for v in 1..=1000u64 {
            h.record(v * 1000); // 1 µs .. 1 ms
        }
        let p50 = h.quantile(0.5) as f64;
        let p99 = h.quantile(0.99) as f64;
        assert!((p50 / 500_000.0 - 1.0).abs() < 0.035, "p50 {p50}");
        assert!((p99 / 990_000.0 - 1.0).abs() < 0.035, "p99 {p99}");
        assert_eq!(h.max(), 1_000_000);
        assert_eq!(h.count(), 1000);
    }

    proptest! {
        #[test]
        fn a_single_value_is_reported_within_3_percent(v in 0u64..(1u64 << 43)) {
            let mut h = Histogram::new();
            h.record(v);
            let q = h.quantile(0.5);
            prop_assert!(q <= v);
            prop_assert!((v - q) as f64 <= v as f64 / 32.0 + 1.0, "v {} q {}", v, q);
        }

        #[test]
        fn quantiles_are_monotone(vals in proptest::collection::vec(0u64..10_000_000, 1..200)) {
            let mut h = Histogram::new();
            for &v in &vals { h.record(v); }
            let qs = [0.0, 0.1, 0.5, 0.9, 0.99, 1.0].map(|q| h.quantile(q));
            prop_assert!(qs.windows(2).all(|w| w[0] <= w[1]));
            prop_assert!(qs[5] <= *vals.iter().max().unwrap());
        }
    }
}
