//! The two halves as one object. Replay drives both on one thread in the order of
//! [`crate::driver::events`]; a threaded runner splits it ([`Localizer::into_halves`]) and
//! runs each half on its own thread, in the same order of events, with a channel between.

use maploc_geom::{CloudFrame, ImuRecord};

use crate::cloud_side::CloudSide;
use crate::error::FusionError;
use crate::imu_side::ImuSide;
use crate::init::Init;
use crate::params::LocalizerParams;
use crate::registrar::{FrameFilter, Registrar};
use crate::types::{Correction, FixOutcome, PoseEstimate};

pub struct Localizer<F: FrameFilter, R: Registrar> {
    pub imu: ImuSide,
    pub cloud: CloudSide<F, R>,
}

impl<F: FrameFilter, R: Registrar> Localizer<F, R> {
    /// Validates the parameters, finds gravity in MAP and sets both halves up.
    pub fn new(
        params: &LocalizerParams,
        init: &Init,
        filter: F,
        registrar: R,
    ) -> Result<Self, FusionError> {
        let imu = ImuSide::new(params, init)?;
        let cloud = CloudSide::new(params, filter, registrar, imu.gravity_map())?;
        Ok(Localizer { imu, cloud })
    }

    pub fn into_halves(self) -> (ImuSide, CloudSide<F, R>) {
        (self.imu, self.cloud)
    }

    /// IMU half: one sample.
    pub fn on_imu(&mut self, r: &ImuRecord) -> PoseEstimate {
        self.imu.on_imu(r)
    }

    /// Cloud half: one frame, registered from the estimate at its capture time.
    pub fn on_frame(&mut self, frame: &CloudFrame) -> Correction {
        let predicted = self.imu.estimate_at(self.cloud.capture_time(frame));
        self.cloud.on_frame(frame, &predicted)
    }

    /// IMU half: apply a correction.
    pub fn apply_correction(&mut self, c: &Correction) -> FixOutcome {
        self.imu.apply_correction(c)
    }
}
