//! The seam to the registration engine.
//!
//! The localizer does not know how registration works; it needs an aligner against a map that
//! was prepared once, and the diagnostics to gate on. `maploc_register::Icp` + `MapIndex`
//! implement this through [`crate::real_engines::IcpRegistrar`]; unit tests use doubles.

use nalgebra::Matrix6;

use maploc_geom::{Covariance6, PointCloud, Pose};

use crate::error::FusionError;

/// How hard to try: multi-start runs a cheap coarse pass from many guesses, then refines.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Effort {
    /// Full registration with the configured parameters (tracking).
    Full,
    /// Full registration from a start that multi-start already chose (an engine may run it
    /// as `Full`; doubles tell them apart).
    Refine,
    /// Few iterations on a subsampled source, to rank starts.
    Coarse,
}

/// Registration outcome with the diagnostics the gates need.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Registration {
    /// Result `t_map_imu`.
    pub transform: Pose,
    pub iterations: u32,
    /// False when it stopped for too few correspondences or diverged.
    pub converged: bool,
    /// Mean squared distance of correspondences within the limit, m^2 (PCL's fitness score).
    pub fitness: f64,
    pub correspondences: usize,
    /// Fraction of source points with a correspondence within the limit.
    pub inlier_ratio: f64,
    /// RMS inlier distance, metres.
    pub inlier_rmse: f64,
    /// Information (J^T J / sigma^2) over the right perturbation, rotation then translation.
    pub information: Matrix6<f64>,
    /// Covariance over the right perturbation (the engine's estimate, before inflation).
    pub covariance: Covariance6,
}

/// Aligns a source cloud (already in IMU axes) to the prepared map from an initial
/// `t_map_imu` guess. Implementations keep their buffers between calls.
pub trait Registrar {
    fn align(
        &mut self,
        source: &PointCloud,
        initial: &Pose,
        effort: Effort,
    ) -> Result<Registration, FusionError>;

    /// Tracking: [`Effort::Full`] from a prediction the truth is well within `start_gate_m`
    /// of (as the displacement of a point 3 m away; `crate::track_gate`), so an engine with
    /// a coarse-to-fine gate may start it there. Engines without one register as `align`
    /// does.
    fn track(
        &mut self,
        source: &PointCloud,
        initial: &Pose,
        start_gate_m: f64,
    ) -> Result<Registration, FusionError> {
        let _ = start_gate_m;
        self.align(source, initial, Effort::Full)
    }
}

/// Turns an organized CAM cloud into a filtered, unorganized CAM cloud (NaN removal plus the
/// `[frame]` chain). Implemented for `maploc_cloud::filters::FilterChain`.
pub trait FrameFilter {
    fn filter(&mut self, input: &PointCloud, out: &mut PointCloud);
    /// Sizes the buffers for frames of up to `points` points (a live stream must not allocate
    /// when a frame is larger than any before). Nothing by default.
    fn reserve(&mut self, _points: usize) {}
}
