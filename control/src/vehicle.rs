//! How a real rover answers (v, omega) set-points: its own speed and turn-rate controllers
//! (first- and second-order lags), their limits, and the transport delay of the link. The
//! simulator runs every robot through this model; the ideal vehicle (the default) answers at
//! once, as the paper's unicycle does.
//!
//! Forward speed: `dv/dt = (v_cmd - v) / T_v`, at most `max_accel`. Yaw rate: a second-order
//! response `d2w/dt2 = wn^2 (w_cmd - w) - 2 zeta wn dw/dt` with `wn = 1 / T_w` (a damping
//! `zeta < 1` overshoots, as ArduPilot's turn-rate loop does), at most `max_turn_accel` and
//! `max_turn_rate`. A time constant of 0 makes that response immediate (only the limits act).

use crate::kinematics::Twist;

/// The response of one vehicle to its set-points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleModel {
    /// Transport delay of the set-points, s.
    pub delay: f64,
    /// Time constant of the forward speed's first-order response, s (0: immediate).
    pub speed_time_constant: f64,
    /// Time constant `1 / wn` of the yaw rate's second-order response, s (0: immediate).
    pub turn_time_constant: f64,
    /// Damping ratio of the yaw-rate response (1: no overshoot; below 1 it overshoots).
    pub turn_damping: f64,
    /// The vehicle controller's turn-rate limit, rad/s.
    pub max_turn_rate: f64,
    /// The vehicle controller's acceleration limit, m/s^2.
    pub max_accel: f64,
    /// The vehicle controller's yaw acceleration limit, rad/s^2.
    pub max_turn_accel: f64,
}

impl VehicleModel {
    /// The ideal vehicle: no delay, no lag, no limit of its own (the wheel limits still act).
    pub const IDEAL: Self = Self {
        delay: 0.0,
        speed_time_constant: 0.0,
        turn_time_constant: 0.0,
        turn_damping: 1.0,
        max_turn_rate: f64::INFINITY,
        max_accel: f64::INFINITY,
        max_turn_accel: f64::INFINITY,
    };

    /// True for the ideal vehicle (the simulator then skips the model).
    pub fn is_ideal(&self) -> bool {
        *self == Self::IDEAL
    }

    /// The fastest heading loop this vehicle follows, rad/s: half the inverse of its yaw lag
    /// (the transport delay plus the turn time constant); infinite for a vehicle without lag.
    pub fn heading_bandwidth(&self) -> f64 {
        let lag = self.delay + self.turn_time_constant;
        if lag > 0.0 { 0.5 / lag } else { f64::INFINITY }
    }

    /// How long this vehicle keeps moving after a stop command, as a multiple of its speed, s:
    /// the transport delay plus the larger of the forward speed's time constant and the yaw
    /// rate's `2 zeta T_w` (the area under a lag's decay from 1 to 0 is its time constant, and
    /// `2 zeta / wn` for the second-order response). The safety filter holds such a vehicle
    /// farther from its barriers by this time its measured approach speed; 0 for the ideal
    /// vehicle.
    pub fn response_time(&self) -> f64 {
        let turn = 2.0 * self.turn_damping.max(0.0) * self.turn_time_constant;
        self.delay + self.speed_time_constant.max(turn)
    }

    /// The command a law's `twist` becomes so that this vehicle can follow it, for a robot whose
    /// offset point is `a` ahead of its axle and may move at most `max_point_speed`.
    ///
    /// Through the offset point the heading turns toward P's commanded velocity `q` at the rate
    /// `|q| / a`: 4 rad/s at 0.4 m/s with `a = 0.1 m`, faster than a vehicle with a 0.1 s delay
    /// and a 0.1 s yaw lag follows (its heading overshoots and oscillates: issue 18). The lateral
    /// part of `q` (`a omega`) is therefore scaled so that this rate stays within
    /// [`VehicleModel::heading_bandwidth`]: `omega' = omega min(1, a w_c / min(|q|,
    /// vP_max))`, and `omega'` is held within the vehicle's turn-rate cap. The forward speed is
    /// unchanged; the ideal vehicle's command is unchanged.
    #[inline]
    pub fn followable(&self, twist: Twist, a: f64, max_point_speed: f64) -> Twist {
        let mut omega = twist.omega;
        let bandwidth = self.heading_bandwidth();
        if bandwidth.is_finite() {
            let speed = twist.v.hypot(a * omega).min(max_point_speed);
            if speed > a * bandwidth {
                omega *= a * bandwidth / speed;
            }
        }
        Twist::new(twist.v, omega.clamp(-self.max_turn_rate, self.max_turn_rate))
    }
}

impl Default for VehicleModel {
    fn default() -> Self {
        Self::IDEAL
    }
}

/// The state of the vehicle's controllers: what it does now.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleState {
    /// Forward speed, m/s.
    pub v: f64,
    /// Yaw rate, rad/s.
    pub omega: f64,
    /// Yaw acceleration, rad/s^2.
    pub omega_rate: f64,
}

impl VehicleState {
    /// Advances the response by `h` towards the (already delayed) set-point `target`; returns
    /// the new speed and yaw rate. Non-finite targets count as a stop.
    pub fn step(&mut self, model: &VehicleModel, target: Twist, h: f64) -> Twist {
        let target = if target.is_finite() { target } else { Twist::default() };
        // Speed: first order, acceleration-limited.
        let dv = if model.speed_time_constant > 0.0 {
            (target.v - self.v) * (h / model.speed_time_constant).min(1.0)
        } else {
            target.v - self.v
        };
        let max_dv = model.max_accel * h;
        self.v += dv.clamp(-max_dv, max_dv);
        // Yaw rate: second order (semi-implicit Euler), yaw-acceleration and rate limited.
        let w_max = model.max_turn_rate;
        let w_target = target.omega.clamp(-w_max, w_max);
        let max_dw = model.max_turn_accel * h;
        if model.turn_time_constant > 0.0 {
            let wn = 1.0 / model.turn_time_constant;
            let acc = wn * wn * (w_target - self.omega) - 2.0 * model.turn_damping * wn * self.omega_rate;
            self.omega_rate = (self.omega_rate + acc * h).clamp(-model.max_turn_accel, model.max_turn_accel);
            self.omega += self.omega_rate * h;
        } else {
            let before = self.omega;
            self.omega += (w_target - self.omega).clamp(-max_dw, max_dw);
            self.omega_rate = if h > 0.0 { (self.omega - before) / h } else { 0.0 };
        }
        self.omega = self.omega.clamp(-w_max, w_max);
        Twist::new(self.v, self.omega)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_keep_to_the_heading_bandwidth_and_the_turn_cap() {
        let ideal = VehicleModel::IDEAL;
        let t = Twist::new(0.4, 4.0);
        assert_eq!(ideal.followable(t, 0.1, 0.4), t, "the ideal vehicle's command is the law's");
        let rover = VehicleModel { delay: 0.1, turn_time_constant: 0.1, max_turn_rate: 2.06, ..VehicleModel::IDEAL };
        assert!((rover.heading_bandwidth() - 2.5).abs() < 1e-12);
        // At full point speed the heading may turn at 2.5 rad/s: a omega at most 0.25 m/s.
        let u = rover.followable(Twist::new(0.3, 2.0), 0.1, 0.4);
        assert!((u.v - 0.3).abs() < 1e-15 && (u.omega - 2.0 * 0.25 / 0.3606).abs() < 1e-3, "{u:?}");
        // Slow commands are the law's; a fast turn is held at the vehicle's cap.
        assert_eq!(rover.followable(Twist::new(0.1, 1.0), 0.1, 0.4), Twist::new(0.1, 1.0));
        assert_eq!(rover.followable(Twist::new(0.0, 3.0), 0.1, 0.4).omega, 2.06);
        assert_eq!(rover.followable(Twist::new(0.0, -3.0), 0.1, 0.4).omega, -2.06);
    }

    #[test]
    fn the_response_time_is_the_delay_and_the_slower_loop_s_decay_area() {
        assert_eq!(VehicleModel::IDEAL.response_time(), 0.0);
        let rover = VehicleModel {
            delay: 0.05,
            speed_time_constant: 0.6,
            turn_time_constant: 0.12,
            turn_damping: 0.6,
            ..VehicleModel::IDEAL
        };
        assert!((rover.response_time() - 0.65).abs() < 1e-12);
        let fast_speed = VehicleModel { speed_time_constant: 0.1, turn_time_constant: 0.2, turn_damping: 0.8, ..rover };
        assert!((fast_speed.response_time() - (0.05 + 0.32)).abs() < 1e-12);
    }

    /// The distance a vehicle covers after its set-point drops from `v0` to 0, m.
    fn coast(model: &VehicleModel, v0: f64) -> f64 {
        let mut s = VehicleState { v: v0, ..VehicleState::default() };
        let (mut d, mut t) = (v0 * model.delay, 0.0);
        while t < 20.0 {
            d += s.step(model, Twist::ZERO, H).v * H;
            t += H;
        }
        d
    }

    #[test]
    fn a_vehicle_coasts_at_most_its_response_time_its_speed_and_its_acceleration_cap_s_stop() {
        let rover = VehicleModel { delay: 0.05, speed_time_constant: 0.6, max_accel: 1.0, ..VehicleModel::IDEAL };
        for v0 in [0.1, 0.4, 1.0, 2.0] {
            let bound = rover.response_time() * v0 + v0 * v0 / (2.0 * rover.max_accel);
            let d = coast(&rover, v0);
            assert!(d <= bound && d >= 0.9 * rover.response_time() * v0, "{v0}: {d} vs {bound}");
        }
    }

    const H: f64 = 0.001;

    fn run(model: &VehicleModel, target: Twist, seconds: f64) -> Vec<Twist> {
        let mut s = VehicleState::default();
        (0..(seconds / H).round() as usize).map(|_| s.step(model, target, H)).collect()
    }

    #[test]
    fn the_ideal_vehicle_answers_at_once() {
        let out = run(&VehicleModel::IDEAL, Twist::new(0.4, -1.5), 0.01);
        assert!(out.iter().all(|t| *t == Twist::new(0.4, -1.5)));
    }

    #[test]
    fn speed_follows_a_first_order_lag_within_its_acceleration_limit() {
        let model = VehicleModel { speed_time_constant: 0.5, ..VehicleModel::IDEAL };
        let out = run(&model, Twist::new(1.0, 0.0), 2.0);
        // 63.2 % after one time constant (discretisation error ~ h / T).
        let at_tau = out[499].v;
        assert!((at_tau - (1.0 - (-1.0f64).exp())).abs() < 2e-3, "{at_tau}");
        let limited = VehicleModel { max_accel: 0.5, ..VehicleModel::IDEAL };
        let out = run(&limited, Twist::new(1.0, 0.0), 3.0);
        assert!((out[999].v - 0.5).abs() < 1e-9 && (out[2999].v - 1.0).abs() < 1e-9);
    }

    #[test]
    fn an_underdamped_turn_overshoots_as_second_order_theory_says_and_keeps_its_caps() {
        let zeta = 0.4;
        let model = VehicleModel { turn_time_constant: 0.3, turn_damping: zeta, ..VehicleModel::IDEAL };
        let out = run(&model, Twist::new(0.0, 1.0), 5.0);
        let peak = out.iter().map(|t| t.omega).fold(f64::MIN, f64::max);
        let theory = (-zeta * std::f64::consts::PI / (1.0 - zeta * zeta).sqrt()).exp();
        assert!((peak - 1.0 - theory).abs() < 0.01, "overshoot {} vs {theory}", peak - 1.0);
        assert!((out.last().unwrap().omega - 1.0).abs() < 1e-3, "settles on the set-point");
        let capped = VehicleModel { max_turn_rate: 0.8, max_turn_accel: 2.0, ..model };
        let out = run(&capped, Twist::new(0.0, 3.0), 3.0);
        assert!(out.iter().all(|t| t.omega <= 0.8 + 1e-12));
        assert!(out.windows(2).all(|w| (w[1].omega - w[0].omega).abs() <= 2.0 * H + 1e-12));
        let nan = run(&model, Twist::new(f64::NAN, 1.0), 0.1);
        assert!(nan.iter().all(|t| t.v == 0.0 && t.omega.abs() < 1e-12), "a NaN set-point is a stop");
    }
}
