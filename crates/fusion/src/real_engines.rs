//! The crate's edge: the real engines behind the [`crate::registrar`] seams,
//! `maploc_cloud::FilterChain` as the [`FrameFilter`] and `maploc_register::Icp` against a
//! prepared `MapIndex` as the [`Registrar`], and the localizer built on them
//! ([`build_localizer`]) that replay, demo, bench and the daemon run. The rest of the crate
//! knows only the seams, so its tests run on doubles.

use maploc_cloud::{FilterChain, FilterChainParams};
use maploc_geom::{PointCloud, Pose};
use maploc_register::{Icp, IcpParams, MapIndex, RegisterError, StopReason};

use crate::error::FusionError;
use crate::params::Mode;
use crate::registrar::{Effort, FrameFilter, Registrar, Registration};

impl FrameFilter for FilterChain {
    fn filter(&mut self, input: &PointCloud, out: &mut PointCloud) {
        self.apply(input, out);
    }

    fn reserve(&mut self, points: usize) {
        FilterChain::reserve(self, points);
    }
}

/// ICP against a map index built once. The coarse engine (ranking multi-start's starts) runs
/// few iterations on the already subsampled source and without the ICP's poor-fit rescue:
/// the starts are its own restarts. The chosen starts are refined by the full engine, rescue
/// included: 400 points rank an alias a few decimetres off (a ghosted map's repeated
/// structure) above the right pose, and a doubtful refined fit's restarts find the right one
/// (matrix case 7, 30 cm / 20 deg off: 3 of 5 seeds right without, 5 with).
pub struct IcpRegistrar {
    map: MapIndex,
    full: Icp,
    coarse: Icp,
}

impl IcpRegistrar {
    pub fn new(map: MapIndex, params: IcpParams) -> Result<Self, RegisterError> {
        let coarse = IcpParams {
            max_iterations: params.max_iterations.min(8),
            rescue: None,
            ..params
        };
        Ok(IcpRegistrar {
            map,
            full: Icp::new(params)?,
            coarse: Icp::new(coarse)?,
        })
    }

    pub fn map(&self) -> &MapIndex {
        &self.map
    }
}

impl Registrar for IcpRegistrar {
    fn align(
        &mut self,
        source: &PointCloud,
        initial: &Pose,
        effort: Effort,
    ) -> Result<Registration, FusionError> {
        let icp = match effort {
            Effort::Full | Effort::Refine => &mut self.full,
            Effort::Coarse => &mut self.coarse,
        };
        let r = icp
            .align(&self.map, source, initial)
            .map_err(|e| FusionError::Registration(e.to_string()))?;
        Ok(registration(r))
    }

    fn track(
        &mut self,
        source: &PointCloud,
        initial: &Pose,
        start_gate_m: f64,
    ) -> Result<Registration, FusionError> {
        let r = self
            .full
            .align_near(&self.map, source, initial, start_gate_m)
            .map_err(|e| FusionError::Registration(e.to_string()))?;
        Ok(registration(r))
    }
}

fn registration(r: maploc_register::RegistrationResult) -> Registration {
    // Information per unit residual variance: J^T J / sigma^2 (the gates and the
    // measurement covariance then apply their own inflation and floor).
    let s2 = (r.inlier_rmse * r.inlier_rmse).max(1e-8);
    Registration {
        transform: r.transform,
        iterations: r.iterations,
        // Running out of iterations is not divergence (PCL calls it converged); the
        // quality gates judge the result.
        converged: !matches!(
            r.stop,
            StopReason::TooFewCorrespondences | StopReason::Diverged
        ),
        fitness: r.fitness,
        correspondences: r.correspondences,
        inlier_ratio: r.inlier_ratio,
        inlier_rmse: r.inlier_rmse,
        information: r.information / s2,
        covariance: r.covariance,
    }
}

/// The frame chain and ICP settings of a mode. Thesis mode uses the thesis' working settings
/// (design.md): frame voxel 0.05, SOR 50 / 3, no ROR, point-to-point ICP with a 1 m
/// correspondence limit, fitness epsilon 1e-6, 50 iterations.
pub fn mode_engines(
    mode: Mode,
    frame: &FilterChainParams,
    icp: &IcpParams,
) -> (FilterChainParams, IcpParams) {
    match mode {
        Mode::Eskf => (frame.clone(), *icp),
        Mode::Thesis => (
            FilterChainParams::thesis_working(),
            IcpParams {
                max_iterations: 50,
                max_correspondence_distance: Some(1.0),
                euclidean_fitness_epsilon: 1e-6,
                transformation_epsilon: 1e-8,
                ..IcpParams::pcl_point_to_point()
            },
        ),
    }
}

/// Engine settings besides the localizer's own (the `[frame]`, `[icp]`/`[map]` sections).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EngineParams {
    pub frame: FilterChainParams,
    pub icp: IcpParams,
    pub map_index: maploc_register::MapIndexParams,
}

/// The localizer with the real engines.
pub type RealLocalizer = crate::Localizer<FilterChain, IcpRegistrar>;
/// Its cloud half, as the daemon's cloud thread runs it.
pub type RealCloudSide = crate::cloud_side::CloudSide<FilterChain, IcpRegistrar>;

/// Builds the localizer for a (prepared) map and a sequence's origin and rest recording; the
/// mode picks the thesis engines or the configured ones. Errors name what is wrong.
pub fn build_localizer(
    params: &crate::LocalizerParams,
    engines: &EngineParams,
    map: &PointCloud,
    seq: &maploc_geom::Sequence,
) -> Result<RealLocalizer, FusionError> {
    // The frame chain first: a bad setting should not wait for the map to be indexed.
    let (frame, _) = mode_engines(params.mode, &engines.frame, &engines.icp);
    frame.validate().map_err(FusionError::FrameChain)?;
    let index = MapIndex::build(map, &engines.map_index).map_err(FusionError::MapIndex)?;
    build_localizer_on(params, engines, index, seq)
}

/// [`build_localizer`] on a map indexed already (with `engines.map_index`), such as one
/// stored beside a prepared map.
pub fn build_localizer_on(
    params: &crate::LocalizerParams,
    engines: &EngineParams,
    index: MapIndex,
    seq: &maploc_geom::Sequence,
) -> Result<RealLocalizer, FusionError> {
    let (frame, icp) = mode_engines(params.mode, &engines.frame, &engines.icp);
    frame.validate().map_err(FusionError::FrameChain)?;
    let registrar = IcpRegistrar::new(index, icp).map_err(FusionError::Icp)?;
    let fallback = &seq.imu[..seq.imu.len().min(50)];
    let init = crate::Init {
        origin: seq.origin,
        rest: &seq.calibration,
        fallback_rest: fallback,
    };
    crate::Localizer::new(params, &init, FilterChain::new(frame), registrar)
}
