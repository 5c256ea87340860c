//! Parameters of the laws and automata, with the validated defaults of spec §9.
//!
//! These are plain values; `formation-config` fills them from TOML and checks them.

/// Geometry and limits of one differential-drive robot (spec §8, §9).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotParams {
    /// Offset of the controlled point P ahead of the axle, m (`0 < a < radius`).
    pub a: f64,
    /// Bounding radius R of the body, m.
    pub radius: f64,
    /// Wheel radius r, m.
    pub wheel_radius: f64,
    /// Track width b (distance between the wheels), m.
    pub track_width: f64,
    /// Wheel speed limit, rad/s.
    pub max_wheel_speed: f64,
    /// Wheel acceleration limit, rad/s^2.
    pub max_wheel_accel: f64,
    /// Speed limit of the offset point P, m/s (`vP_max` for leaders, `vP_max_f` for followers).
    pub max_point_speed: f64,
}

impl Default for RobotParams {
    fn default() -> Self {
        Self {
            a: 0.10,
            radius: 0.20,
            wheel_radius: 0.05,
            track_width: 0.30,
            max_wheel_speed: 14.0,
            max_wheel_accel: 30.0,
            max_point_speed: 0.40,
        }
    }
}

/// Goal-navigation gains (spec §2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavParams {
    /// Gain on the x error of P, 1/s.
    pub c1: f64,
    /// Gain on the y error of P, 1/s.
    pub c2: f64,
    /// Distance from P at which the leader switches to the next sub-goal, m.
    pub subgoal_distance: f64,
    /// Distance from P to the last goal that counts as arrived, m.
    pub arrive_tolerance: f64,
    /// A leader that has not come this much closer to its sub-goal ...
    pub progress_step: f64,
    /// ... within this many ticks has stalled (0: never).
    pub stall_ticks: u32,
    /// The leader's pace ([`crate::pace`]): it drives at full pace while every follower is
    /// within this distance of its slot, m ...
    pub pace_near: f64,
    /// ... and at `pace_floor` once one is this far, m ...
    pub pace_far: f64,
    /// ... the fraction of its commanded twist it then keeps (1: the pace law is off).
    pub pace_floor: f64,
}

impl Default for NavParams {
    fn default() -> Self {
        // 20 s at the spec's 20 Hz; the configuration sets it from its rate.
        Self {
            c1: 1.0,
            c2: 1.0,
            subgoal_distance: 0.20,
            arrive_tolerance: 0.05,
            progress_step: 0.1,
            stall_ticks: 400,
            pace_near: 0.2,
            pace_far: 1.0,
            pace_floor: 0.25,
        }
    }
}

/// Formation-keeping gains and singularity guards (spec §3, §4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FormationParams {
    /// Distance gain k_l, 1/s.
    pub k_l: f64,
    /// Bearing gain k_psi, 1/s.
    pub k_psi: f64,
    /// Two-leader distance gain k_ll, 1/s.
    pub k_ll: f64,
    /// Below this l the l-psi law tracks the Cartesian slot instead, m.
    pub l_min: f64,
    /// Hysteresis above `l_min` before the l-psi law resumes, m.
    pub l_hys: f64,
    /// Threshold on |det G| (unit rows) below which damped least squares is used.
    pub eps_sing: f64,
    /// Damping lambda0 of the least-squares fallback.
    pub lambda0: f64,
    /// A follower resting in its slot beside a still leader turns to the leader's heading
    /// ([`crate::laws::park`]); off, it keeps the heading it arrived with.
    pub align_at_rest: bool,
    /// The heading counts as aligned within this, rad.
    pub align_tolerance: f64,
}

impl Default for FormationParams {
    fn default() -> Self {
        Self {
            k_l: 1.0,
            k_psi: 1.0,
            k_ll: 1.0,
            l_min: 0.20,
            l_hys: 0.05,
            eps_sing: 0.10,
            lambda0: 0.10,
            align_at_rest: false,
            align_tolerance: 0.03,
        }
    }
}

/// Obstacle-avoidance gains and automaton thresholds (spec §5, §7).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleParams {
    /// Set-point of the obstacle distance from P, m (2R by default).
    pub d_safe: f64,
    /// Enter the avoidance zone below this distance, m.
    pub d_act: f64,
    /// Leave the avoidance zone above this distance, m.
    pub d_off: f64,
    /// Gain of the reference-distance row, 1/s.
    pub c1_obs: f64,
    /// Gain of the obstacle-distance row, 1/s.
    pub c2_obs: f64,
    /// Clamp of the reference-distance row, m/s.
    pub r1_max: f64,
    /// `clear` margin on the along-track component (fraction of |w|).
    pub eta_b: f64,
    /// `clear` margin on the lateral miss distance, m.
    pub h_p: f64,
    /// SLIDE -> AVOID heading band, rad.
    pub eps_sigma: f64,
    /// SLIDE <-> AVOID distance band, m.
    pub h_close: f64,
    /// A follower's `blocked` test looks this far ahead in time along its nominal motion (at
    /// most at its point-speed limit), s. The spec's infinite look-ahead makes a follower that
    /// rides beside a flat edge flip between blocked and clear on heading noise.
    pub look_ahead: f64,
    /// The sliding automaton stays at least this many ticks in an obstacle phase (NAV or
    /// FORMATION, AVOID, SLIDE) before the next obstacle transition (0: no dwell).
    pub min_dwell_ticks: u32,
    /// The sliding automaton makes at most three transitions of its own choice within any
    /// window of this many ticks (the Zeno-burst window of spec §7.5, 1 s; the configuration
    /// sets it from its rate): see [`crate::automaton::SwitchBudget`].
    pub switch_window_ticks: u32,
}

impl Default for ObstacleParams {
    fn default() -> Self {
        Self {
            d_safe: 0.40,
            d_act: 0.80,
            d_off: 1.00,
            c1_obs: 1.0,
            c2_obs: 1.0,
            r1_max: 0.30,
            eta_b: 0.05,
            h_p: 0.10,
            eps_sigma: 0.15,
            h_close: 0.05,
            look_ahead: 3.0,
            // 0.4 s at the spec's 20 Hz; the configuration sets it from its rate.
            min_dwell_ticks: 8,
            // 1 s at the spec's 20 Hz.
            switch_window_ticks: 20,
        }
    }
}

/// Sliding-mode parameters (spec §6).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlideParams {
    /// Slide speed C of a leader, m/s.
    pub speed: f64,
    /// Minimum slide speed of a follower, m/s.
    pub min_follower_speed: f64,
    /// Heading gain k_s, 1/s.
    pub k_s: f64,
}

impl Default for SlideParams {
    fn default() -> Self {
        Self { speed: 0.25, min_follower_speed: 0.10, k_s: 2.0 }
    }
}

/// Failsafe timing (spec §7).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FailsafeParams {
    /// Data older than this is stale, s.
    pub stale_after: f64,
    /// Consecutive fresh ticks needed to leave FAILSAFE.
    pub fresh_ticks: u32,
}

impl Default for FailsafeParams {
    fn default() -> Self {
        Self { stale_after: 0.25, fresh_ticks: 3 }
    }
}

/// The safety filter (module `safety`): margins and barrier gain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyParams {
    /// Run the filter on this robot's commands.
    pub enabled: bool,
    /// Static margin beyond `R + a` that P keeps from every obstacle boundary, m (covers
    /// measurement noise).
    pub margin: f64,
    /// Barrier gain gamma, 1/s: a barrier may shrink by at most `gamma dt` of itself per period.
    pub gain: f64,
    /// Data older than this is taken as this old in the reach (a robot without data for that
    /// long has been stopped by its failsafe and its HAL's command timeout), s.
    pub max_age: f64,
}

impl Default for SafetyParams {
    fn default() -> Self {
        Self { enabled: true, margin: 0.03, gain: 2.0, max_age: 1.0 }
    }
}

/// Which hybrid automaton runs (spec §7; `Naive` is the chattering baseline of §7.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AutomatonKind {
    /// NAV/FORMATION, AVOID, SLIDE with hysteresis bands: the paper's scheme.
    #[default]
    Sliding,
    /// Direct switching between the nominal and the avoidance law, no SLIDE, no hysteresis.
    Naive,
}

/// Every parameter one robot's automaton needs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Params {
    /// Body geometry and limits.
    pub robot: RobotParams,
    /// Goal navigation.
    pub nav: NavParams,
    /// Formation keeping.
    pub formation: FormationParams,
    /// Obstacle avoidance.
    pub obstacle: ObstacleParams,
    /// Sliding mode.
    pub slide: SlideParams,
    /// How the vehicle answers its set-points: the simulator runs it, the controller keeps to
    /// what it can follow ([`crate::vehicle::VehicleModel::heading_bandwidth`]).
    pub vehicle: crate::vehicle::VehicleModel,
    /// The controller leaves its commands as the laws give them, whatever `vehicle` follows
    /// (`[control] shape_commands = false`: the paper's controller, to compare a model with a
    /// log of it).
    pub unshaped: bool,
    /// Failsafe timing.
    pub failsafe: FailsafeParams,
    /// The safety filter.
    pub safety: SafetyParams,
    /// Sliding or naive automaton.
    pub automaton: AutomatonKind,
}
