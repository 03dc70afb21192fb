//! Sources that replay recorded data: a [`Sequence`]'s IMU records, its organized clouds as
//! depth frames, or a list of depth frames. Always built (no device needed).

use std::time::Duration;

use maploc_geom::{CloudFrame, DepthFrame, ImuSample, Intrinsics, Sequence};

use crate::error::SourceError;
use crate::source::{DepthSource, ImuSource};

/// Replays IMU samples in order; `Ended` after the last.
#[derive(Clone, Debug)]
pub struct ImuReplay {
    name: String,
    samples: Vec<ImuSample>,
    next: usize,
}

impl ImuReplay {
    pub fn new(name: &str, samples: Vec<ImuSample>) -> Self {
        ImuReplay {
            name: name.to_string(),
            samples,
            next: 0,
        }
    }

    /// The sequence's IMU records (their samples; the stored orientation is not replayed).
    pub fn from_sequence(name: &str, seq: &Sequence) -> Self {
        ImuReplay::new(name, seq.imu.iter().map(|r| r.sample).collect())
    }
}

impl ImuSource for ImuReplay {
    fn name(&self) -> &str {
        &self.name
    }

    fn next_sample(&mut self, _timeout: Duration) -> Result<ImuSample, SourceError> {
        let s = self
            .samples
            .get(self.next)
            .copied()
            .ok_or(SourceError::Ended {
                device: self.name.clone(),
            })?;
        self.next += 1;
        Ok(s)
    }
}

/// Replays depth frames, copying each into the caller's buffer.
#[derive(Clone, Debug)]
pub struct DepthReplay {
    name: String,
    frames: Vec<DepthFrame>,
    next: usize,
}

impl DepthReplay {
    pub fn new(name: &str, frames: Vec<DepthFrame>) -> Self {
        DepthReplay {
            name: name.to_string(),
            frames,
            next: 0,
        }
    }
}

impl DepthSource for DepthReplay {
    fn name(&self) -> &str {
        &self.name
    }

    fn next_frame(
        &mut self,
        _timeout: Duration,
        frame: &mut DepthFrame,
    ) -> Result<(), SourceError> {
        let f = self.frames.get(self.next).ok_or(SourceError::Ended {
            device: self.name.clone(),
        })?;
        self.next += 1;
        frame.t = f.t;
        frame.width = f.width;
        frame.height = f.height;
        frame.data.clear();
        frame.data.extend_from_slice(&f.data);
        frame.scale_m = f.scale_m;
        frame.intrinsics = f.intrinsics;
        Ok(())
    }
}

/// Replays a sequence's organized CAM-frame clouds as depth images: pixel (u, v) holds the
/// point's z in units of `scale_m` (0 where the point is NaN or out of the u16 range).
/// `intrinsics` are the camera's (a cloud does not carry them).
#[derive(Clone, Debug)]
pub struct SequenceDepthReplay {
    name: String,
    frames: Vec<CloudFrame>,
    next: usize,
    intrinsics: Intrinsics,
    scale_m: f32,
}

impl SequenceDepthReplay {
    pub fn new(name: &str, seq: &Sequence, intrinsics: Intrinsics, scale_m: f32) -> Self {
        SequenceDepthReplay {
            name: name.to_string(),
            frames: seq.frames.clone(),
            next: 0,
            intrinsics,
            scale_m,
        }
    }
}

impl DepthSource for SequenceDepthReplay {
    fn name(&self) -> &str {
        &self.name
    }

    fn next_frame(
        &mut self,
        _timeout: Duration,
        frame: &mut DepthFrame,
    ) -> Result<(), SourceError> {
        let k = self.next;
        let f = self.frames.get(k).ok_or(SourceError::Ended {
            device: self.name.clone(),
        })?;
        self.next += 1;
        let c = &f.cloud;
        if !c.is_organized() || c.points.len() != c.width as usize * c.height as usize {
            return Err(SourceError::device(
                &self.name,
                format!(
                    "frame {k} (t = {} ns) is not an organized cloud ({}x{}, {} points): only organized clouds replay as depth",
                    f.t.0,
                    c.width,
                    c.height,
                    c.points.len()
                ),
            ));
        }
        frame.t = f.t;
        frame.width = c.width;
        frame.height = c.height;
        frame.scale_m = self.scale_m;
        frame.intrinsics = self.intrinsics;
        frame.data.clear();
        let inv = 1.0 / self.scale_m;
        frame.data.extend(c.points.iter().map(|p| {
            let z = p.z * inv;
            if z.is_finite() && (0.5..65535.5).contains(&z) {
                z.round() as u16
            } else {
                0
            }
        }));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::{ImuRecord, MonoTime, PointCloud};
    use nalgebra::{Point3, UnitQuaternion, Vector3};

    fn seq() -> Sequence {
        let rec = |t| ImuRecord {
            sample: ImuSample {
                t: MonoTime(t),
                accel: Vector3::new(0.0, 0.0, 9.81),
                gyro: Vector3::zeros(),
                mag: None,
            },
            orientation: UnitQuaternion::identity(),
        };
        let nan = Point3::new(f32::NAN, f32::NAN, f32::NAN);
        let pts = vec![
            Point3::new(0.0, 0.0, 1.5),
            nan,
            Point3::new(0.1, 0.0, 70.0),
            Point3::new(0.0, 0.1, 0.0026),
        ];
        Sequence {
            imu: vec![rec(0), rec(4_000_000)],
            frames: vec![
                CloudFrame {
                    t: MonoTime(33),
                    cloud: PointCloud::organized(2, 2, pts).unwrap(),
                },
                CloudFrame {
                    t: MonoTime(66),
                    cloud: PointCloud::from_points(vec![Point3::new(0.0, 0.0, 1.0); 3]),
                },
            ],
            ..Sequence::default()
        }
    }

    #[test]
    fn imu_records_replay_in_order_then_end() {
        let mut r = ImuReplay::from_sequence("seq", &seq());
        let d = Duration::from_millis(1);
        assert_eq!(r.next_sample(d).unwrap().t, MonoTime(0));
        assert_eq!(r.next_sample(d).unwrap().t, MonoTime(4_000_000));
        assert_eq!(
            r.next_sample(d),
            Err(SourceError::Ended {
                device: "seq".into()
            })
        );
    }

    #[test]
    fn organized_clouds_become_depth_and_unorganized_ones_are_refused() {
        let k = Intrinsics::xtion_vga();
        let mut r = SequenceDepthReplay::new("seq_3", &seq(), k, 0.001);
        let mut f = crate::source::FramePool::new(1, 2, 2).take().unwrap();
        r.next_frame(Duration::ZERO, &mut f).unwrap();
        // 1.5 m -> 1500; NaN -> 0; 70 m beyond u16 mm -> 0; 2.6 mm -> 3 (rounded).
        assert_eq!(f.data, vec![1500, 0, 0, 3]);
        assert_eq!(
            (f.t, f.width, f.height, f.scale_m),
            (MonoTime(33), 2, 2, 0.001)
        );
        let e = r
            .next_frame(Duration::ZERO, &mut f)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("seq_3") && e.contains("frame 1") && e.contains("organized"),
            "{e}"
        );
        assert!(matches!(
            r.next_frame(Duration::ZERO, &mut f),
            Err(SourceError::Ended { .. })
        ));
    }

    #[test]
    fn depth_frames_replay_into_the_callers_buffer() {
        let f0 = DepthFrame {
            t: MonoTime(5),
            width: 2,
            height: 1,
            data: vec![7, 8],
            scale_m: 0.0001,
            intrinsics: Intrinsics::xtion_vga(),
        };
        let mut r = DepthReplay::new("frames", vec![f0.clone()]);
        let mut buf = crate::source::FramePool::new(1, 2, 1).take().unwrap();
        r.next_frame(Duration::ZERO, &mut buf).unwrap();
        assert_eq!(buf, f0);
        assert!(matches!(
            r.next_frame(Duration::ZERO, &mut buf),
            Err(SourceError::Ended { .. })
        ));
    }
}
