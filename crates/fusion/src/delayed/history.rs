//! Fixed-capacity ring of past filter states, for correcting a fix at its capture time.

use crate::eskf::{Filter, ImuInput};

/// The filter state after the step that used `input` (the measurement of the interval ending
/// at `filter.x.t`).
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Entry {
    pub input: ImuInput,
    pub filter: Filter,
}

/// Oldest-first ring; pushing when full drops the oldest. Allocates once, in `new`.
#[derive(Clone, Debug)]
pub struct History {
    buf: Vec<Entry>,
    cap: usize,
    head: usize,
}

impl History {
    pub fn new(cap: usize) -> Self {
        History {
            buf: Vec::with_capacity(cap.max(1)),
            cap: cap.max(1),
            head: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.buf.len()
    }

    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }

    pub fn clear(&mut self) {
        self.buf.clear();
        self.head = 0;
    }

    pub fn push(&mut self, e: Entry) {
        if self.buf.len() < self.cap {
            self.buf.push(e);
        } else {
            self.buf[self.head] = e;
            self.head = (self.head + 1) % self.cap;
        }
    }

    /// The i-th entry, oldest first.
    pub fn get(&self, i: usize) -> &Entry {
        &self.buf[(self.head + i) % self.buf.len()]
    }

    pub fn get_mut(&mut self, i: usize) -> &mut Entry {
        let n = self.buf.len();
        &mut self.buf[(self.head + i) % n]
    }

    /// Index of the newest entry with time <= t (None if t is older than every entry).
    pub fn index_at_or_before(&self, t: maploc_geom::MonoTime) -> Option<usize> {
        let n = self.buf.len();
        if n == 0 || self.get(0).filter.x.t > t {
            return None;
        }
        // Binary search over the logical (time-sorted) order.
        let (mut lo, mut hi) = (0usize, n - 1);
        while lo < hi {
            let mid = (lo + hi).div_ceil(2);
            if self.get(mid).filter.x.t <= t {
                lo = mid;
            } else {
                hi = mid - 1;
            }
        }
        Some(lo)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eskf::{Cov18, Nominal};
    use maploc_geom::MonoTime;
    use nalgebra::{UnitQuaternion, Vector3};

    fn entry(t: i64) -> Entry {
        Entry {
            input: ImuInput {
                accel: Vector3::zeros(),
                gyro: Vector3::zeros(),
            },
            filter: Filter {
                x: Nominal {
                    t: MonoTime(t),
                    p: Vector3::zeros(),
                    v: Vector3::zeros(),
                    q: UnitQuaternion::identity(),
                    ba: Vector3::zeros(),
                    bg: Vector3::zeros(),
                    g: Vector3::zeros(),
                },
                p: Cov18::zeros(),
            },
        }
    }

    #[test]
    fn ring_keeps_the_newest_and_finds_by_time() {
        let mut h = History::new(4);
        for t in 1..=6 {
            h.push(entry(t * 10));
        }
        assert_eq!(h.len(), 4);
        assert_eq!(h.get(0).filter.x.t, MonoTime(30));
        assert_eq!(h.get(3).filter.x.t, MonoTime(60));
        assert_eq!(h.index_at_or_before(MonoTime(29)), None);
        assert_eq!(h.index_at_or_before(MonoTime(30)), Some(0));
        assert_eq!(h.index_at_or_before(MonoTime(45)), Some(1));
        assert_eq!(h.index_at_or_before(MonoTime(1000)), Some(3));
    }
}
