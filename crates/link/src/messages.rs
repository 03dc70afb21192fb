//! Our fields as the `mavlink` crate's messages, every field set explicitly: the crate's
//! defaults are unsafe (HEARTBEAT base_mode ARMED, ODOMETRY frame GLOBAL; mavlink-output.md §10).

#[allow(deprecated)] // SET_GPS_GLOBAL_ORIGIN_DATA: see gps_global_origin
use mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavEstimatorType, MavFrame, MavMessage, MavModeFlag, MavResult, MavType,
    COMMAND_ACK_DATA, HEARTBEAT_DATA, ODOMETRY_DATA, SET_GPS_GLOBAL_ORIGIN_DATA, TIMESYNC_DATA,
};

use crate::frames::ParentFrame;
use crate::odometry::OdometryOut;
use crate::params::GpsOrigin;
use crate::status::{system_status, LinkState};

/// MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY: the default component id.
pub const DEFAULT_COMPONENT_ID: u8 = 197;

pub fn heartbeat(state: LinkState) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: system_status(state),
        mavlink_version: 3,
    })
}

pub fn odometry(o: &OdometryOut) -> MavMessage {
    MavMessage::ODOMETRY(ODOMETRY_DATA {
        time_usec: o.time_usec,
        x: o.position[0],
        y: o.position[1],
        z: o.position[2],
        q: o.q,
        vx: o.velocity[0],
        vy: o.velocity[1],
        vz: o.velocity[2],
        rollspeed: o.rates[0],
        pitchspeed: o.rates[1],
        yawspeed: o.rates[2],
        pose_covariance: o.pose_covariance,
        velocity_covariance: o.velocity_covariance,
        frame_id: match o.parent {
            ParentFrame::LocalFrd => MavFrame::MAV_FRAME_LOCAL_FRD,
            ParentFrame::LocalNed => MavFrame::MAV_FRAME_LOCAL_NED,
        },
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
        reset_counter: o.reset_counter,
        estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_VISION,
        quality: o.quality,
    })
}

/// The answer to a TIMESYNC request (tc1 = 0): our clock in ns, their ts1 echoed, addressed
/// to the requester.
pub fn timesync_reply(now_ns: i64, ts1: i64, to_system: u8, to_component: u8) -> MavMessage {
    MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: now_ns,
        ts1,
        target_system: to_system,
        target_component: to_component,
    })
}

/// COMMAND_ACK UNSUPPORTED: the daemon is output only; no command changes anything.
pub fn command_unsupported(command: MavCmd, to_system: u8, to_component: u8) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result: MavResult::MAV_RESULT_UNSUPPORTED,
        progress: 0,
        result_param2: 0,
        target_system: to_system,
        target_component: to_component,
    })
}

/// The EKF origin for a GPS-less autopilot: degrees as 1e-7 degrees, metres as millimetres.
/// The message is what PX4's and ArduPilot's EKF-origin handling has long read; common.xml
/// marks it superseded by MAV_CMD_DO_SET_GLOBAL_ORIGIN (2025-04): check what your firmware takes.
#[allow(deprecated)]
pub fn gps_global_origin(origin: &GpsOrigin, target_system: u8, time_usec: u64) -> MavMessage {
    MavMessage::SET_GPS_GLOBAL_ORIGIN(SET_GPS_GLOBAL_ORIGIN_DATA {
        latitude: (origin.latitude_deg * 1e7).round() as i32,
        longitude: (origin.longitude_deg * 1e7).round() as i32,
        altitude: (origin.altitude_m * 1e3).round() as i32,
        target_system,
        time_usec,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_gps_origin_is_in_the_units_of_the_message() {
        let o = GpsOrigin {
            latitude_deg: 47.397742,
            longitude_deg: 8.545594,
            altitude_m: 488.5,
        };
        #[allow(deprecated)]
        match gps_global_origin(&o, 1, 5) {
            MavMessage::SET_GPS_GLOBAL_ORIGIN(d) => {
                assert_eq!(
                    (d.latitude, d.longitude, d.altitude),
                    (473977420, 85455940, 488500)
                );
                assert_eq!((d.target_system, d.time_usec), (1, 5));
            }
            other => panic!("{other:?}"),
        }
    }
}
