//! Recorded or simulated data as live sources: each sample is released when the host clock
//! reaches its time in the recording (divided by `speed`), and stamped on the host clock, so
//! the daemon runs its threads and loops exactly as with the devices. Frames are prepared in
//! memory before the clock starts (a recording's clouds become depth images once; the
//! simulator's renderer never competes with the pinned threads).

use std::time::Duration;

use maploc_devices::clock::host_now;
use maploc_devices::replay::SequenceDepthReplay;
use maploc_devices::{DepthSource, ImuSource, SourceError};
use maploc_geom::{DepthFrame, ImuSample, Intrinsics, MonoTime, PointCloud, Sequence};

/// Maps recording time onto the host clock from a common start, for every paced source.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Pacer {
    /// Host time at which the recording's `t0` is released.
    pub start: MonoTime,
    /// The recording's first stamp.
    pub t0: MonoTime,
    /// Playback speed: 2.0 releases samples twice as fast. Stamps keep the recording's
    /// spacing (the filter must see the motion as it was), so above 1 they run ahead of the
    /// host clock.
    pub speed: f64,
}

impl Pacer {
    /// Starts the clock `lead` from now.
    pub fn starting_in(lead: Duration, t0: MonoTime, speed: f64) -> Self {
        Pacer {
            start: MonoTime(host_now().0 + lead.as_nanos() as i64),
            t0,
            speed,
        }
    }

    /// The host-clock stamp of recording time `t`.
    pub fn stamp(&self, t: MonoTime) -> MonoTime {
        MonoTime(self.start.0 + (t.0 - self.t0.0))
    }

    /// Host time at which recording time `t` is released.
    pub fn release(&self, t: MonoTime) -> MonoTime {
        MonoTime(self.start.0 + ((t.0 - self.t0.0) as f64 / self.speed).round() as i64)
    }

    /// Now on the stamps' scale: the stamp of the recording time being released now.
    pub fn stamp_now(&self) -> MonoTime {
        let since = (host_now().0 - self.start.0) as f64 * self.speed;
        MonoTime(self.start.0 + since.round() as i64)
    }

    /// The recording time released at host time `host` (the inverse of [`Pacer::release`]).
    pub fn recording_time(&self, host: MonoTime) -> MonoTime {
        MonoTime(self.t0.0 + ((host.0 - self.start.0) as f64 * self.speed).round() as i64)
    }

    /// Sleeps until `t` is released, at most `timeout`; true when it is.
    pub fn wait(&self, t: MonoTime, timeout: Duration) -> bool {
        let left = self.release(t).0 - host_now().0;
        if left <= 0 {
            return true;
        }
        let left = Duration::from_nanos(left as u64);
        std::thread::sleep(left.min(timeout));
        left <= timeout
    }
}

/// What a scripted fault ([`crate::faults`]) needs of a paced source: the recording time of
/// the next sample or frame, and a way to lose the ones that fell into an outage.
pub trait Paced {
    /// The recording time of the next item; `None` at the end.
    fn next_time(&self) -> Option<MonoTime>;
    /// Drops the items recorded before `t` (recording time).
    fn skip_before(&mut self, t: MonoTime);
    /// The clock the source releases its items on.
    fn pacer(&self) -> Pacer;
}

/// IMU samples released in real time.
pub struct PacedImu {
    name: String,
    samples: Vec<ImuSample>,
    next: usize,
    pacer: Pacer,
}

impl PacedImu {
    pub fn new(name: &str, samples: Vec<ImuSample>, pacer: Pacer) -> Self {
        PacedImu {
            name: name.to_owned(),
            samples,
            next: 0,
            pacer,
        }
    }
}

impl Paced for PacedImu {
    fn next_time(&self) -> Option<MonoTime> {
        self.samples.get(self.next).map(|s| s.t)
    }

    fn skip_before(&mut self, t: MonoTime) {
        while self.samples.get(self.next).is_some_and(|s| s.t < t) {
            self.next += 1;
        }
    }

    fn pacer(&self) -> Pacer {
        self.pacer
    }
}

impl ImuSource for PacedImu {
    fn name(&self) -> &str {
        &self.name
    }

    fn next_sample(&mut self, timeout: Duration) -> Result<ImuSample, SourceError> {
        let Some(s) = self.samples.get(self.next).copied() else {
            return Err(SourceError::Ended {
                device: self.name.clone(),
            });
        };
        if !self.pacer.wait(s.t, timeout) {
            return Err(SourceError::Timeout {
                device: self.name.clone(),
                timeout,
            });
        }
        self.next += 1;
        Ok(ImuSample {
            t: self.pacer.stamp(s.t),
            ..s
        })
    }
}

/// Depth frames released in real time, copied into the caller's buffer.
pub struct PacedDepth {
    name: String,
    frames: Vec<DepthFrame>,
    next: usize,
    pacer: Pacer,
}

impl PacedDepth {
    pub fn new(name: &str, frames: Vec<DepthFrame>, pacer: Pacer) -> Self {
        PacedDepth {
            name: name.to_owned(),
            frames,
            next: 0,
            pacer,
        }
    }
}

impl Paced for PacedDepth {
    fn next_time(&self) -> Option<MonoTime> {
        self.frames.get(self.next).map(|f| f.t)
    }

    fn skip_before(&mut self, t: MonoTime) {
        while self.frames.get(self.next).is_some_and(|f| f.t < t) {
            self.next += 1;
        }
    }

    fn pacer(&self) -> Pacer {
        self.pacer
    }
}

impl DepthSource for PacedDepth {
    fn name(&self) -> &str {
        &self.name
    }

    fn next_frame(&mut self, timeout: Duration, frame: &mut DepthFrame) -> Result<(), SourceError> {
        let Some(f) = self.frames.get(self.next) else {
            return Err(SourceError::Ended {
                device: self.name.clone(),
            });
        };
        if !self.pacer.wait(f.t, timeout) {
            return Err(SourceError::Timeout {
                device: self.name.clone(),
                timeout,
            });
        }
        self.next += 1;
        frame.t = self.pacer.stamp(f.t);
        frame.width = f.width;
        frame.height = f.height;
        frame.scale_m = f.scale_m;
        frame.intrinsics = f.intrinsics;
        frame.data.clear();
        frame.data.extend_from_slice(&f.data);
        Ok(())
    }
}

/// The pinhole intrinsics an organized CAM cloud was projected with, by least squares over
/// its valid points (`u = fx x / z + cx`, `v = fy y / z + cy`): a recorded cloud does not carry
/// them, and turning it back into depth needs the exact ones. `None` with too few points.
pub fn fit_intrinsics(cloud: &PointCloud) -> Option<Intrinsics> {
    if !cloud.is_organized() {
        return None;
    }
    let w = cloud.width as usize;
    // Sums for u ~ a (a = x / z) and v ~ b (b = y / z).
    let (mut n, mut sa, mut su, mut saa, mut sau) = (0.0f64, 0.0, 0.0, 0.0, 0.0);
    let (mut sb, mut sv, mut sbb, mut sbv) = (0.0f64, 0.0, 0.0, 0.0);
    for (i, p) in cloud.points.iter().enumerate() {
        if !(p.z.is_finite() && p.z > 0.0 && p.x.is_finite() && p.y.is_finite()) {
            continue;
        }
        let (u, v) = ((i % w) as f64, (i / w) as f64);
        let (a, b) = (f64::from(p.x / p.z), f64::from(p.y / p.z));
        n += 1.0;
        sa += a;
        su += u;
        saa += a * a;
        sau += a * u;
        sb += b;
        sv += v;
        sbb += b * b;
        sbv += b * v;
    }
    if n < 100.0 {
        return None;
    }
    let var_a = saa - sa * sa / n;
    let var_b = sbb - sb * sb / n;
    if var_a <= 1e-9 * n || var_b <= 1e-9 * n {
        return None;
    }
    let fx = (sau - sa * su / n) / var_a;
    let fy = (sbv - sb * sv / n) / var_b;
    Some(Intrinsics {
        fx,
        fy,
        cx: (su - fx * sa) / n,
        cy: (sv - fy * sb) / n,
    })
}

/// A sequence's clouds as depth frames (millimetres), ready before the clock starts.
pub fn depth_frames_of(seq: &Sequence) -> Result<Vec<DepthFrame>, String> {
    let first = seq
        .frames
        .first()
        .ok_or("the sequence has no camera frames")?;
    let intrinsics = fit_intrinsics(&first.cloud).ok_or(
        "the first camera frame is not an organized cloud with enough points to recover the \
         camera's intrinsics",
    )?;
    let mut replay = SequenceDepthReplay::new("sequence clouds", seq, intrinsics, 0.001);
    let mut out = Vec::with_capacity(seq.frames.len());
    for _ in 0..seq.frames.len() {
        let mut frame = DepthFrame {
            t: MonoTime::ZERO,
            width: 0,
            height: 0,
            data: Vec::new(),
            scale_m: 0.001,
            intrinsics,
        };
        replay
            .next_frame(Duration::ZERO, &mut frame)
            .map_err(|e| e.to_string())?;
        out.push(frame);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_cloud::projection::{project_depth, DepthRange};

    #[test]
    fn intrinsics_are_recovered_from_a_projected_frame() {
        let k = Intrinsics {
            fx: 287.1,
            fy: 285.9,
            cx: 159.3,
            cy: 121.7,
        };
        let (w, h) = (320u32, 240u32);
        let data = (0..w * h)
            .map(|i| 1000 + ((i % w) * 3 + (i / w) * 2) as u16)
            .collect();
        let frame = DepthFrame {
            t: MonoTime::ZERO,
            width: w,
            height: h,
            data,
            scale_m: 0.001,
            intrinsics: k,
        };
        let mut cloud = PointCloud::default();
        project_depth(&frame, &DepthRange::default(), &mut cloud);
        let got = fit_intrinsics(&cloud).unwrap();
        for (g, want) in [
            (got.fx, k.fx),
            (got.fy, k.fy),
            (got.cx, k.cx),
            (got.cy, k.cy),
        ] {
            assert!((g - want).abs() < 1e-3, "{got:?} vs {k:?}");
        }
        assert!(fit_intrinsics(&PointCloud::default()).is_none());
    }

    #[test]
    fn the_pacer_stamps_on_the_host_clock_and_releases_by_speed() {
        let p = Pacer {
            start: MonoTime(1_000),
            t0: MonoTime(500),
            speed: 2.0,
        };
        assert_eq!(p.stamp(MonoTime(700)), MonoTime(1_200));
        assert_eq!(p.release(MonoTime(700)), MonoTime(1_100));
        assert_eq!(p.recording_time(MonoTime(1_100)), MonoTime(700));
    }
}
