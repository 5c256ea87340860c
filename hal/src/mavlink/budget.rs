//! The link budget: how many bytes per second the messages of one link take, against what a
//! serial link (a telemetry radio) carries.
//!
//! Sizes are MAVLink 2 frames without signing (12 bytes of header and checksum plus the
//! payload, before the trailing-zero truncation that can only make them shorter): a
//! SET_POSITION_TARGET_LOCAL_NED is 65 bytes, LOCAL_POSITION_NED and ATTITUDE 40 each,
//! EKF_STATUS_REPORT 38, HEARTBEAT 21. A serial byte takes 10 bits (8N1).

use super::options::LinkOptions;
use super::rover::RoverSpec;

/// Bytes of one SET_POSITION_TARGET_LOCAL_NED (the larger of the two set-point messages).
pub const SET_POINT_BYTES: f64 = 65.0;
/// Bytes of one LOCAL_POSITION_NED plus one ATTITUDE (one telemetry sample).
pub const TELEMETRY_BYTES: f64 = 80.0;
/// Bytes of one EKF_STATUS_REPORT.
pub const EKF_BYTES: f64 = 38.0;
/// Bytes of one HEARTBEAT.
pub const HEARTBEAT_BYTES: f64 = 21.0;
/// A serial link loaded beyond this share of its capacity is warned about.
pub const WARN_SHARE: f64 = 0.8;

/// The bytes per second the vehicles on one link and our heartbeat take at most.
pub fn link_bytes_per_second(vehicles: &[&RoverSpec], options: &LinkOptions) -> f64 {
    let ours = HEARTBEAT_BYTES / options.heartbeat_period_s;
    ours + vehicles
        .iter()
        .map(|v| {
            v.link.command_rate_hz * SET_POINT_BYTES
                + v.link.telemetry_rate_hz * TELEMETRY_BYTES
                + options.ekf_rate_hz * EKF_BYTES
                + HEARTBEAT_BYTES
        })
        .sum::<f64>()
}

/// Bytes per second a serial URL (`serial:PORT:BAUD`) carries; `None` for network links.
pub fn serial_capacity(url: &str) -> Option<f64> {
    let rest = url.strip_prefix("serial:")?;
    let (_, baud) = rest.rsplit_once(':')?;
    baud.parse::<f64>().ok().map(|b| b / 10.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use formation_config::MavlinkHalConfig;
    use formation_control::params::RobotParams;

    #[test]
    fn eight_rovers_fit_a_57600_baud_radio_at_the_serial_defaults() {
        let specs: Vec<RoverSpec> = (1..=8)
            .map(|i| {
                let link = MavlinkHalConfig::new("serial:/dev/ttyUSB0:57600", i);
                RoverSpec::new(format!("r{i}"), link, RobotParams::default(), 3.0)
            })
            .collect();
        let refs: Vec<&RoverSpec> = specs.iter().collect();
        let load = link_bytes_per_second(&refs, &LinkOptions::default());
        let capacity = serial_capacity("serial:/dev/ttyUSB0:57600").unwrap();
        // 8 x (3 x 65 + 3 x 80 + 2 x 38 + 21) + 21 = 4277 bytes/s of 5760.
        assert!((load - 4277.0).abs() < 1e-9, "{load}");
        assert!(load / capacity < 0.75, "{:.0} % of the radio", 100.0 * load / capacity);
        // At the network defaults (10 Hz set-points, 25 Hz telemetry) they would not.
        let fast: Vec<RoverSpec> = (1..=8)
            .map(|i| {
                let mut link = MavlinkHalConfig::new("serial:/dev/ttyUSB0:57600", i);
                link.command_rate_hz = 10.0;
                link.telemetry_rate_hz = 25.0;
                RoverSpec::new(format!("r{i}"), link, RobotParams::default(), 3.0)
            })
            .collect();
        let refs: Vec<&RoverSpec> = fast.iter().collect();
        assert!(link_bytes_per_second(&refs, &LinkOptions::default()) > 2.0 * capacity);
        assert_eq!(serial_capacity("udpout:127.0.0.1:14550"), None);
    }
}
