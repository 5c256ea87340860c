//! Who we are on the MAVLink network and the timing of the link threads.

use super::messages::ONBOARD_COMPUTER_COMPONENT;
use crate::clock::secs_to_ns;

/// Our identity and the link timing, shared by every link of one backend.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkOptions {
    /// Our system id (the companion computer's).
    pub system_id: u8,
    /// Our component id (MAV_COMP_ID_ONBOARD_COMPUTER, 191, by default).
    pub component_id: u8,
    /// No heartbeat (or, once telemetry flowed, no telemetry) for this long: link lost, s.
    pub link_timeout_s: f64,
    /// Retry period of opening a connection, s.
    pub reconnect_interval_s: f64,
    /// Period of our HEARTBEAT, s.
    pub heartbeat_period_s: f64,
    /// Requested rate of EKF_STATUS_REPORT, Hz.
    pub ekf_rate_hz: f64,
    /// A requested stream that does not show up within this is requested again, s.
    pub stream_retry_s: f64,
    /// A command without COMMAND_ACK is resent after this, s.
    pub ack_timeout_s: f64,
    /// Attempts per command before giving up for `refusal_backoff_s`.
    pub command_attempts: u8,
    /// After a refusal (or no answer at all), wait this long before asking again, s.
    pub refusal_backoff_s: f64,
    /// A stop (zero velocity, and HOLD if configured) is repeated this often for
    /// `stop_repeat_s`, s. The set-point rate and keep-alive of driving are per link
    /// (`MavlinkHalConfig::command_rate_hz`, `keep_alive`).
    pub resend_period_s: f64,
    /// After a stop, zero velocity is repeated for this long (UDP may drop one), s.
    pub stop_repeat_s: f64,
    /// If `Backend::poll` was not called for this long, the real-time side is presumed dead and
    /// the vehicles are stopped, s.
    pub rt_watchdog_s: f64,
    /// Longest wait of one receive in the link thread, s.
    pub poll_timeout_s: f64,
}

impl Default for LinkOptions {
    fn default() -> Self {
        Self {
            system_id: 1,
            component_id: ONBOARD_COMPUTER_COMPONENT,
            link_timeout_s: 2.0,
            reconnect_interval_s: 1.0,
            heartbeat_period_s: 1.0,
            ekf_rate_hz: 2.0,
            stream_retry_s: 2.0,
            ack_timeout_s: 1.0,
            command_attempts: 3,
            refusal_backoff_s: 5.0,
            resend_period_s: 0.1,
            stop_repeat_s: 0.5,
            rt_watchdog_s: 1.0,
            poll_timeout_s: 0.005,
        }
    }
}

impl LinkOptions {
    /// The defaults with our system id.
    pub fn with_system_id(system_id: u8) -> Self {
        Self { system_id, ..Self::default() }
    }

    /// The first unusable field, if any (non-finite or non-positive durations and rates).
    pub fn check(&self) -> Result<(), String> {
        let fields = [
            ("link_timeout_s", self.link_timeout_s),
            ("reconnect_interval_s", self.reconnect_interval_s),
            ("heartbeat_period_s", self.heartbeat_period_s),
            ("ekf_rate_hz", self.ekf_rate_hz),
            ("stream_retry_s", self.stream_retry_s),
            ("ack_timeout_s", self.ack_timeout_s),
            ("refusal_backoff_s", self.refusal_backoff_s),
            ("resend_period_s", self.resend_period_s),
            ("stop_repeat_s", self.stop_repeat_s),
            ("rt_watchdog_s", self.rt_watchdog_s),
            ("poll_timeout_s", self.poll_timeout_s),
        ];
        for (name, v) in fields {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("link option {name} = {v} must be finite and positive"));
            }
        }
        if self.command_attempts == 0 {
            return Err("link option command_attempts must be at least 1".into());
        }
        if self.system_id == 0 {
            return Err("our system id must not be 0 (broadcast)".into());
        }
        Ok(())
    }
}

/// [`LinkOptions`] in nanoseconds, as the link threads use them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Timing {
    pub link_timeout: u64,
    pub reconnect: u64,
    pub heartbeat: u64,
    pub ekf_interval_us: u32,
    pub stream_retry: u64,
    pub ack_timeout: u64,
    pub attempts: u8,
    pub backoff: u64,
    pub resend: u64,
    pub stop_repeat: u64,
    pub rt_watchdog: u64,
    pub poll: u64,
}

impl Timing {
    pub fn from_options(o: &LinkOptions) -> Self {
        Self {
            link_timeout: secs_to_ns(o.link_timeout_s),
            reconnect: secs_to_ns(o.reconnect_interval_s),
            heartbeat: secs_to_ns(o.heartbeat_period_s),
            ekf_interval_us: (1e6 / o.ekf_rate_hz).round() as u32,
            stream_retry: secs_to_ns(o.stream_retry_s),
            ack_timeout: secs_to_ns(o.ack_timeout_s),
            attempts: o.command_attempts,
            backoff: secs_to_ns(o.refusal_backoff_s),
            resend: secs_to_ns(o.resend_period_s),
            stop_repeat: secs_to_ns(o.stop_repeat_s),
            rt_watchdog: secs_to_ns(o.rt_watchdog_s),
            poll: secs_to_ns(o.poll_timeout_s).max(1_000_000),
        }
    }
}
