//! Whether the daemon's loops are making progress, from the iteration counters they bump
//! ([`crate::Counters::loop_beats`]): every wait in a loop has a timeout, so a loop that comes
//! round no more is stuck (a driver call that blocks past its timeout, a deadlock). Checked by
//! a low-rate thread; the loops themselves only bump a counter.

use maploc_geom::MonoTime;

/// When each loop's counter last moved.
#[derive(Clone, Debug)]
pub struct Progress<const N: usize> {
    last: [u64; N],
    moved_at: [MonoTime; N],
    stuck_after_ns: i64,
}

impl<const N: usize> Progress<N> {
    /// Counting from `now`; a loop whose counter stands still longer than `stuck_after_s` is
    /// stuck.
    pub fn new(now: MonoTime, beats: [u64; N], stuck_after_s: f64) -> Self {
        Progress {
            last: beats,
            moved_at: [now; N],
            stuck_after_ns: (stuck_after_s * 1e9) as i64,
        }
    }

    /// Takes the counters at `now`; returns the loop that has stood still longest, with its
    /// seconds, when that is past the limit.
    pub fn check(&mut self, now: MonoTime, beats: [u64; N]) -> Option<(usize, f64)> {
        for ((beat, last), moved_at) in beats.iter().zip(&mut self.last).zip(&mut self.moved_at) {
            if beat != last {
                *last = *beat;
                *moved_at = now;
            }
        }
        let (i, since) = (0..N)
            .map(|i| (i, now.0 - self.moved_at[i].0))
            .max_by_key(|&(_, since)| since)?;
        (since > self.stuck_after_ns).then_some((i, since as f64 * 1e-9))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_counter_that_stands_still_past_the_limit_is_stuck_until_it_moves() {
        let ms = |v: f64| MonoTime::from_millis_f64(v);
        let mut p = Progress::new(ms(0.0), [0, 0], 1.0);
        assert_eq!(p.check(ms(500.0), [3, 1]), None);
        // Loop 1 moved at 500 ms, loop 0 keeps moving.
        assert_eq!(p.check(ms(1400.0), [9, 1]), None);
        let (i, s) = p.check(ms(1600.0), [12, 1]).unwrap();
        assert_eq!(i, 1);
        assert!((s - 1.1).abs() < 1e-9, "{s}");
        assert_eq!(p.check(ms(1700.0), [12, 2]), None, "it came round again");
        // Both still: the one still longest is named.
        let (i, _) = p.check(ms(2800.0), [12, 2]).unwrap();
        assert_eq!(i, 0);
    }
}
