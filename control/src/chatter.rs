//! The chattering metric of spec §7.5: transitions, Zeno bursts and the busiest window.

/// Chattering statistics of one robot's mode-change times.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ChatterStats {
    /// Number of transitions.
    pub transitions: usize,
    /// Greedy count of bursts of `k` transitions within a window `T`.
    pub bursts: usize,
    /// Largest number of transitions in any window of length `T`.
    pub max_in_window: usize,
}

/// Computes [`ChatterStats`] from sorted transition times `t` (s), with `burst_k` transitions
/// within `burst_t` seconds counting as one Zeno burst.
pub fn chatter_stats(t: &[f64], burst_k: usize, burst_t: f64) -> ChatterStats {
    let k = burst_k.max(1);
    let mut bursts = 0;
    let mut i = 0;
    while i + k <= t.len() {
        if t[i + k - 1] - t[i] <= burst_t {
            bursts += 1;
            let end = t[i] + burst_t;
            while i < t.len() && t[i] <= end {
                i += 1;
            }
        } else {
            i += 1;
        }
    }
    let mut max_in_window = 0;
    let mut lo = 0;
    for hi in 0..t.len() {
        while t[hi] - t[lo] > burst_t {
            lo += 1;
        }
        max_in_window = max_in_window.max(hi - lo + 1);
    }
    ChatterStats { transitions: t.len(), bursts, max_in_window }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_transitions() {
        assert_eq!(chatter_stats(&[], 5, 1.0), ChatterStats::default());
    }

    #[test]
    fn one_burst_skips_its_window() {
        let t = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9];
        let s = chatter_stats(&t, 5, 1.0);
        assert_eq!(s.bursts, 1);
        assert_eq!(s.max_in_window, 10);
    }

    #[test]
    fn sparse_transitions_are_no_burst() {
        let t = [0.0, 2.0, 4.0, 6.0, 8.0, 10.0];
        let s = chatter_stats(&t, 5, 1.0);
        assert_eq!((s.transitions, s.bursts, s.max_in_window), (6, 0, 1));
    }

    #[test]
    fn two_separate_bursts() {
        let mut t: Vec<f64> = (0..5).map(|i| i as f64 * 0.1).collect();
        t.extend((0..5).map(|i| 10.0 + i as f64 * 0.1));
        assert_eq!(chatter_stats(&t, 5, 1.0).bursts, 2);
    }
}
