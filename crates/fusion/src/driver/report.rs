//! What a run reports: per-frame logs, time in each state, fix counters, stage timings and
//! the ESKF's final biases (summary.json is this, serialized).

use serde::Serialize;

use maploc_geom::MonoTime;

use super::events::Job;
use crate::imu_side::FixStats;
use crate::types::{Correction, FixOutcome, PoseEstimate, TrackingState, Verdict};

/// Running min / max / mean of a duration in nanoseconds.
#[derive(Copy, Clone, Debug, Default, PartialEq, Serialize)]
pub struct Timing {
    pub count: u64,
    pub total_ns: u64,
    pub min_ns: u64,
    pub max_ns: u64,
}

impl Timing {
    pub fn add(&mut self, ns: u64) {
        if self.count == 0 || ns < self.min_ns {
            self.min_ns = ns;
        }
        self.max_ns = self.max_ns.max(ns);
        self.total_ns += ns;
        self.count += 1;
    }

    pub fn mean_ns(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.total_ns as f64 / self.count as f64
        }
    }
}

/// Per-stage timings.
#[derive(Copy, Clone, Debug, Default, PartialEq, Serialize)]
pub struct Timings {
    pub imu_step: Timing,
    /// NaN removal + filter chain + CAM -> IMU.
    pub frame_prepare: Timing,
    /// Registration (all starts) + gates.
    pub frame_register: Timing,
    pub frame_apply: Timing,
    pub frame_total: Timing,
}

/// What happened to one frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameLog {
    pub index: usize,
    /// Capture time (IMU clock), seconds.
    pub t_capture_s: f64,
    /// When the correction was applied, seconds.
    pub t_applied_s: f64,
    /// Serialized as `accepted`, `partial`, `reacquired` or `rejected:<reason key>`.
    pub verdict: Verdict,
    pub state: TrackingState,
    pub nis: Option<f64>,
    pub acquisition: bool,
    pub starts: u32,
    pub points_raw: usize,
    pub points_filtered: usize,
    pub iterations: Option<u32>,
    pub fitness: Option<f64>,
    pub inlier_ratio: Option<f64>,
    pub inlier_rmse: Option<f64>,
    pub degenerate_dims: u8,
    pub weakest_direction: Option<[f64; 6]>,
    /// 1-sigma of the fix along its weakest direction (metres, rotation scaled by 1 m).
    pub weakest_sigma: Option<f64>,
    /// How far the registration moved from its initial guess (the prediction while
    /// tracking): translation, metres, and rotation, degrees.
    pub moved_m: Option<f64>,
    pub moved_deg: Option<f64>,
    /// Where registration started and where it landed, `t_map_imu` as TUM's
    /// `tx ty tz qx qy qz qw`: what a user tuning on a replay compares with the truth.
    pub initial_t_map_imu: [f64; 7],
    pub registered_t_map_imu: Option<[f64; 7]>,
    /// The estimate at capture time once this frame's correction was applied (the
    /// prediction when it was refused): what the localizer concluded about the frame. The
    /// live output between frames is the prediction from it, so the two differ by how well
    /// the IMU's motion matches the map's from one frame to the next.
    pub filtered_t_map_imu: [f64; 7],
    /// Wall time of prepare + register for this frame, ms.
    pub processing_ms: f64,
}

/// Progress report, every ~1 % of IMU samples.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Progress {
    pub imu_done: usize,
    pub imu_total: usize,
    pub frames_done: usize,
    pub sequence_time_s: f64,
    pub state: TrackingState,
}

/// Result of a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunResult {
    #[serde(skip)]
    pub estimates: Vec<PoseEstimate>,
    pub frames: Vec<FrameLog>,
    pub frames_total: usize,
    /// Frames replaced in the busy slot by a newer one, or left after the last IMU sample.
    pub frames_dropped: usize,
    pub seconds_tracking: f64,
    pub seconds_degraded: f64,
    pub seconds_lost: f64,
    pub stats: FixStats,
    pub timings: Timings,
    /// The ESKF's bias and gravity estimates after the last sample (`None` in thesis mode).
    pub final_state: Option<FinalState>,
}

/// What the ESKF learnt about the IMU by the end of a run: biases to carry into a
/// calibration, and gravity in MAP (the map's tilt).
#[derive(Copy, Clone, Debug, PartialEq, Serialize)]
pub struct FinalState {
    /// Accelerometer bias, IMU axes, m/s^2.
    pub accel_bias: [f64; 3],
    /// Gyro bias, IMU axes, rad/s.
    pub gyro_bias: [f64; 3],
    /// Gravity in MAP, m/s^2.
    pub gravity_map: [f64; 3],
}

impl RunResult {
    /// Nothing run yet, with room for `imu` estimates and `frames` frame logs.
    pub(super) fn empty(imu: usize, frames: usize) -> Self {
        RunResult {
            estimates: Vec::with_capacity(imu),
            frames: Vec::with_capacity(frames),
            frames_total: frames,
            frames_dropped: 0,
            seconds_tracking: 0.0,
            seconds_degraded: 0.0,
            seconds_lost: 0.0,
            stats: FixStats::default(),
            timings: Timings::default(),
            final_state: None,
        }
    }

    pub fn frames_accepted(&self) -> usize {
        self.frames
            .iter()
            .filter(|f| f.verdict.is_accepted())
            .count()
    }
    pub fn frames_rejected(&self) -> usize {
        self.frames.len() - self.frames_accepted()
    }
    /// Estimate samples in LOST.
    pub fn lost_samples(&self) -> usize {
        self.estimates
            .iter()
            .filter(|e| e.state == TrackingState::Lost)
            .count()
    }

    /// After `from` (e.g. a kidnap): the stamp of the first LOST estimate, and of the first
    /// TRACKING one after it (`None` for what never happened).
    pub fn lost_then_tracking(&self, from: MonoTime) -> (Option<MonoTime>, Option<MonoTime>) {
        let mut after = self.estimates.iter().filter(|e| e.t >= from);
        let lost = after.find(|e| e.state == TrackingState::Lost).map(|e| e.t);
        let back = lost.and_then(|_| {
            after
                .find(|e| e.state == TrackingState::Tracking)
                .map(|e| e.t)
        });
        (lost, back)
    }
}

impl FrameLog {
    /// The log of `job`'s frame, whose `correction` had `outcome` (its verdict and the IMU
    /// side's state after it); `filtered`: the estimate at its capture time after it was
    /// applied; `processing_ns`: wall time of prepare + register.
    pub fn new(
        job: &Job,
        correction: &Correction,
        outcome: FixOutcome,
        filtered: &maploc_geom::Pose,
        processing_ns: u64,
    ) -> Self {
        let FixOutcome { verdict, state } = outcome;
        let c = correction;
        let r = c.registration.as_ref();
        FrameLog {
            index: job.index,
            t_capture_s: c.t_capture.as_secs_f64(),
            t_applied_s: job.due.as_secs_f64(),
            verdict,
            state,
            nis: verdict.nis(),
            acquisition: c.acquisition,
            starts: c.starts,
            points_raw: c.points_raw,
            points_filtered: c.points_filtered,
            iterations: r.map(|r| r.iterations),
            fitness: r.map(|r| r.fitness),
            inlier_ratio: r.map(|r| r.inlier_ratio),
            inlier_rmse: r.map(|r| r.inlier_rmse),
            degenerate_dims: c.measurement.map(|m| m.degenerate_dims).unwrap_or(0),
            weakest_direction: c.measurement.map(|m| m.weakest_direction),
            weakest_sigma: c.measurement.map(|m| {
                let w = nalgebra::Vector6::from_column_slice(&m.weakest_direction);
                (w.transpose() * m.covariance * w)[(0, 0)].max(0.0).sqrt()
            }),
            moved_m: r
                .map(|r| (r.transform.translation.vector - c.initial.translation.vector).norm()),
            moved_deg: r.map(|r| {
                r.transform
                    .rotation
                    .angle_to(&c.initial.rotation)
                    .to_degrees()
            }),
            initial_t_map_imu: tum_pose(&c.initial),
            registered_t_map_imu: r.map(|r| tum_pose(&r.transform)),
            filtered_t_map_imu: tum_pose(filtered),
            processing_ms: processing_ns as f64 * 1e-6,
        }
    }
}

fn tum_pose(p: &maploc_geom::Pose) -> [f64; 7] {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    [t.x, t.y, t.z, q.i, q.j, q.k, q.w]
}

/// A pose the frame log holds in TUM's order, `tx ty tz qx qy qz qw`.
pub fn pose_from_tum(v: &[f64; 7]) -> maploc_geom::Pose {
    let [x, y, z, qx, qy, qz, qw] = *v;
    maploc_geom::Pose::from_parts(
        nalgebra::Translation3::new(x, y, z),
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(qw, qx, qy, qz)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::{Covariance6, Pose};
    use nalgebra::Vector3;

    fn run_with_states(states: &[TrackingState]) -> RunResult {
        let mut r = RunResult::empty(states.len(), 0);
        r.estimates
            .extend(states.iter().enumerate().map(|(i, &state)| PoseEstimate {
                t: MonoTime::from_millis_f64(i as f64),
                t_map_imu: Pose::identity(),
                velocity_map: Vector3::zeros(),
                covariance: Covariance6::identity(),
                velocity_covariance_map: None,
                state,
                anchored: true,
                quality: 1.0,
            }));
        r
    }

    #[test]
    fn lost_then_tracking_after_a_time() {
        use TrackingState::*;
        let ms = MonoTime::from_millis_f64;
        // LOST at 1 ms is before `from`; the one counted is at 4 ms, TRACKING again at 6 ms.
        let r = run_with_states(&[Tracking, Lost, Tracking, Tracking, Lost, Degraded, Tracking]);
        assert_eq!(
            r.lost_then_tracking(ms(2.0)),
            (Some(ms(4.0)), Some(ms(6.0)))
        );
        // Never back, and never lost.
        let r = run_with_states(&[Tracking, Lost, Lost]);
        assert_eq!(r.lost_then_tracking(ms(0.0)), (Some(ms(1.0)), None));
        let r = run_with_states(&[Tracking, Degraded, Tracking]);
        assert_eq!(r.lost_then_tracking(ms(0.0)), (None, None));
    }
}
