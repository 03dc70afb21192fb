//! The single-slot, latest-wins hand-off of depth frames: the reader never blocks and never
//! queues; a frame still waiting when a newer one arrives comes back to the reader (to return
//! to its pool) and counts as dropped.

use std::time::Duration;

use crossbeam_channel::{bounded, Receiver, RecvTimeoutError, Sender, TryRecvError, TrySendError};

/// Both ends of a one-element channel: the producer may take back what the consumer has not.
pub struct LatestSlot<T> {
    tx: Sender<T>,
    rx: Receiver<T>,
}

impl<T> Clone for LatestSlot<T> {
    fn clone(&self) -> Self {
        LatestSlot {
            tx: self.tx.clone(),
            rx: self.rx.clone(),
        }
    }
}

impl<T> Default for LatestSlot<T> {
    fn default() -> Self {
        let (tx, rx) = bounded(1);
        LatestSlot { tx, rx }
    }
}

impl<T> LatestSlot<T> {
    /// Puts `item` in the slot; returns the older item it displaced, if one was waiting.
    /// With one producer this never blocks: after taking the old item the slot is empty.
    pub fn offer(&self, item: T) -> Option<T> {
        match self.tx.try_send(item) {
            Ok(()) => None,
            Err(TrySendError::Full(item)) => {
                let old = self.rx.try_recv().ok();
                // Empty now unless the consumer raced us to it, which only frees it further.
                let _ = self.tx.try_send(item);
                old
            }
            // Both ends live in this struct: the channel cannot be disconnected.
            Err(TrySendError::Disconnected(_)) => None,
        }
    }

    /// The waiting item, waiting at most `timeout` for one.
    pub fn take(&self, timeout: Duration) -> Option<T> {
        match self.rx.recv_timeout(timeout) {
            Ok(item) => Some(item),
            Err(RecvTimeoutError::Timeout) | Err(RecvTimeoutError::Disconnected) => None,
        }
    }

    /// The waiting item, if any, without waiting.
    pub fn try_take(&self) -> Option<T> {
        match self.rx.try_recv() {
            Ok(item) => Some(item),
            Err(TryRecvError::Empty) | Err(TryRecvError::Disconnected) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_newer_item_displaces_the_waiting_one() {
        let slot = LatestSlot::default();
        assert_eq!(slot.offer(1), None);
        assert_eq!(slot.offer(2), Some(1));
        assert_eq!(slot.offer(3), Some(2));
        assert_eq!(slot.take(Duration::from_millis(1)), Some(3));
        assert_eq!(slot.take(Duration::from_millis(1)), None);
        assert_eq!(slot.try_take(), None);
    }

    #[test]
    fn across_threads_every_item_is_either_taken_or_returned() {
        let slot = LatestSlot::default();
        let consumer = slot.clone();
        let taken = std::thread::scope(|s| {
            let h = s.spawn(move || {
                let mut got = Vec::new();
                while let Some(v) = consumer.take(Duration::from_millis(200)) {
                    got.push(v);
                    if v == 999 {
                        break;
                    }
                }
                got
            });
            let mut returned = Vec::new();
            for v in 0..1000 {
                returned.extend(slot.offer(v));
            }
            let got = h.join().unwrap();
            (got, returned)
        });
        let (got, returned) = taken;
        let mut all: Vec<i32> = got.iter().chain(&returned).copied().collect();
        all.sort_unstable();
        assert_eq!(
            all,
            (0..1000).collect::<Vec<_>>(),
            "nothing lost, nothing twice"
        );
        assert!(got.windows(2).all(|w| w[0] < w[1]), "taken in order");
        assert_eq!(*got.last().unwrap(), 999, "the newest always arrives");
    }
}
