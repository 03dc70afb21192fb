//! What the autopilot is told about our health: ODOMETRY `quality`, HEARTBEAT `system_status`,
//! and the `reset_counter` that tells it the estimate jumped.

/// The localizer's state as the link reports it.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum LinkState {
    /// No fix accepted yet: quality 0 ("unknown"), STANDBY.
    BeforeFirstFix,
    Tracking,
    Degraded,
    /// Quality -1, CRITICAL.
    Lost,
}

/// Position 1-sigma at and below which quality is 100, metres.
pub const QUALITY_BEST_SIGMA_M: f64 = 0.01;
/// Position 1-sigma at and above which quality is 1, metres.
pub const QUALITY_WORST_SIGMA_M: f64 = 0.20;

/// ODOMETRY `quality`: 0 before the first fix, -1 while LOST, otherwise 100 at or below 1 cm
/// position 1-sigma falling linearly to 1 at 20 cm (and 1 beyond, or when unknown).
pub fn quality(state: LinkState, sigma_position_m: f64) -> i8 {
    match state {
        LinkState::BeforeFirstFix => 0,
        LinkState::Lost => -1,
        LinkState::Tracking | LinkState::Degraded => {
            if !sigma_position_m.is_finite() {
                return 1;
            }
            let t = (sigma_position_m - QUALITY_BEST_SIGMA_M)
                / (QUALITY_WORST_SIGMA_M - QUALITY_BEST_SIGMA_M);
            (100.0 - 99.0 * t.clamp(0.0, 1.0)).round() as i8
        }
    }
}

/// HEARTBEAT `system_status` (MAV_STATE): STANDBY 3, ACTIVE 4, CRITICAL 5.
pub fn system_status(state: LinkState) -> mavlink::dialects::common::MavState {
    use mavlink::dialects::common::MavState;
    match state {
        LinkState::BeforeFirstFix => MavState::MAV_STATE_STANDBY,
        LinkState::Tracking | LinkState::Degraded => MavState::MAV_STATE_ACTIVE,
        LinkState::Lost => MavState::MAV_STATE_CRITICAL,
    }
}

/// `reset_counter`: +1, wrapping at 255, on every re-acquisition or other jump of the estimate.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub struct ResetCounter(pub u8);

impl ResetCounter {
    pub fn bump(&mut self) {
        self.0 = self.0.wrapping_add(1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::MavState;

    #[test]
    fn quality_by_hand() {
        use LinkState::*;
        assert_eq!(quality(BeforeFirstFix, 0.001), 0);
        assert_eq!(quality(Lost, 0.001), -1);
        assert_eq!(quality(Tracking, 0.0), 100);
        assert_eq!(quality(Tracking, 0.01), 100);
        assert_eq!(quality(Degraded, 0.20), 1);
        assert_eq!(quality(Degraded, 3.0), 1);
        assert_eq!(quality(Tracking, f64::NAN), 1);
        // Half way (10.5 cm): 100 - 49.5 = 50.5, rounded away from zero.
        assert_eq!(quality(Tracking, 0.105), 51);
        // 2 cm: 100 - 99 / 19 = 94.79.
        assert_eq!(quality(Tracking, 0.02), 95);
    }

    #[test]
    fn heartbeat_status_by_state() {
        assert_eq!(
            system_status(LinkState::BeforeFirstFix),
            MavState::MAV_STATE_STANDBY
        );
        assert_eq!(
            system_status(LinkState::Tracking),
            MavState::MAV_STATE_ACTIVE
        );
        assert_eq!(
            system_status(LinkState::Degraded),
            MavState::MAV_STATE_ACTIVE
        );
        assert_eq!(system_status(LinkState::Lost), MavState::MAV_STATE_CRITICAL);
    }

    #[test]
    fn the_reset_counter_wraps() {
        let mut c = ResetCounter(254);
        c.bump();
        assert_eq!(c.0, 255);
        c.bump();
        assert_eq!(c.0, 0);
    }
}
