//! Scripted device faults for the paced sources, to rehearse without hardware what the daemon
//! does when a device goes away or hangs (`maploc run --fault unplug:camera:2:1.5`):
//!
//! - **unplug**: when the source's clock reaches the fault's start, the device is gone: every
//!   read fails with `Disconnected`, and so does every re-open until the clock reaches its end,
//!   as a real device behaves. The samples or frames recorded until the re-open are lost. The daemon
//!   wraps the source in the same [`maploc_devices::reconnect::Reconnecting`] as the devices,
//!   so the re-open path is the one a real unplug takes.
//! - **stall**: one read blocks for the fault's length, ignoring its timeout (a hung driver);
//!   the items recorded meanwhile are lost. This is what the watchdog must catch.
//!
//! Times are seconds of the recording from where playback starts (the source's clock).

use std::time::Duration;

use maploc_devices::clock::host_now;
use maploc_devices::{DepthSource, ImuSource, Reopen, SourceError};
use maploc_geom::{DepthFrame, ImuSample, MonoTime};

use crate::paced::Paced;

/// What goes wrong.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum FaultKind {
    Unplug,
    Stall,
}

/// Which device.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum FaultDevice {
    Imu,
    Camera,
}

/// One scripted fault: `KIND:DEVICE:AT:FOR`, seconds.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Fault {
    pub kind: FaultKind,
    pub device: FaultDevice,
    /// Start, seconds of the recording from where playback starts.
    pub at_s: f64,
    /// Length, seconds.
    pub for_s: f64,
}

const SPEC: &str = "expected KIND:DEVICE:AT:FOR (e.g. unplug:camera:2:1.5) with KIND unplug or \
                    stall, DEVICE imu or camera, AT and FOR seconds of the recording";

impl std::str::FromStr for Fault {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let parts: Vec<&str> = s.split(':').collect();
        let [kind, device, at, length] = parts[..] else {
            return Err(format!("--fault {s}: {SPEC}"));
        };
        let kind = match kind {
            "unplug" => FaultKind::Unplug,
            "stall" => FaultKind::Stall,
            _ => return Err(format!("--fault {s}: unknown kind {kind:?}; {SPEC}")),
        };
        let device = match device {
            "imu" => FaultDevice::Imu,
            "camera" => FaultDevice::Camera,
            _ => return Err(format!("--fault {s}: unknown device {device:?}; {SPEC}")),
        };
        let seconds = |v: &str, what: &str| match v.parse::<f64>() {
            Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
            _ => Err(format!(
                "--fault {s}: {what} {v:?} is not zero or positive seconds; {SPEC}"
            )),
        };
        let at_s = seconds(at, "AT")?;
        let for_s = seconds(length, "FOR")?;
        if for_s == 0.0 {
            return Err(format!("--fault {s}: FOR must be more than 0 s"));
        }
        Ok(Fault {
            kind,
            device,
            at_s,
            for_s,
        })
    }
}

impl std::fmt::Display for Fault {
    /// As the flag takes it.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kind = match self.kind {
            FaultKind::Unplug => "unplug",
            FaultKind::Stall => "stall",
        };
        let device = match self.device {
            FaultDevice::Imu => "imu",
            FaultDevice::Camera => "camera",
        };
        write!(f, "{kind}:{device}:{}:{}", self.at_s, self.for_s)
    }
}

/// One fault on the recording's clock.
#[derive(Copy, Clone, Debug)]
struct Window {
    kind: FaultKind,
    from: MonoTime,
    until: MonoTime,
    done: bool,
}

/// A paced source with scripted faults (none: it passes everything through unchanged).
pub struct Faulty<S> {
    inner: S,
    windows: Vec<Window>,
    /// Unplugged: the recording time it comes back at, until a re-open after it.
    away_until: Option<MonoTime>,
}

impl<S: Paced> Faulty<S> {
    /// The faults of `device` among `faults`, on `inner`'s clock.
    pub fn new(inner: S, faults: &[Fault], device: FaultDevice) -> Self {
        let t0 = inner.pacer().t0;
        let at = |s: f64| MonoTime(t0.0 + (s * 1e9).round() as i64);
        let mut windows: Vec<Window> = faults
            .iter()
            .filter(|f| f.device == device)
            .map(|f| Window {
                kind: f.kind,
                from: at(f.at_s),
                until: at(f.at_s + f.for_s),
                done: false,
            })
            .collect();
        windows.sort_by_key(|w| w.from);
        Faulty {
            inner,
            windows,
            away_until: None,
        }
    }

    pub fn inner(&self) -> &S {
        &self.inner
    }

    fn gone(&self, name: &str, until: MonoTime) -> SourceError {
        let back_s = until.secs_since(self.inner.pacer().t0);
        SourceError::Disconnected {
            device: name.to_owned(),
            detail: format!("unplugged (scripted fault, back at {back_s:.3} s of the recording)"),
        }
    }

    /// Plays the faults due before the next item: `Ok` when it may be read.
    fn before_read(&mut self, name: &str, timeout: Duration) -> Result<(), SourceError> {
        if let Some(until) = self.away_until {
            return Err(self.gone(name, until));
        }
        let Some(next) = self.inner.next_time() else {
            return Ok(());
        };
        let pacer = self.inner.pacer();
        let Some(w) = self.windows.iter_mut().find(|w| !w.done && w.from <= next) else {
            return Ok(());
        };
        if w.until <= next {
            // Already over where playback is (a start after it).
            w.done = true;
            return Ok(());
        }
        if !pacer.wait(w.from, timeout) {
            return Err(SourceError::Timeout {
                device: name.to_owned(),
                timeout,
            });
        }
        w.done = true;
        let (kind, until) = (w.kind, w.until);
        match kind {
            FaultKind::Unplug => {
                self.away_until = Some(until);
                Err(self.gone(name, until))
            }
            FaultKind::Stall => {
                // The point of the fault: this call overruns its timeout.
                let left = pacer.release(until).0 - host_now().0;
                if left > 0 {
                    std::thread::sleep(Duration::from_nanos(left as u64));
                }
                self.inner.skip_before(until);
                Ok(())
            }
        }
    }
}

impl<S: Paced> Reopen for Faulty<S> {
    fn reopen(&mut self) -> Result<(), SourceError> {
        let Some(until) = self.away_until else {
            return Ok(());
        };
        if host_now() < self.inner.pacer().release(until) {
            return Err(SourceError::Disconnected {
                device: "scripted fault".to_owned(),
                detail: "still unplugged".to_owned(),
            });
        }
        self.away_until = None;
        // Nothing was captured while it was closed, whether the device was back or not.
        let now = self.inner.pacer().recording_time(host_now());
        self.inner.skip_before(until.max(now));
        Ok(())
    }
}

impl<S: ImuSource + Paced> ImuSource for Faulty<S> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn next_sample(&mut self, timeout: Duration) -> Result<ImuSample, SourceError> {
        if !self.windows.is_empty() {
            let name = self.inner.name().to_owned();
            self.before_read(&name, timeout)?;
        }
        self.inner.next_sample(timeout)
    }
}

impl<S: DepthSource + Paced> DepthSource for Faulty<S> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn next_frame(&mut self, timeout: Duration, frame: &mut DepthFrame) -> Result<(), SourceError> {
        if !self.windows.is_empty() {
            let name = self.inner.name().to_owned();
            self.before_read(&name, timeout)?;
        }
        self.inner.next_frame(timeout, frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paced::{PacedImu, Pacer};
    use nalgebra::Vector3;

    fn sample(ms: i64) -> ImuSample {
        ImuSample {
            t: MonoTime(ms * 1_000_000),
            accel: Vector3::zeros(),
            gyro: Vector3::zeros(),
            mag: None,
        }
    }

    /// Samples every 5 ms from recording time 1000 ms, released from now at speed 1.
    fn paced(n: i64) -> PacedImu {
        let samples = (0..n).map(|i| sample(1000 + 5 * i)).collect();
        let pacer = Pacer::starting_in(Duration::ZERO, MonoTime(1_000_000_000), 1.0);
        PacedImu::new("imu", samples, pacer)
    }

    fn fault(s: &str) -> Fault {
        s.parse().unwrap()
    }

    #[test]
    fn specs_parse_and_bad_ones_say_what_is_wrong() {
        assert_eq!(
            fault("unplug:camera:2:1.5"),
            Fault {
                kind: FaultKind::Unplug,
                device: FaultDevice::Camera,
                at_s: 2.0,
                for_s: 1.5
            }
        );
        assert_eq!(fault("stall:imu:0.5:3").kind, FaultKind::Stall);
        assert_eq!(fault("stall:imu:0.5:3").to_string(), "stall:imu:0.5:3");
        for (bad, says) in [
            ("unplug:camera:2", "expected KIND:DEVICE:AT:FOR"),
            ("melt:camera:2:1", "unknown kind \"melt\""),
            ("unplug:gps:2:1", "unknown device \"gps\""),
            ("unplug:imu:-1:1", "AT \"-1\""),
            ("unplug:imu:1:x", "FOR \"x\""),
            ("unplug:imu:1:0", "FOR must be more than 0 s"),
        ] {
            let e = bad.parse::<Fault>().unwrap_err();
            assert!(e.contains(says) && e.contains(bad), "{bad}: {e}");
        }
    }

    #[test]
    fn an_unplug_loses_the_samples_in_it_and_reopens_only_once_it_is_over() {
        // Away from 20 ms to 60 ms of the recording.
        let mut s = Faulty::new(
            paced(40),
            &[fault("unplug:imu:0.02:0.04")],
            FaultDevice::Imu,
        );
        let wait = Duration::from_millis(200);
        let mut got = Vec::new();
        let gone = loop {
            match s.next_sample(wait) {
                Ok(x) => got.push(x),
                Err(e) => break e,
            }
        };
        assert!(matches!(gone, SourceError::Disconnected { .. }), "{gone}");
        assert_eq!(got.len(), 4, "samples at 0, 5, 10, 15 ms");
        assert!(s.next_sample(wait).is_err(), "still gone until re-opened");
        // A re-open before the end fails, as a device that is not back.
        let t_back = s.inner().pacer().release(MonoTime(1_060_000_000));
        if host_now() < t_back {
            assert!(s.reopen().is_err());
        }
        while host_now() < t_back {
            std::thread::sleep(Duration::from_millis(2));
        }
        std::thread::sleep(Duration::from_millis(12));
        s.reopen().unwrap();
        let next = s.next_sample(wait).unwrap();
        let pacer = s.inner().pacer();
        let opened = pacer.recording_time(host_now()).0;
        let first = next.t.0 - pacer.start.0 + pacer.t0.0;
        assert!(
            first >= 1_070_000_000 && first - opened <= 5_000_000,
            "from the re-open on (10 ms after the return), not from the return: {first} ns"
        );
    }

    #[test]
    fn a_stall_overruns_the_timeout_once_and_loses_what_it_blocked_over() {
        let mut s = Faulty::new(paced(40), &[fault("stall:imu:0.01:0.05")], FaultDevice::Imu);
        let wait = Duration::from_millis(5);
        let mut stamps = Vec::new();
        let mut longest = Duration::ZERO;
        while stamps.len() < 6 {
            let before = std::time::Instant::now();
            if let Ok(x) = s.next_sample(wait) {
                stamps.push(x.t);
            }
            longest = longest.max(before.elapsed());
        }
        assert!(longest >= Duration::from_millis(40), "blocked {longest:?}");
        let rec = |x: MonoTime| (x.0 - s.inner().pacer().start.0) / 1_000_000;
        let ms: Vec<i64> = stamps.iter().map(|&x| rec(x)).collect();
        assert_eq!(ms, [0, 5, 60, 65, 70, 75]);
    }

    #[test]
    fn faults_of_the_other_device_and_past_faults_change_nothing() {
        let mut s = Faulty::new(paced(5), &[fault("unplug:camera:0:1")], FaultDevice::Imu);
        for _ in 0..5 {
            s.next_sample(Duration::from_millis(50)).unwrap();
        }
        assert!(matches!(
            s.next_sample(Duration::from_millis(50)),
            Err(SourceError::Ended { .. })
        ));
        let mut inner = paced(10);
        inner.skip_before(MonoTime(1_030_000_000));
        let mut s = Faulty::new(inner, &[fault("unplug:imu:0:0.02")], FaultDevice::Imu);
        assert!(s.next_sample(Duration::from_millis(50)).is_ok());
    }
}
