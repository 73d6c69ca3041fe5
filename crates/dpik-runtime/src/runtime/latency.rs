//! Tick latencies of a run in constant memory, so that a runtime that
//! ticks for days does not grow.

/// The smallest latency told apart (µs); anything below counts as it.
const LOW: f64 = 0.1;
/// Each bucket is this much wider than the one below: percentiles to 1%.
const GROWTH: f64 = 1.01;
/// Buckets from [`LOW`] to about 1e10 µs (hours); longer counts as the last.
const BUCKETS: usize = 2560;

/// A histogram of logarithmic buckets of the tick latencies (µs), with
/// their count, the last one and the largest kept exactly.
pub(super) struct Latencies {
    buckets: Box<[u64]>,
    count: u64,
    last: Option<f64>,
    max: f64,
}

impl Latencies {
    pub(super) fn new() -> Latencies {
        Latencies {
            buckets: vec![0; BUCKETS].into_boxed_slice(),
            count: 0,
            last: None,
            max: 0.0,
        }
    }

    /// The bucket of latency `us`.
    fn bucket(us: f64) -> usize {
        if us.is_nan() || us <= LOW {
            0
        } else {
            (((us / LOW).ln() / GROWTH.ln()) as usize).min(BUCKETS - 1)
        }
    }

    /// Counts one tick of `us` µs.
    pub(super) fn push(&mut self, us: f64) {
        self.buckets[Self::bucket(us)] += 1;
        self.count += 1;
        self.last = Some(us);
        self.max = self.max.max(us);
    }

    /// Ticks counted.
    pub(super) fn count(&self) -> u64 {
        self.count
    }

    /// The last tick's latency.
    pub(super) fn last(&self) -> Option<f64> {
        self.last
    }

    /// The largest latency (0 before any tick).
    pub(super) fn max(&self) -> f64 {
        self.max
    }

    /// The latency below which a fraction `p` of the ticks fall (the tick
    /// of rank `round((count − 1) p)`), to within 1% (its bucket's
    /// geometric middle, never above the largest; the largest beyond the
    /// last bucket); 0 before any tick.
    pub(super) fn percentile(&self, p: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((self.count - 1) as f64 * p.clamp(0.0, 1.0)).round() as u64;
        let mut below = 0u64;
        for (k, &n) in self.buckets.iter().enumerate() {
            below += n;
            if below > rank && k == BUCKETS - 1 {
                // Beyond the buckets' range: the largest is all it knows.
                return self.max;
            }
            if below > rank {
                let middle = LOW * GROWTH.powf(k as f64 + 0.5);
                return middle.min(self.max);
            }
        }
        self.max
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_within_one_percent_of_the_exact_ones() {
        let mut l = Latencies::new();
        let mut exact: Vec<f64> = (0..100_000)
            .map(|i| 20.0 + 480.0 * ((i * 7919) % 100_000) as f64 / 100_000.0)
            .collect();
        for &x in &exact {
            l.push(x);
        }
        exact.sort_by(f64::total_cmp);
        for p in [0.0, 0.5, 0.9, 0.99, 1.0] {
            let want = exact[((exact.len() - 1) as f64 * p).round() as usize];
            let got = l.percentile(p);
            assert!((got - want).abs() <= 0.01 * want, "p{p}: {got} vs {want}");
        }
        assert_eq!(l.count(), 100_000);
        assert_eq!(l.max(), *exact.last().unwrap());
        assert!(l.percentile(0.99) <= l.max());
    }

    #[test]
    fn extremes_fall_in_the_end_buckets() {
        let mut l = Latencies::new();
        assert_eq!(l.percentile(0.5), 0.0);
        for x in [0.0, 1e-9, 1e30, f64::INFINITY] {
            l.push(x);
        }
        assert_eq!(l.count(), 4);
        assert!(l.percentile(0.0) <= LOW * GROWTH);
        assert_eq!(l.buckets[BUCKETS - 1], 2);
        assert_eq!(l.percentile(1.0), f64::INFINITY);
    }
}
