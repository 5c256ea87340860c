//! Fitting a [`VehicleModel`] to a recorded set-point / response log, so that the simulator
//! (and the controller's command shaping) can be given a user's own vehicle.
//!
//! The log is what the HAL sent (set-points `(v, omega)`, each held until the next) and what
//! the vehicle reported (its measured `(v, omega)`), on one clock. The fit:
//! - the caps (`max_turn_rate`, `max_accel`, `max_turn_accel`) are the largest values the
//!   response showed, kept only where the log shows a cap at work: the commanded turn rate
//!   went 10 % beyond the largest one measured, or the fit without the acceleration cap is 10 %
//!   worse; any other cap stays infinite (unknown);
//! - the transport delay and the speed time constant minimise the RMS error of the simulated
//!   forward speed (the model of [`VehicleState::step`] driven by the set-points) against the
//!   measured one: a grid over the delay (0 to 1 s) and the time constant (0 to 3 s), then a
//!   finer grid around the best point;
//! - with that delay, the turn time constant and damping minimise the RMS error of the yaw
//!   rate in the same way (0 to 1 s, damping 0.2 to 2).
//!
//! A response that never moved (no forward-speed change, or no turn) leaves that part
//! unidentified: it is reported, not guessed. Over a gap of more than a second in the log the
//! simulation starts again from the measured response, so the fit's cost follows the logged
//! time, not the clock's span.

use crate::kinematics::Twist;
use crate::vehicle::{VehicleModel, VehicleState};

/// One set-point sent, or one response measured, at time `t` (s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time, s (any origin, one clock for the whole log).
    pub t: f64,
    /// Forward speed, m/s, and yaw rate, rad/s.
    pub twist: Twist,
}

/// A fitted vehicle and how well it matches the log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    /// The model (parts the log could not identify stay as in [`VehicleModel::IDEAL`]).
    pub model: VehicleModel,
    /// The speed part (delay, speed time constant) was identified.
    pub speed_identified: bool,
    /// The turn part (turn time constant, damping) was identified.
    pub turn_identified: bool,
    /// RMS error of the fitted model's forward speed, m/s, and of the ideal vehicle's.
    pub speed_rms: (f64, f64),
    /// RMS error of the fitted model's yaw rate, rad/s, and of the ideal vehicle's.
    pub turn_rms: (f64, f64),
}

/// Why a log cannot be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentifyError {
    /// Too few set-points or responses.
    #[error("the log has {setpoints} set-points and {responses} responses; at least 2 and 20 are needed")]
    TooShort {
        /// Set-points in the log.
        setpoints: usize,
        /// Responses in the log.
        responses: usize,
    },
    /// A time or value is not finite, or the times go backwards.
    #[error("{0}")]
    Malformed(String),
}

/// Integration step of the fit's simulations, s.
const STEP: f64 = 0.005;
/// A response whose speed (or yaw rate) varies less than this (m/s or rad/s) identifies nothing.
const MIN_EXCITATION: f64 = 0.05;
/// Over a gap of the log longer than this the simulation restarts from the measured response
/// (the vehicle did something the log does not show), s.
const MAX_GAP: f64 = 1.0;

/// Fits a model to `setpoints` and `responses` (each in time order).
pub fn identify(setpoints: &[Sample], responses: &[Sample]) -> Result<Fit, IdentifyError> {
    if setpoints.len() < 2 || responses.len() < 20 {
        return Err(IdentifyError::TooShort { setpoints: setpoints.len(), responses: responses.len() });
    }
    for (what, s) in [("set-point", setpoints), ("response", responses)] {
        if let Some((k, _)) = s.iter().enumerate().find(|(_, x)| !x.t.is_finite() || !x.twist.is_finite()) {
            return Err(IdentifyError::Malformed(format!("{what} {k} is not finite")));
        }
        if let Some(k) = s.windows(2).position(|w| w[1].t < w[0].t) {
            return Err(IdentifyError::Malformed(format!("{what} {} is earlier than the one before", k + 1)));
        }
    }
    let caps = observed_caps(responses);
    let mut model =
        VehicleModel { max_turn_rate: caps.0, max_accel: caps.1, max_turn_accel: caps.2, ..VehicleModel::IDEAL };
    let spread = |f: fn(&Twist) -> f64| {
        let (lo, hi) = responses
            .iter()
            .map(|r| f(&r.twist))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
        hi - lo
    };
    let speed_identified = spread(|u| u.v) >= MIN_EXCITATION;
    let turn_identified = spread(|u| u.omega) >= MIN_EXCITATION;
    let ideal_rms = rms(
        &VehicleModel {
            max_turn_rate: f64::INFINITY,
            max_accel: f64::INFINITY,
            max_turn_accel: f64::INFINITY,
            ..model
        },
        setpoints,
        responses,
    );
    if speed_identified {
        let (delay, tau) = best_on_grid((0.0, 1.0), (0.0, 3.0), |delay, tau| {
            rms(&VehicleModel { delay, speed_time_constant: tau, ..model }, setpoints, responses).0
        });
        model.delay = delay;
        model.speed_time_constant = tau;
    }
    if turn_identified {
        let (tau, zeta) = best_on_grid((0.0, 1.0), (0.2, 2.0), |tau, zeta| {
            rms(&VehicleModel { turn_time_constant: tau, turn_damping: zeta, ..model }, setpoints, responses).1
        });
        model.turn_time_constant = tau;
        model.turn_damping = zeta;
    }
    // A cap stays only where the log shows it: the commanded turn rate went beyond it, or the
    // fit without the acceleration cap is more than 10 % worse.
    let commanded_turn = setpoints.iter().map(|s| s.twist.omega.abs()).fold(0.0, f64::max);
    if !turn_identified || commanded_turn < 1.1 * model.max_turn_rate {
        model.max_turn_rate = f64::INFINITY;
    }
    let with_caps = rms(&model, setpoints, responses);
    let uncapped = rms(&VehicleModel { max_accel: f64::INFINITY, ..model }, setpoints, responses);
    if !speed_identified || uncapped.0 <= 1.1 * with_caps.0 {
        model.max_accel = f64::INFINITY;
    }
    let uncapped = rms(&VehicleModel { max_turn_accel: f64::INFINITY, ..model }, setpoints, responses);
    if !turn_identified || uncapped.1 <= 1.1 * with_caps.1 {
        model.max_turn_accel = f64::INFINITY;
    }
    let fitted = rms(&model, setpoints, responses);
    Ok(Fit {
        model,
        speed_identified,
        turn_identified,
        speed_rms: (fitted.0, ideal_rms.0),
        turn_rms: (fitted.1, ideal_rms.1),
    })
}

/// The largest yaw rate, acceleration and yaw acceleration the response shows (the last two
/// over 0.1 s at least, so that measurement noise does not count as acceleration); infinite
/// when the response never came near a cap (the caps are then unknown).
fn observed_caps(responses: &[Sample]) -> (f64, f64, f64) {
    let max_rate = responses.iter().map(|r| r.twist.omega.abs()).fold(0.0, f64::max);
    let (mut accel, mut turn_accel) = (0.0f64, 0.0f64);
    let mut j = 0;
    for (k, r) in responses.iter().enumerate() {
        while j < k && r.t - responses[j + 1].t >= 0.1 {
            j += 1;
        }
        let dt = r.t - responses[j].t;
        if j < k && dt >= 0.1 {
            accel = accel.max(((r.twist.v - responses[j].twist.v) / dt).abs());
            turn_accel = turn_accel.max(((r.twist.omega - responses[j].twist.omega) / dt).abs());
        }
    }
    let or_unknown = |x: f64| if x > 0.0 { x } else { f64::INFINITY };
    (or_unknown(max_rate), or_unknown(accel), or_unknown(turn_accel))
}

/// The RMS errors of forward speed and yaw rate of `model` driven by `setpoints` (held, from
/// rest at the first set-point's time) against `responses`.
fn rms(model: &VehicleModel, setpoints: &[Sample], responses: &[Sample]) -> (f64, f64) {
    let mut state = VehicleState::default();
    let mut now = setpoints[0].t;
    let (mut k, mut sum_v, mut sum_w, mut n) = (0usize, 0.0, 0.0, 0usize);
    for r in responses.iter().filter(|r| r.t >= setpoints[0].t) {
        if r.t - now > MAX_GAP {
            // Nothing was logged for a while: start again from what the vehicle reports.
            state = VehicleState { v: r.twist.v, omega: r.twist.omega, omega_rate: 0.0 };
            now = r.t;
            continue;
        }
        while now + STEP <= r.t {
            // The set-point in force at the vehicle: the last one sent `delay` ago.
            let arrived = now + STEP - model.delay;
            while k + 1 < setpoints.len() && setpoints[k + 1].t <= arrived {
                k += 1;
            }
            let target = if setpoints[k].t <= arrived { setpoints[k].twist } else { Twist::default() };
            state.step(model, target, STEP);
            now += STEP;
        }
        sum_v += (state.v - r.twist.v).powi(2);
        sum_w += (state.omega - r.twist.omega).powi(2);
        n += 1;
    }
    let n = n.max(1) as f64;
    ((sum_v / n).sqrt(), (sum_w / n).sqrt())
}

/// The point of `[x.0, x.1] x [y.0, y.1]` where `cost` is least: a 21 x 21 grid, then a 21 x
/// 21 grid over the cell around the best point, twice.
fn best_on_grid(x: (f64, f64), y: (f64, f64), cost: impl Fn(f64, f64) -> f64) -> (f64, f64) {
    const N: usize = 20;
    let (mut lo, mut hi) = ((x.0, y.0), (x.1, y.1));
    let mut best = (x.0, y.0, f64::INFINITY);
    for _ in 0..3 {
        let (hx, hy) = ((hi.0 - lo.0) / N as f64, (hi.1 - lo.1) / N as f64);
        for i in 0..=N {
            for j in 0..=N {
                let (a, b) = (lo.0 + hx * i as f64, lo.1 + hy * j as f64);
                let c = cost(a, b);
                if c < best.2 {
                    best = (a, b, c);
                }
            }
        }
        lo = ((best.0 - hx).max(x.0), (best.1 - hy).max(y.0));
        hi = ((best.0 + hx).min(x.1), (best.1 + hy).min(y.1));
    }
    (best.0, best.1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{rng, uniform};

    /// A log of `model` answering random steps of speed and turn rate: set-points at 50 Hz,
    /// responses at 20 Hz with measurement noise.
    fn log_of(model: &VehicleModel, seconds: f64, noise: f64, seed: u64) -> (Vec<Sample>, Vec<Sample>) {
        let mut g = rng(seed);
        let (mut setpoints, mut responses) = (Vec::new(), Vec::new());
        let mut state = VehicleState::default();
        let mut in_transit: Vec<Sample> = Vec::new();
        let mut held = Twist::default();
        let mut target = Twist::default();
        let h = 0.001;
        for k in 0..(seconds / h) as usize {
            let t = k as f64 * h;
            if k % 2000 == 0 {
                target = Twist::new(uniform(&mut g, -0.2, 0.6), uniform(&mut g, -2.5, 2.5));
            }
            if k % 20 == 0 {
                setpoints.push(Sample { t, twist: target });
                in_transit.push(Sample { t: t + model.delay, twist: target });
            }
            while in_transit.first().is_some_and(|s| s.t <= t + 1e-12) {
                held = in_transit.remove(0).twist;
            }
            let u = state.step(model, held, h);
            if k % 50 == 0 {
                let n = Twist::new(uniform(&mut g, -noise, noise), uniform(&mut g, -noise, noise));
                responses.push(Sample { t, twist: Twist::new(u.v + n.v, u.omega + n.omega) });
            }
        }
        (setpoints, responses)
    }

    #[test]
    fn recovers_a_lagged_capped_rover_from_its_log() {
        let rover = VehicleModel {
            delay: 0.1,
            speed_time_constant: 0.6,
            turn_time_constant: 0.1,
            turn_damping: 0.6,
            max_turn_rate: 2.06,
            max_accel: 1.0,
            max_turn_accel: 6.0,
        };
        let (s, r) = log_of(&rover, 60.0, 0.01, 3);
        let fit = identify(&s, &r).unwrap();
        let m = fit.model;
        assert!(fit.speed_identified && fit.turn_identified);
        assert!((m.delay - 0.1).abs() <= 0.02, "{m:?}");
        assert!((m.speed_time_constant - 0.6).abs() <= 0.06, "{m:?}");
        assert!((m.turn_time_constant - 0.1).abs() <= 0.02, "{m:?}");
        assert!((m.turn_damping - 0.6).abs() <= 0.1, "{m:?}");
        assert!((m.max_turn_rate - 2.06).abs() <= 0.05, "{m:?}");
        // The acceleration cap acts only for moments in this log: unknown, or found near 1.
        assert!(m.max_accel.is_infinite() || (0.8..=1.05).contains(&m.max_accel), "{m:?}");
        assert!(m.max_turn_accel <= 6.0 + 0.3 && m.max_turn_accel > 4.0, "{m:?}");
        // The fit explains the log to its noise; the ideal vehicle does not.
        assert!(fit.speed_rms.0 < 0.02 && fit.speed_rms.1 > 5.0 * fit.speed_rms.0, "{fit:?}");
        assert!(fit.turn_rms.0 < 0.05 && fit.turn_rms.1 > 5.0 * fit.turn_rms.0, "{fit:?}");
    }

    #[test]
    fn a_log_without_turns_leaves_the_turn_unidentified() {
        let (s, r) =
            log_of(&VehicleModel { delay: 0.2, speed_time_constant: 0.3, ..VehicleModel::IDEAL }, 30.0, 1e-6, 4);
        let no_turns = |v: Vec<Sample>| {
            v.into_iter().map(|x| Sample { twist: Twist::new(x.twist.v, 0.0), ..x }).collect::<Vec<_>>()
        };
        let fit = identify(&no_turns(s), &no_turns(r)).unwrap();
        assert!(fit.speed_identified && !fit.turn_identified, "{fit:?}");
        assert!(
            (fit.model.delay - 0.2).abs() <= 0.02 && (fit.model.speed_time_constant - 0.3).abs() <= 0.03,
            "{fit:?}"
        );
        assert_eq!((fit.model.turn_time_constant, fit.model.max_turn_rate), (0.0, f64::INFINITY));
        assert_eq!((fit.model.max_accel, fit.model.max_turn_accel), (f64::INFINITY, f64::INFINITY), "no cap acted");
    }

    #[test]
    fn a_gap_in_the_log_costs_nothing_and_changes_little() {
        let rover = VehicleModel { delay: 0.1, speed_time_constant: 0.5, ..VehicleModel::IDEAL };
        let (mut s, mut r) = log_of(&rover, 20.0, 0.005, 5);
        // A stop recorded long before the drive (a HAL started hours earlier).
        s.insert(0, Sample { t: -20_000.0, twist: Twist::default() });
        r.insert(0, Sample { t: -20_000.0, twist: Twist::default() });
        let fit = identify(&s, &r).unwrap();
        assert!(
            (fit.model.delay - 0.1).abs() <= 0.02 && (fit.model.speed_time_constant - 0.5).abs() <= 0.05,
            "{fit:?}"
        );
    }

    #[test]
    fn bad_logs_are_errors() {
        let ok = Sample { t: 0.0, twist: Twist::default() };
        assert!(matches!(identify(&[ok], &[ok; 30]), Err(IdentifyError::TooShort { .. })));
        let mut r = vec![ok; 30];
        r[5].t = f64::NAN;
        assert!(matches!(identify(&[ok, ok], &r), Err(IdentifyError::Malformed(_))));
        let mut r: Vec<Sample> = (0..30).map(|k| Sample { t: k as f64, ..ok }).collect();
        r[7].t = 1.0;
        assert!(matches!(identify(&[ok, ok], &r), Err(IdentifyError::Malformed(_))));
    }
}
