//! The TOML schema as serde reads it: every table denies unknown keys, absent values are `None`.
//!
//! Nothing here is checked beyond types; [`crate::validate`] turns these into typed values.

use serde::Deserialize;

/// A whole configuration or scenario file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawConfig {
    pub fleet: Option<RawFleet>,
    pub body: Option<RawBody>,
    pub vehicle: Option<RawVehicle>,
    #[serde(default)]
    pub robots: Vec<RawRobot>,
    pub control: Option<RawControl>,
    pub map: Option<RawMapSection>,
    pub mission: Option<RawMission>,
    pub goal_server: Option<RawGoalServer>,
    pub observe: Option<RawObserve>,
    pub sim: Option<RawSim>,
    pub scenario: Option<RawScenario>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFleet {
    pub name: Option<String>,
}

/// Body geometry and wheel limits; every field optional (defaults, then per-robot overrides).
#[derive(Debug, Deserialize, Default, Clone)]
#[serde(deny_unknown_fields)]
pub struct RawBody {
    pub radius: Option<f64>,
    pub track_width: Option<f64>,
    pub wheel_radius: Option<f64>,
    pub max_wheel_speed: Option<f64>,
    pub max_wheel_accel: Option<f64>,
    pub offset: Option<f64>,
    pub max_point_speed: Option<f64>,
}

#[derive(Debug, Deserialize, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum RawRole {
    Leader,
    Follower,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRobot {
    pub id: String,
    pub role: RawRole,
    pub start: Option<[f64; 3]>,
    #[serde(default)]
    pub leaders: Vec<String>,
    pub slot: Option<RawSlot>,
    pub body: Option<RawBody>,
    pub vehicle: Option<RawVehicle>,
    pub hal: Option<RawHal>,
}

#[derive(Debug, Deserialize, Default, Clone, Copy)]
#[serde(deny_unknown_fields)]
pub struct RawVehicle {
    pub delay: Option<f64>,
    pub speed_time_constant: Option<f64>,
    pub turn_time_constant: Option<f64>,
    pub turn_damping: Option<f64>,
    pub max_turn_rate: Option<f64>,
    pub max_accel: Option<f64>,
    pub max_turn_accel: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSlot {
    pub l_d: Option<f64>,
    pub psi_d: Option<f64>,
    pub l13_d: Option<f64>,
    pub l23_d: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "lowercase")]
pub enum RawHal {
    Sim,
    Mavlink {
        url: String,
        system_id: u8,
        component_id: Option<u8>,
        arm: Option<bool>,
        set_guided: Option<bool>,
        command_message: Option<String>,
        hold_on_stop: Option<bool>,
        command_rate_hz: Option<f64>,
        keep_alive: Option<f64>,
        telemetry_rate_hz: Option<f64>,
        start_tolerance: Option<f64>,
        start_heading_tolerance: Option<f64>,
        vehicle_check: Option<bool>,
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawControl {
    pub rate_hz: Option<f64>,
    pub automaton: Option<String>,
    pub channel_layout: Option<String>,
    pub shape_commands: Option<bool>,
    pub sync: Option<String>,
    pub sync_window: Option<f64>,
    pub nav: Option<RawNav>,
    pub formation: Option<RawFormation>,
    pub obstacle: Option<RawObstacleGains>,
    pub slide: Option<RawSlide>,
    pub failsafe: Option<RawFailsafe>,
    pub realtime: Option<RawRealtime>,
    pub safety: Option<RawSafety>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawNav {
    pub c1: Option<f64>,
    pub c2: Option<f64>,
    pub subgoal_distance: Option<f64>,
    pub arrive_tolerance: Option<f64>,
    pub leader_max_point_speed: Option<f64>,
    pub stall_time: Option<f64>,
    pub progress_step: Option<f64>,
    pub follower_max_point_speed: Option<f64>,
    pub pace_near: Option<f64>,
    pub pace_far: Option<f64>,
    pub pace_floor: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFormation {
    pub k_l: Option<f64>,
    pub k_psi: Option<f64>,
    pub k_ll: Option<f64>,
    pub l_min: Option<f64>,
    pub l_hys: Option<f64>,
    pub eps_sing: Option<f64>,
    pub lambda0: Option<f64>,
    pub align_at_rest: Option<bool>,
    pub align_tolerance: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawObstacleGains {
    pub d_safe: Option<f64>,
    pub d_act: Option<f64>,
    pub d_off: Option<f64>,
    pub c1: Option<f64>,
    pub c2: Option<f64>,
    pub r1_max: Option<f64>,
    pub eta_b: Option<f64>,
    pub h_p: Option<f64>,
    pub eps_sigma: Option<f64>,
    pub h_close: Option<f64>,
    pub sensing_range: Option<f64>,
    pub look_ahead: Option<f64>,
    pub min_dwell: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSafety {
    pub enabled: Option<bool>,
    pub margin: Option<f64>,
    pub gain: Option<f64>,
    pub max_age: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSlide {
    pub speed: Option<f64>,
    pub min_follower_speed: Option<f64>,
    pub k_s: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFailsafe {
    pub stale_after: Option<f64>,
    pub fresh_ticks: Option<u32>,
    pub command_timeout: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRealtime {
    pub fifo_priority: Option<u8>,
    pub lock_memory: Option<bool>,
    pub cpu: Option<usize>,
    pub spin: Option<f64>,
    pub cpu_dma_latency_us: Option<u32>,
}

/// `[map]`: either `file = "..."` or inline `bounds` and `obstacles`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMapSection {
    pub file: Option<String>,
    pub origin: Option<RawGeoPoint>,
    pub frame: Option<String>,
    pub bounds: Option<RawBounds>,
    pub obstacles: Option<Vec<RawObstacle>>,
}

/// A map file: top-level `[bounds]` and `[[obstacles]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMapFile {
    pub bounds: RawBounds,
    #[serde(default)]
    pub obstacles: Vec<RawObstacle>,
}

/// `origin = { lat = .., lon = .., alt = .. }` (degrees, degrees, metres; `alt` optional).
#[derive(Debug, Deserialize, Clone, Copy)]
#[serde(deny_unknown_fields)]
pub struct RawGeoPoint {
    pub lat: f64,
    pub lon: f64,
    pub alt: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawBounds {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "lowercase")]
pub enum RawObstacle {
    Circle(RawCircle),
    Polygon(Vec<[f64; 2]>),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawCircle {
    pub center: [f64; 2],
    pub radius: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMission {
    #[serde(default)]
    pub goals: Vec<[f64; 2]>,
    pub plan: Option<bool>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawGoalServer {
    pub url: Option<String>,
    pub system_id: Option<u8>,
    pub hal_system_id: Option<u8>,
    pub start_disarmed: Option<bool>,
    pub signing_key_file: Option<String>,
    /// Moved to `[map] origin`: kept to say so.
    pub origin: Option<toml::Value>,
}

/// Observing the fleet from outside (the live Foxglove view).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawObserve {
    pub foxglove: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSim {
    pub step: Option<f64>,
    pub seed: Option<u64>,
    pub pose_noise: Option<f64>,
    pub heading_noise: Option<f64>,
    pub state_delay: Option<f64>,
    pub drop_probability: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawScenario {
    pub name: Option<String>,
    pub time_limit: Option<f64>,
}
