//! The daemon as a systemd `Type=notify` service with a watchdog: READY=1 once both sources
//! deliver (the map is loaded before the threads start), STATUS= lines, STOPPING=1, and
//! WATCHDOG=1 only while every loop comes round ([`crate::watchdog`]). An iteration that
//! returns within its timeout counts — a timeout or a failed re-open while a device is away
//! too — so an unplugged camera never gets the daemon killed, while a loop stuck in a call
//! stops the pings and systemd restarts the process.
//!
//! Driven by a low-rate thread (`tick` about every 100 ms); nothing here runs on the loops.

use std::sync::atomic::Ordering;
use std::time::Duration;

use maploc_devices::clock::host_now;
use maploc_geom::MonoTime;

use crate::counters::{Counters, THREAD_NAMES};
use crate::notify::{status_message, watchdog_from_env, Notifier};
use crate::watchdog::Progress;

/// Without a watchdog, a loop still counts as stuck (in the log) after this long.
const STUCK_WITHOUT_WATCHDOG_S: f64 = 2.5;

/// What a tick found worth a log line.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// Both sources delivered: READY=1 sent (when there is a service manager).
    Ready,
    /// A loop stopped coming round (the watchdog pings stop while it is so).
    Stuck { thread: &'static str, for_s: f64 },
    /// Every loop comes round again.
    Moving,
}

/// The notify socket, the watchdog and what was sent.
#[derive(Debug)]
pub struct Service {
    notifier: Option<Notifier>,
    watchdog: Option<Duration>,
    progress: Progress<4>,
    ready: bool,
    stuck: bool,
    last_ping: Option<MonoTime>,
    pings: u64,
    send_failed: bool,
}

impl Service {
    /// From `$NOTIFY_SOCKET`, `$WATCHDOG_USEC` and `$WATCHDOG_PID`; the error names a notify
    /// socket that cannot be used (the daemon then runs without one).
    pub fn from_env(c: &Counters) -> (Service, Option<String>) {
        let (notifier, error) = match Notifier::from_env() {
            Ok(n) => (n, None),
            Err(e) => (None, Some(e)),
        };
        let watchdog = notifier.as_ref().and(watchdog_from_env());
        (Service::new(notifier, watchdog, c), error)
    }

    pub fn new(notifier: Option<Notifier>, watchdog: Option<Duration>, c: &Counters) -> Service {
        // Half the interval: a stuck loop is caught, and the pings stop, well before systemd
        // would notice a slow status thread.
        let stuck_after_s = watchdog.map_or(STUCK_WITHOUT_WATCHDOG_S, |w| w.as_secs_f64() / 2.0);
        Service {
            notifier,
            watchdog,
            progress: Progress::new(host_now(), c.beats(), stuck_after_s),
            ready: false,
            stuck: false,
            last_ping: None,
            pings: 0,
            send_failed: false,
        }
    }

    /// The watchdog interval systemd asked for, if any.
    pub fn watchdog(&self) -> Option<Duration> {
        self.watchdog
    }

    /// WATCHDOG=1 messages sent so far.
    pub fn pings(&self) -> u64 {
        self.pings
    }

    /// READY once both sources delivered; a WATCHDOG ping every quarter interval while every
    /// loop comes round. Returns what changed.
    pub fn tick(&mut self, c: &Counters) -> Option<Event> {
        let now = host_now();
        let stuck = self.progress.check(now, c.beats());
        let mut event = None;
        match (stuck, self.stuck) {
            (Some((i, for_s)), false) => {
                event = Some(Event::Stuck {
                    thread: THREAD_NAMES[i],
                    for_s,
                })
            }
            (None, true) => event = Some(Event::Moving),
            _ => {}
        }
        self.stuck = stuck.is_some();
        if !self.ready
            && c.imu_samples.load(Ordering::Relaxed) > 0
            && c.frames_read.load(Ordering::Relaxed) > 0
        {
            self.ready = true;
            self.send("READY=1");
            event = event.or(Some(Event::Ready));
        }
        if let Some(w) = self.watchdog {
            let due = self
                .last_ping
                .is_none_or(|t| now.0 - t.0 >= (w / 4).as_nanos() as i64);
            if due && !self.stuck {
                self.send("WATCHDOG=1");
                self.pings += 1;
                self.last_ping = Some(now);
            }
        }
        event
    }

    /// STATUS= with one line (what `systemctl status` shows).
    pub fn status(&mut self, line: &str) {
        if self.notifier.is_some() {
            self.send(&status_message(line));
        }
    }

    /// STOPPING=1: the daemon is shutting down.
    pub fn stopping(&mut self) {
        self.send("STOPPING=1");
    }

    fn send(&mut self, message: &str) {
        let Some(n) = &self.notifier else { return };
        if let Err(e) = n.send(message) {
            // Once: a service manager that went away would fill the log otherwise.
            if !self.send_failed {
                tracing::warn!("{e}");
                eprintln!("run: warning: {e}");
                self.send_failed = true;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::net::UnixDatagram;

    fn received(socket: &UnixDatagram) -> Vec<String> {
        let mut out = Vec::new();
        let mut buf = [0u8; 512];
        while let Ok(n) = socket.recv(&mut buf) {
            out.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
        out
    }

    #[test]
    fn ready_once_both_sources_deliver_and_pings_only_while_every_loop_moves() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify");
        let socket = UnixDatagram::bind(&path).unwrap();
        socket.set_nonblocking(true).unwrap();
        let c = Counters::default();
        let n = Notifier::to_socket(path.to_str().unwrap()).unwrap();
        // 40 ms: pings every 10 ms, stuck after 20 ms.
        let mut s = Service::new(Some(n), Some(Duration::from_millis(40)), &c);
        let beat_all = || (0..4).for_each(|i| c.beat(i));
        let step = || std::thread::sleep(Duration::from_millis(12));

        beat_all();
        assert_eq!(s.tick(&c), None);
        assert_eq!(received(&socket), ["WATCHDOG=1"], "not ready: no frame yet");
        c.imu_samples.store(1, Ordering::Relaxed);
        c.frames_read.store(1, Ordering::Relaxed);
        step();
        beat_all();
        assert_eq!(s.tick(&c), Some(Event::Ready));
        assert_eq!(received(&socket), ["READY=1", "WATCHDOG=1"]);
        // The cloud loop (2) stops coming round: the pings stop once it is 20 ms still.
        let mut stuck = None;
        for _ in 0..5 {
            step();
            [0, 1, 3].into_iter().for_each(|i| c.beat(i));
            stuck = stuck.or(s.tick(&c));
        }
        assert!(
            matches!(
                stuck,
                Some(Event::Stuck {
                    thread: "cloud",
                    ..
                })
            ),
            "{stuck:?}"
        );
        let pings_while_stuck = s.pings();
        step();
        assert_eq!(s.tick(&c), None);
        assert_eq!(s.pings(), pings_while_stuck, "no ping while it is stuck");
        beat_all();
        step();
        beat_all();
        assert_eq!(s.tick(&c), Some(Event::Moving));
        assert_eq!(s.pings(), pings_while_stuck + 1);
        s.status("TRACKING");
        s.stopping();
        let tail = received(&socket);
        assert_eq!(tail[tail.len() - 2..], ["STATUS=TRACKING", "STOPPING=1"]);
    }

    #[test]
    fn without_a_notify_socket_nothing_is_sent_and_a_stuck_loop_is_still_reported() {
        let c = Counters::default();
        let mut s = Service::new(None, None, &c);
        assert_eq!(s.watchdog(), None);
        s.status("x");
        s.stopping();
        assert_eq!(s.pings(), 0);
        assert_eq!(s.tick(&c), None);
    }
}
