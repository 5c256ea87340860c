//! Turning the raw schema into a [`Config`], checking every value once.

use crate::error::{ConfigError, ConfigErrorKind, line_col};
use crate::geometry::MapGeometry;
use crate::map::{Bounds, Map, Obstacle, self_intersection};
use crate::model::*;
use crate::raw::*;
use crate::span::{Seg, find, render};
use formation_control::automaton::FormationSpec;
use formation_control::kinematics::Pose;
use formation_control::laws::ll::LlSlot;
use formation_control::laws::lpsi::LPsiSlot;
use formation_control::params::{AutomatonKind, Params, RobotParams};
use formation_control::vec2::Vec2;
use std::collections::HashMap;

/// Where a document came from, for error locations.
pub(crate) struct Source<'a> {
    pub file: &'a str,
    pub text: &'a str,
}

impl Source<'_> {
    pub fn error(&self, path: &[Seg], kind: ConfigErrorKind) -> ConfigError {
        let location = find(self.text, path).map(|off| line_col(self.text, off));
        ConfigError { file: self.file.to_string(), location, path: render(path), kind }
    }

    fn invalid(&self, path: &[Seg], msg: impl Into<String>) -> ConfigError {
        self.error(path, ConfigErrorKind::Invalid(msg.into()))
    }
}

/// Parses and type-checks a document into `T`, reporting serde's error with its path and span.
pub(crate) fn parse<T: serde::de::DeserializeOwned>(src: &Source<'_>) -> Result<T, ConfigError> {
    let de = toml::Deserializer::parse(src.text).map_err(|e| {
        let location = e.span().map(|s| line_col(src.text, s.start));
        ConfigError {
            file: src.file.to_string(),
            location,
            path: String::new(),
            kind: ConfigErrorKind::Schema(e.message().trim().to_string()),
        }
    })?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        let location = inner.span().map(|s| line_col(src.text, s.start));
        ConfigError {
            file: src.file.to_string(),
            location,
            path: if path == "." { String::new() } else { path },
            kind: ConfigErrorKind::Schema(inner.message().trim().to_string()),
        }
    })
}

/// Checks that `v` is finite and positive.
fn positive(src: &Source<'_>, path: &[Seg], v: f64) -> Result<f64, ConfigError> {
    if !v.is_finite() {
        return Err(src.invalid(path, format!("must be a finite number, got {v}")));
    }
    if v <= 0.0 {
        return Err(src.invalid(path, format!("must be positive, got {v}")));
    }
    Ok(v)
}

fn finite(src: &Source<'_>, path: &[Seg], v: f64) -> Result<f64, ConfigError> {
    if v.is_finite() { Ok(v) } else { Err(src.invalid(path, format!("must be a finite number, got {v}"))) }
}

fn non_negative(src: &Source<'_>, path: &[Seg], v: f64) -> Result<f64, ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(src.invalid(path, format!("must be a finite number >= 0, got {v}")))
    }
}

fn with(path: &[Seg], more: &[Seg]) -> Vec<Seg> {
    let mut p = path.to_vec();
    p.extend_from_slice(more);
    p
}

/// Applies an optional positive override at `path`.
fn opt_pos(src: &Source<'_>, path: &[Seg], v: Option<f64>, default: f64) -> Result<f64, ConfigError> {
    match v {
        Some(v) => positive(src, path, v),
        None => Ok(default),
    }
}

/// Longest transport delay of a vehicle model, s.
const MAX_VEHICLE_DELAY: f64 = 1.0;
/// Longest time constant of a vehicle model, s.
const MAX_VEHICLE_TIME_CONSTANT: f64 = 10.0;

/// A vehicle model: `raw` over `base`; delays and time constants from 0, damping above 0,
/// limits positive (absent: none).
fn vehicle_model(
    src: &Source<'_>,
    path: &[Seg],
    raw: &RawVehicle,
    base: VehicleModel,
) -> Result<VehicleModel, ConfigError> {
    let p = |k: &'static str| with(path, &[Seg::Key(k)]);
    let within = |k: &'static str, v: Option<f64>, default: f64, max: f64| -> Result<f64, ConfigError> {
        match v {
            None => Ok(default),
            Some(v) if v.is_finite() && (0.0..=max).contains(&v) => Ok(v),
            Some(v) => Err(src.invalid(&p(k), format!("must be 0 to {max} s, got {v}"))),
        }
    };
    Ok(VehicleModel {
        delay: within("delay", raw.delay, base.delay, MAX_VEHICLE_DELAY)?,
        speed_time_constant: within(
            "speed_time_constant",
            raw.speed_time_constant,
            base.speed_time_constant,
            MAX_VEHICLE_TIME_CONSTANT,
        )?,
        turn_time_constant: within(
            "turn_time_constant",
            raw.turn_time_constant,
            base.turn_time_constant,
            MAX_VEHICLE_TIME_CONSTANT,
        )?,
        turn_damping: opt_pos(src, &p("turn_damping"), raw.turn_damping, base.turn_damping)?,
        max_turn_rate: opt_pos(src, &p("max_turn_rate"), raw.max_turn_rate, base.max_turn_rate)?,
        max_accel: opt_pos(src, &p("max_accel"), raw.max_accel, base.max_accel)?,
        max_turn_accel: opt_pos(src, &p("max_turn_accel"), raw.max_turn_accel, base.max_turn_accel)?,
    })
}

fn body_params(src: &Source<'_>, path: &[Seg], body: &RawBody, base: RobotParams) -> Result<RobotParams, ConfigError> {
    let p = |k: &'static str| with(path, &[Seg::Key(k)]);
    Ok(RobotParams {
        radius: opt_pos(src, &p("radius"), body.radius, base.radius)?,
        track_width: opt_pos(src, &p("track_width"), body.track_width, base.track_width)?,
        wheel_radius: opt_pos(src, &p("wheel_radius"), body.wheel_radius, base.wheel_radius)?,
        max_wheel_speed: opt_pos(src, &p("max_wheel_speed"), body.max_wheel_speed, base.max_wheel_speed)?,
        max_wheel_accel: opt_pos(src, &p("max_wheel_accel"), body.max_wheel_accel, base.max_wheel_accel)?,
        a: opt_pos(src, &p("offset"), body.offset, base.a)?,
        max_point_speed: opt_pos(src, &p("max_point_speed"), body.max_point_speed, base.max_point_speed)?,
    })
}

/// Loop-wide gains and thresholds, with the spec defaults where absent.
struct Gains {
    params: Params,
    leader_speed: f64,
    follower_speed: f64,
    d_safe_set: bool,
    control: ControlConfig,
}

fn gains(src: &Source<'_>, raw: Option<&RawControl>) -> Result<Gains, ConfigError> {
    let mut params = Params::default();
    let mut control = ControlConfig {
        rate_hz: 100.0,
        automaton: AutomatonKind::Sliding,
        channel_layout: ChannelLayout::PerRobot,
        sync: LoopSync::Clock,
        sync_window: 0.25 / 100.0,
        sensing_range: 3.0,
        command_timeout: 0.5,
        realtime: RealtimeConfig::default(),
    };
    let (mut leader_speed, mut follower_speed) = (0.40, 0.60);
    let mut d_safe_set = false;
    let Some(raw) = raw else {
        params.obstacle.min_dwell_ticks = dwell_ticks(DEFAULT_MIN_DWELL, control.rate_hz);
        params.obstacle.switch_window_ticks = dwell_ticks(SWITCH_WINDOW, control.rate_hz);
        params.nav.stall_ticks = dwell_ticks(DEFAULT_STALL_TIME, control.rate_hz);
        return Ok(Gains { params, leader_speed, follower_speed, d_safe_set, control });
    };
    let mut min_dwell = DEFAULT_MIN_DWELL;
    let mut stall_time = DEFAULT_STALL_TIME;
    let top = |k: &'static str| [Seg::Key("control"), Seg::Key(k)];
    let c = |k: &'static str, j: &'static str| vec![Seg::Key("control"), Seg::Key(k), Seg::Key(j)];
    if let Some(rate) = raw.rate_hz {
        let path = [Seg::Key("control"), Seg::Key("rate_hz")];
        if !rate.is_finite() || !(1.0..=2000.0).contains(&rate) {
            return Err(src.invalid(&path, format!("control rate must be between 1 and 2000 Hz, got {rate}")));
        }
        control.rate_hz = rate;
    }
    if let Some(a) = &raw.automaton {
        control.automaton = parse_automaton(a).ok_or_else(|| {
            src.invalid(
                &[Seg::Key("control"), Seg::Key("automaton")],
                format!("unknown automaton `{a}`, expected `sliding` or `naive`"),
            )
        })?;
    }
    control.sync_window = control.period() / 4.0;
    if let Some(m) = &raw.sync {
        control.sync = parse_loop_sync(m)
            .ok_or_else(|| src.invalid(&top("sync"), format!("unknown sync `{m}`, expected `clock` or `state`")))?;
    }
    if let Some(w) = raw.sync_window {
        let half = control.period() / 2.0;
        if !(w.is_finite() && w > 0.0 && w <= half) {
            return Err(src.invalid(
                &top("sync_window"),
                format!("sync_window must be in (0, {half}] s (half the control period), got {w}"),
            ));
        }
        control.sync_window = w;
    }
    if let Some(l) = &raw.channel_layout {
        control.channel_layout = parse_channel_layout(l).ok_or_else(|| {
            src.invalid(
                &[Seg::Key("control"), Seg::Key("channel_layout")],
                format!("unknown channel layout `{l}`, expected `per-robot` or `fleet`"),
            )
        })?;
    }
    if let Some(n) = &raw.nav {
        params.nav.c1 = opt_pos(src, &c("nav", "c1"), n.c1, params.nav.c1)?;
        params.nav.c2 = opt_pos(src, &c("nav", "c2"), n.c2, params.nav.c2)?;
        params.nav.subgoal_distance =
            opt_pos(src, &c("nav", "subgoal_distance"), n.subgoal_distance, params.nav.subgoal_distance)?;
        params.nav.arrive_tolerance =
            opt_pos(src, &c("nav", "arrive_tolerance"), n.arrive_tolerance, params.nav.arrive_tolerance)?;
        leader_speed = opt_pos(src, &c("nav", "leader_max_point_speed"), n.leader_max_point_speed, leader_speed)?;
        stall_time = opt_pos(src, &c("nav", "stall_time"), n.stall_time, stall_time)?;
        params.nav.progress_step = opt_pos(src, &c("nav", "progress_step"), n.progress_step, params.nav.progress_step)?;
        follower_speed =
            opt_pos(src, &c("nav", "follower_max_point_speed"), n.follower_max_point_speed, follower_speed)?;
        params.nav.pace_near = opt_pos(src, &c("nav", "pace_near"), n.pace_near, params.nav.pace_near)?;
        params.nav.pace_far = opt_pos(src, &c("nav", "pace_far"), n.pace_far, params.nav.pace_far)?;
        params.nav.pace_floor = opt_pos(src, &c("nav", "pace_floor"), n.pace_floor, params.nav.pace_floor)?;
        if params.nav.pace_far <= params.nav.pace_near {
            return Err(src.invalid(
                &c("nav", "pace_far"),
                format!("pace_far ({}) must be beyond pace_near ({})", params.nav.pace_far, params.nav.pace_near),
            ));
        }
        if params.nav.pace_floor > 1.0 {
            return Err(src.invalid(
                &c("nav", "pace_floor"),
                format!(
                    "pace_floor is a fraction of the leader's speed (0 to 1, 1: no pace law), got {}",
                    params.nav.pace_floor
                ),
            ));
        }
    }
    if let Some(f) = &raw.formation {
        let g = &mut params.formation;
        g.k_l = opt_pos(src, &c("formation", "k_l"), f.k_l, g.k_l)?;
        g.k_psi = opt_pos(src, &c("formation", "k_psi"), f.k_psi, g.k_psi)?;
        g.k_ll = opt_pos(src, &c("formation", "k_ll"), f.k_ll, g.k_ll)?;
        g.l_min = opt_pos(src, &c("formation", "l_min"), f.l_min, g.l_min)?;
        g.l_hys = opt_pos(src, &c("formation", "l_hys"), f.l_hys, g.l_hys)?;
        g.eps_sing = opt_pos(src, &c("formation", "eps_sing"), f.eps_sing, g.eps_sing)?;
        g.lambda0 = opt_pos(src, &c("formation", "lambda0"), f.lambda0, g.lambda0)?;
        if g.eps_sing >= 1.0 {
            return Err(src.invalid(&c("formation", "eps_sing"), "must be below 1 (|det| of unit rows is at most 1)"));
        }
        g.align_at_rest = f.align_at_rest.unwrap_or(g.align_at_rest);
        g.align_tolerance = opt_pos(src, &c("formation", "align_tolerance"), f.align_tolerance, g.align_tolerance)?;
        if g.align_tolerance > 0.5 {
            return Err(src.invalid(
                &c("formation", "align_tolerance"),
                format!("align_tolerance is a heading tolerance in radians (at most 0.5), got {}", g.align_tolerance),
            ));
        }
    }
    if let Some(o) = &raw.obstacle {
        let g = &mut params.obstacle;
        if let Some(d) = o.d_safe {
            g.d_safe = positive(src, &c("obstacle", "d_safe"), d)?;
            d_safe_set = true;
        }
        g.d_act = opt_pos(src, &c("obstacle", "d_act"), o.d_act, g.d_act)?;
        g.d_off = opt_pos(src, &c("obstacle", "d_off"), o.d_off, g.d_off)?;
        g.c1_obs = opt_pos(src, &c("obstacle", "c1"), o.c1, g.c1_obs)?;
        g.c2_obs = opt_pos(src, &c("obstacle", "c2"), o.c2, g.c2_obs)?;
        g.r1_max = opt_pos(src, &c("obstacle", "r1_max"), o.r1_max, g.r1_max)?;
        g.eta_b = opt_pos(src, &c("obstacle", "eta_b"), o.eta_b, g.eta_b)?;
        g.h_p = opt_pos(src, &c("obstacle", "h_p"), o.h_p, g.h_p)?;
        g.eps_sigma = opt_pos(src, &c("obstacle", "eps_sigma"), o.eps_sigma, g.eps_sigma)?;
        g.h_close = opt_pos(src, &c("obstacle", "h_close"), o.h_close, g.h_close)?;
        control.sensing_range = opt_pos(src, &c("obstacle", "sensing_range"), o.sensing_range, control.sensing_range)?;
        g.look_ahead = opt_pos(src, &c("obstacle", "look_ahead"), o.look_ahead, g.look_ahead)?;
        if let Some(d) = o.min_dwell {
            if !(d.is_finite() && (0.0..=5.0).contains(&d)) {
                return Err(src.invalid(&c("obstacle", "min_dwell"), format!("min_dwell must be 0 to 5 s, got {d}")));
            }
            min_dwell = d;
        }
        if g.d_off <= g.d_act {
            return Err(
                src.invalid(&c("obstacle", "d_off"), format!("d_off ({}) must exceed d_act ({})", g.d_off, g.d_act))
            );
        }
        if control.sensing_range < g.d_off {
            return Err(src.invalid(
                &c("obstacle", "sensing_range"),
                format!(
                    "sensing_range ({} m) must be at least d_off ({} m): the obstacle law would not see what it avoids, and the safety filter holds a robot still that sees no farther than its reach",
                    control.sensing_range, g.d_off
                ),
            ));
        }
    }
    if let Some(s) = &raw.slide {
        let g = &mut params.slide;
        g.speed = opt_pos(src, &c("slide", "speed"), s.speed, g.speed)?;
        g.min_follower_speed =
            opt_pos(src, &c("slide", "min_follower_speed"), s.min_follower_speed, g.min_follower_speed)?;
        g.k_s = opt_pos(src, &c("slide", "k_s"), s.k_s, g.k_s)?;
    }
    if let Some(f) = &raw.failsafe {
        params.failsafe.stale_after =
            opt_pos(src, &c("failsafe", "stale_after"), f.stale_after, params.failsafe.stale_after)?;
        if let Some(n) = f.fresh_ticks {
            if n == 0 {
                return Err(src.invalid(&c("failsafe", "fresh_ticks"), "must be at least 1"));
            }
            params.failsafe.fresh_ticks = n;
        }
        control.command_timeout =
            opt_pos(src, &c("failsafe", "command_timeout"), f.command_timeout, control.command_timeout)?;
    }
    if let Some(rt) = &raw.realtime {
        if let Some(p) = rt.fifo_priority
            && !(1..=99).contains(&p)
        {
            return Err(
                src.invalid(&c("realtime", "fifo_priority"), format!("SCHED_FIFO priority must be 1 to 99, got {p}"))
            );
        }
        let spin = rt.spin.unwrap_or(0.0);
        let period = control.period();
        if !(spin.is_finite() && (0.0..=period).contains(&spin)) {
            return Err(src.invalid(
                &c("realtime", "spin"),
                format!("spin must be between 0 and the control period ({period} s), got {spin}"),
            ));
        }
        if let Some(us) = rt.cpu_dma_latency_us
            && us > MAX_CPU_DMA_LATENCY_US
        {
            return Err(src.invalid(
                &c("realtime", "cpu_dma_latency_us"),
                format!("cpu_dma_latency_us must be 0 to {MAX_CPU_DMA_LATENCY_US} (2000 s), got {us}"),
            ));
        }
        control.realtime = RealtimeConfig {
            fifo_priority: rt.fifo_priority,
            lock_memory: rt.lock_memory.unwrap_or(false),
            cpu: rt.cpu,
            spin,
            cpu_dma_latency_us: rt.cpu_dma_latency_us,
        };
    }
    let period = control.period();
    if params.failsafe.stale_after <= period {
        return Err(src.invalid(
            &c("failsafe", "stale_after"),
            format!("stale_after ({} s) must exceed the control period ({period} s)", params.failsafe.stale_after),
        ));
    }
    if let Some(sf) = &raw.safety {
        let g = &mut params.safety;
        g.enabled = sf.enabled.unwrap_or(g.enabled);
        if let Some(m) = sf.margin {
            if !(m.is_finite() && (0.0..=1.0).contains(&m)) {
                return Err(src.invalid(&c("safety", "margin"), format!("margin must be 0 to 1 m, got {m}")));
            }
            g.margin = m;
        }
        g.gain = opt_pos(src, &c("safety", "gain"), sf.gain, g.gain)?;
        g.max_age = opt_pos(src, &c("safety", "max_age"), sf.max_age, g.max_age)?;
    }
    params.obstacle.min_dwell_ticks = dwell_ticks(min_dwell, control.rate_hz);
    params.obstacle.switch_window_ticks = dwell_ticks(SWITCH_WINDOW, control.rate_hz);
    params.nav.stall_ticks = dwell_ticks(stall_time, control.rate_hz);
    params.automaton = control.automaton;
    params.unshaped = raw.shape_commands.is_some_and(|shape| !shape);
    Ok(Gains { params, leader_speed, follower_speed, d_safe_set, control })
}

/// Default time without progress after which a leader has stalled, s.
const DEFAULT_STALL_TIME: f64 = 20.0;

/// Default minimum dwell of the sliding automaton's obstacle phases, s.
const DEFAULT_MIN_DWELL: f64 = 0.4;

/// The window of the sliding automaton's switch budget, s: the Zeno-burst window of spec §7.5.
const SWITCH_WINDOW: f64 = 1.0;

/// A dwell time in whole ticks (rounded up) at `rate_hz`.
fn dwell_ticks(seconds: f64, rate_hz: f64) -> u32 {
    (seconds * rate_hz - 1e-9).ceil().max(0.0) as u32
}

/// `clock` or `state`.
pub fn parse_loop_sync(s: &str) -> Option<LoopSync> {
    [LoopSync::Clock, LoopSync::State].into_iter().find(|l| l.name() == s)
}

/// `per-robot` or `fleet`.
pub fn parse_channel_layout(s: &str) -> Option<ChannelLayout> {
    [ChannelLayout::PerRobot, ChannelLayout::Fleet].into_iter().find(|l| l.name() == s)
}

/// `sliding` or `naive`.
pub fn parse_automaton(s: &str) -> Option<AutomatonKind> {
    match s {
        "sliding" => Some(AutomatonKind::Sliding),
        "naive" => Some(AutomatonKind::Naive),
        _ => None,
    }
}

fn pose(src: &Source<'_>, path: &[Seg], s: [f64; 3]) -> Result<Pose, ConfigError> {
    for v in s {
        finite(src, path, v)?;
    }
    Ok(Pose::new(s[0], s[1], s[2]))
}

fn point(src: &Source<'_>, path: &[Seg], p: [f64; 2]) -> Result<Vec2, ConfigError> {
    finite(src, path, p[0])?;
    finite(src, path, p[1])?;
    Ok(Vec2::new(p[0], p[1]))
}

/// Validates bounds and obstacles. `root` is the path of the map table (`[]` in a map file).
pub(crate) fn map(
    src: &Source<'_>,
    root: &[Seg],
    bounds: &RawBounds,
    obstacles: &[RawObstacle],
) -> Result<Map, ConfigError> {
    let bpath = with(root, &[Seg::Key("bounds")]);
    let min = point(src, &with(&bpath, &[Seg::Key("min")]), bounds.min)?;
    let max = point(src, &with(&bpath, &[Seg::Key("max")]), bounds.max)?;
    if max.x <= min.x || max.y <= min.y {
        return Err(
            src.invalid(&bpath, format!("bounds max {max:?} must exceed min {min:?} on both axes").replace("\n", ""))
        );
    }
    let bounds = Bounds { min, max };
    let mut out = Vec::with_capacity(obstacles.len());
    for (i, o) in obstacles.iter().enumerate() {
        let opath = with(root, &[Seg::Key("obstacles"), Seg::Index(i)]);
        let ob = match o {
            RawObstacle::Circle(c) => {
                let cpath = with(&opath, &[Seg::Key("circle")]);
                let center = point(src, &with(&cpath, &[Seg::Key("center")]), c.center)?;
                let radius = positive(src, &with(&cpath, &[Seg::Key("radius")]), c.radius)?;
                Obstacle::Circle { center, radius }
            }
            RawObstacle::Polygon(vs) => {
                let ppath = with(&opath, &[Seg::Key("polygon")]);
                if vs.len() < 3 {
                    return Err(src.invalid(&ppath, format!("a polygon needs at least 3 points, got {}", vs.len())));
                }
                let vertices = vs.iter().map(|v| point(src, &ppath, *v)).collect::<Result<Vec<_>, _>>()?;
                if let Some((a, b)) = self_intersection(&vertices) {
                    return Err(src.invalid(&ppath, format!("polygon self-intersects: edge {a} crosses edge {b}")));
                }
                if crate::map::signed_area2(&vertices).abs() < 1e-12 {
                    return Err(src.invalid(&ppath, "polygon has zero area"));
                }
                Obstacle::Polygon { vertices }
            }
        };
        let (lo, hi) = ob.aabb();
        if !bounds.contains(lo) || !bounds.contains(hi) {
            return Err(src.invalid(&opath, "obstacle lies (partly) outside the map bounds"));
        }
        out.push(ob);
    }
    Ok(Map { bounds, obstacles: out })
}

/// Resolves `[map] origin` and `frame`.
fn map_frame(src: &Source<'_>, raw: Option<&RawMapSection>) -> Result<MapFrame, ConfigError> {
    let Some(raw) = raw else { return Ok(MapFrame::Unspecified) };
    let origin = match raw.origin {
        None => None,
        Some(o) => {
            let path = [Seg::Key("map"), Seg::Key("origin")];
            let alt = o.alt.unwrap_or(0.0);
            if !(o.lat.is_finite() && o.lon.is_finite() && alt.is_finite()) || o.lat.abs() > 90.0 || o.lon.abs() > 180.0
            {
                return Err(src.invalid(
                    &path,
                    "origin must be { lat = degrees (-90..90), lon = degrees (-180..180), alt = metres (optional) }",
                ));
            }
            if o.lat.abs() > 89.0 {
                return Err(src.invalid(&path, "a map origin within 1 degree of a pole is not supported"));
            }
            Some(GeoPoint { lat: o.lat, lon: o.lon, alt })
        }
    };
    let path = [Seg::Key("map"), Seg::Key("frame")];
    match (raw.frame.as_deref(), origin) {
        (None, None) => Ok(MapFrame::Unspecified),
        (None | Some("geodetic"), Some(o)) => Ok(MapFrame::Geodetic(o)),
        (Some("geodetic"), None) => Err(src.invalid(&path, "frame = \"geodetic\" needs `origin = { lat, lon }`")),
        (Some("local"), o) => Ok(MapFrame::Local(o)),
        (Some(other), _) => {
            Err(src.invalid(&path, format!("unknown frame `{other}`, expected `geodetic` (with `origin`) or `local`")))
        }
    }
}

/// Resolves `[map]`: a file (read through `read_map`) or inline tables.
fn map_section(
    src: &Source<'_>,
    raw: Option<&RawMapSection>,
    read_map: &mut dyn FnMut(&str) -> Result<Map, ConfigError>,
) -> Result<Map, ConfigError> {
    let root = [Seg::Key("map")];
    let Some(raw) = raw else {
        return Err(src.invalid(&[], "missing `[map]`: give `file = \"...\"` or inline `bounds` and `obstacles`"));
    };
    match (&raw.file, &raw.bounds, &raw.obstacles) {
        (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
            Err(src.invalid(&root, "give either `file` or inline `bounds`/`obstacles`, not both"))
        }
        (Some(f), None, None) => read_map(f),
        (None, Some(b), obstacles) => map(src, &root, b, obstacles.as_deref().unwrap_or(&[])),
        (None, None, _) => Err(src.invalid(&root, "missing `bounds` (or `file`)")),
    }
}

fn hal(src: &Source<'_>, path: &[Seg], raw: Option<&RawHal>) -> Result<HalConfig, ConfigError> {
    match raw {
        None | Some(RawHal::Sim) => Ok(HalConfig::Sim),
        Some(RawHal::Mavlink {
            url,
            system_id,
            component_id,
            arm,
            set_guided,
            command_message,
            hold_on_stop,
            command_rate_hz,
            keep_alive,
            telemetry_rate_hz,
            start_tolerance,
            start_heading_tolerance,
            vehicle_check,
        }) => {
            check_mavlink_url(url).map_err(|m| src.invalid(&with(path, &[Seg::Key("url")]), m))?;
            if *system_id == 0 {
                return Err(
                    src.invalid(&with(path, &[Seg::Key("system_id")]), "system id 0 is the broadcast id; use 1 to 255")
                );
            }
            let command = match command_message.as_deref() {
                None | Some("position_target") => CommandMessage::PositionTarget,
                Some("attitude_target") => CommandMessage::AttitudeTarget,
                Some(other) => {
                    return Err(src.invalid(
                        &with(path, &[Seg::Key("command_message")]),
                        format!("unknown command message `{other}`, expected `position_target` or `attitude_target`"),
                    ));
                }
            };
            if command == CommandMessage::AttitudeTarget && *vehicle_check == Some(false) {
                return Err(src.invalid(
                    &with(path, &[Seg::Key("command_message")]),
                    "`attitude_target` needs `vehicle_check = true`: ArduPilot Rover drives a throttle of 1 at WP_SPEED, which the vehicle check reads",
                ));
            }
            let mut out = MavlinkHalConfig::new(url.clone(), *system_id);
            let p = |k: &'static str| with(path, &[Seg::Key(k)]);
            let rate = |k: &'static str, v: Option<f64>, default: f64| -> Result<f64, ConfigError> {
                let v = opt_pos(src, &p(k), v, default)?;
                if v > 50.0 {
                    return Err(src.invalid(&p(k), format!("{v} Hz is above 50 Hz, ArduPilot's loop rate")));
                }
                Ok(v)
            };
            out.command_rate_hz = rate("command_rate_hz", *command_rate_hz, out.command_rate_hz)?;
            out.telemetry_rate_hz = rate("telemetry_rate_hz", *telemetry_rate_hz, out.telemetry_rate_hz)?;
            out.keep_alive = opt_pos(src, &p("keep_alive"), *keep_alive, out.keep_alive)?;
            if out.keep_alive > MAX_KEEP_ALIVE_S {
                return Err(src.invalid(
                    &p("keep_alive"),
                    format!(
                        "{} s is longer than {MAX_KEEP_ALIVE_S} s, half of ArduPilot Rover's 3 s GUIDED timeout: one lost set-point would stop the rover",
                        out.keep_alive
                    ),
                ));
            }
            out.start_tolerance = opt_pos(src, &p("start_tolerance"), *start_tolerance, out.start_tolerance)?;
            out.start_heading_tolerance =
                opt_pos(src, &p("start_heading_tolerance"), *start_heading_tolerance, out.start_heading_tolerance)?;
            out.component_id = component_id.unwrap_or(1);
            if out.component_id == 0 {
                return Err(src.invalid(
                    &p("component_id"),
                    "component id 0 addresses every component; the autopilot is 1 (MAV_COMP_ID_AUTOPILOT1)",
                ));
            }
            out.arm = arm.unwrap_or(true);
            out.set_guided = set_guided.unwrap_or(true);
            out.command = command;
            out.hold_on_stop = hold_on_stop.unwrap_or(true);
            out.vehicle_check = vehicle_check.unwrap_or(true);
            Ok(HalConfig::Mavlink(out))
        }
    }
}

/// Checks the form of a MAVLink connection URL.
pub fn check_mavlink_url(url: &str) -> Result<(), String> {
    let (scheme, rest) =
        url.split_once(':').ok_or_else(|| format!("`{url}` is not a MAVLink URL (like udpin:0.0.0.0:14550)"))?;
    match scheme {
        "udpin" | "udpout" | "udpbcast" | "tcpin" | "tcpout" => {
            let (host, port) =
                rest.rsplit_once(':').ok_or_else(|| format!("`{url}` needs HOST:PORT after `{scheme}:`"))?;
            if host.is_empty() {
                return Err(format!("`{url}` has an empty host"));
            }
            port.parse::<u16>().map_err(|_| format!("`{url}` has a bad port `{port}`"))?;
            Ok(())
        }
        "serial" => {
            let (port, baud) =
                rest.rsplit_once(':').ok_or_else(|| format!("`{url}` needs PORT:BAUD after `serial:`"))?;
            if port.is_empty() {
                return Err(format!("`{url}` has an empty serial port"));
            }
            match baud.parse::<u32>() {
                Ok(b) if b > 0 => Ok(()),
                _ => Err(format!("`{url}` has a bad baud rate `{baud}`")),
            }
        }
        other => Err(format!(
            "unknown MAVLink scheme `{other}` in `{url}`: use udpin, udpout, udpbcast, tcpin, tcpout or serial"
        )),
    }
}

fn slot(src: &Source<'_>, path: &[Seg], raw: Option<&RawSlot>, leaders: usize) -> Result<FormationSpec, ConfigError> {
    let spath = with(path, &[Seg::Key("slot")]);
    let Some(s) = raw else {
        return Err(src.invalid(path, "a follower needs a `slot` (l_d and psi_d, or l13_d and l23_d)"));
    };
    match (leaders, s) {
        (1, RawSlot { l_d: Some(l), psi_d: Some(psi), l13_d: None, l23_d: None }) => {
            Ok(FormationSpec::LPsi(LPsiSlot {
                l_d: positive(src, &with(&spath, &[Seg::Key("l_d")]), *l)?,
                psi_d: formation_control::angle::wrap(finite(src, &with(&spath, &[Seg::Key("psi_d")]), *psi)?),
            }))
        }
        (2, RawSlot { l13_d: Some(a), l23_d: Some(b), l_d: None, psi_d: None }) => Ok(FormationSpec::Ll(LlSlot {
            l13_d: positive(src, &with(&spath, &[Seg::Key("l13_d")]), *a)?,
            l23_d: positive(src, &with(&spath, &[Seg::Key("l23_d")]), *b)?,
        })),
        (1, _) => Err(src.invalid(&spath, "one leader: the slot is l-psi and needs exactly `l_d` and `psi_d`")),
        _ => Err(src.invalid(&spath, "two leaders: the slot is l-l and needs exactly `l13_d` and `l23_d`")),
    }
}

/// Validates a whole document. `read_map` loads a map file named in `[map] file`.
pub(crate) fn config(
    src: &Source<'_>,
    raw: RawConfig,
    read_map: &mut dyn FnMut(&str) -> Result<Map, ConfigError>,
) -> Result<Config, ConfigError> {
    let g = gains(src, raw.control.as_ref())?;
    let base_body = body_params(
        src,
        &[Seg::Key("body")],
        raw.body.as_ref().unwrap_or(&RawBody::default()),
        RobotParams::default(),
    )?;
    let base_vehicle = vehicle_model(
        src,
        &[Seg::Key("vehicle")],
        raw.vehicle.as_ref().unwrap_or(&RawVehicle::default()),
        VehicleModel::IDEAL,
    )?;
    if raw.robots.is_empty() {
        return Err(src.invalid(&[], "the fleet has no robots: add `[[robots]]` tables"));
    }
    let mut index: HashMap<&str, usize> = HashMap::new();
    for (i, r) in raw.robots.iter().enumerate() {
        let path = [Seg::Key("robots"), Seg::Index(i), Seg::Key("id")];
        if r.id.is_empty()
            || r.id.len() > 32
            || !r.id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(src.invalid(&path, format!("robot id `{}` must be 1 to 32 characters of [A-Za-z0-9_-]", r.id)));
        }
        if let Some(&j) = index.get(r.id.as_str()) {
            return Err(src.invalid(&path, format!("duplicate robot id `{}` (also robots[{j}])", r.id)));
        }
        index.insert(&r.id, i);
    }
    let map = map_section(src, raw.map.as_ref(), read_map)?;
    let geometry = MapGeometry::new(&map);
    let mut robots = Vec::with_capacity(raw.robots.len());
    for (i, r) in raw.robots.iter().enumerate() {
        let path = vec![Seg::Key("robots"), Seg::Index(i)];
        let mut body = base_body;
        body.max_point_speed = match r.role {
            RawRole::Leader => g.leader_speed,
            RawRole::Follower => g.follower_speed,
        };
        if let Some(b) = raw.body.as_ref().and_then(|b| b.max_point_speed) {
            body.max_point_speed = b;
        }
        let body =
            body_params(src, &with(&path, &[Seg::Key("body")]), r.body.as_ref().unwrap_or(&RawBody::default()), body)?;
        if body.a >= body.radius {
            return Err(src.invalid(
                &with(&path, &[Seg::Key("body"), Seg::Key("offset")]),
                format!("offset a ({}) must be smaller than the body radius R ({})", body.a, body.radius),
            ));
        }
        let mut params = g.params;
        params.robot = body;
        if !g.d_safe_set {
            // 2R (spec), and never inside the safety filter's body reach R + a + margin.
            params.obstacle.d_safe = (2.0 * body.radius).max(body.radius + body.a + params.safety.margin);
        }
        if params.obstacle.d_act <= params.obstacle.d_safe {
            return Err(src.invalid(
                &[Seg::Key("control"), Seg::Key("obstacle"), Seg::Key("d_act")],
                format!(
                    "d_act ({}) must exceed d_safe ({}) of robot `{}`",
                    params.obstacle.d_act, params.obstacle.d_safe, r.id
                ),
            ));
        }
        if let Err(e) = crate::ranges::check_params(&params, g.control.period()) {
            let path: Vec<Seg> = e.config.split('.').map(Seg::Key).collect();
            return Err(src.invalid(&path, format!("{} of robot `{}`: {}", e.config, r.id, e.message)));
        }
        if r.role == RawRole::Follower && params.slide.min_follower_speed > params.robot.max_point_speed {
            return Err(src.invalid(
                &[Seg::Key("control"), Seg::Key("slide"), Seg::Key("min_follower_speed")],
                format!(
                    "min_follower_speed ({} m/s) must not exceed the point-speed limit of follower `{}` ({} m/s)",
                    params.slide.min_follower_speed, r.id, params.robot.max_point_speed
                ),
            ));
        }
        let spath = with(&path, &[Seg::Key("start")]);
        let hal = hal(src, &with(&path, &[Seg::Key("hal")]), r.hal.as_ref())?;
        let start = match (r.start, &hal) {
            (Some(s), _) => Some(pose(src, &spath, s)?),
            (None, HalConfig::Sim) => {
                return Err(src.invalid(
                    &path,
                    format!("simulated robot `{}` needs `start = [x, y, heading]` (m, m, rad)", r.id),
                ));
            }
            (None, HalConfig::Mavlink(_)) => None,
        };
        if let Some(start) = start {
            if !map.bounds.contains(start.origin()) {
                return Err(src.invalid(&spath, format!("robot `{}` starts outside the map bounds", r.id)));
            }
            let clearance = geometry.clearance(start.origin());
            if clearance < body.radius {
                return Err(src.invalid(
                    &spath,
                    format!(
                        "robot `{}` starts inside an obstacle (clearance {clearance:.3} m < radius {} m)",
                        r.id, body.radius
                    ),
                ));
            }
        }
        let lpath = with(&path, &[Seg::Key("leaders")]);
        let formation = match r.role {
            RawRole::Leader => {
                if !r.leaders.is_empty() || r.slot.is_some() {
                    return Err(src.invalid(&lpath, format!("leader `{}` cannot have `leaders` or a `slot`", r.id)));
                }
                None
            }
            RawRole::Follower => {
                if r.leaders.is_empty() {
                    return Err(
                        src.invalid(&path, format!("follower `{}` has no leader: set `leaders = [\"...\"]`", r.id))
                    );
                }
                if r.leaders.len() > 2 {
                    return Err(src.invalid(
                        &lpath,
                        format!("follower `{}` lists {} leaders; l-psi takes 1, l-l takes 2", r.id, r.leaders.len()),
                    ));
                }
                let mut leaders = [None, None];
                for (k, l) in r.leaders.iter().enumerate() {
                    let j = *index.get(l.as_str()).ok_or_else(|| {
                        src.invalid(
                            &with(&lpath, &[Seg::Index(k)]),
                            format!("unknown leader id `{l}` of robot `{}`", r.id),
                        )
                    })?;
                    if j == i {
                        return Err(src.invalid(
                            &with(&lpath, &[Seg::Index(k)]),
                            format!("robot `{}` cannot follow itself", r.id),
                        ));
                    }
                    leaders[k] = Some(j);
                }
                if leaders[0] == leaders[1] {
                    return Err(src.invalid(&lpath, "the two leaders of an l-l follower must differ"));
                }
                Some(FormationConfig { leaders, spec: slot(src, &path, r.slot.as_ref(), r.leaders.len())? })
            }
        };
        if let HalConfig::Mavlink(m) = &hal
            && 2.0 / m.telemetry_rate_hz > params.failsafe.stale_after
        {
            return Err(src.invalid(
                &with(&path, &[Seg::Key("hal"), Seg::Key("telemetry_rate_hz")]),
                format!(
                    "telemetry every {:.3} s: one lost sample would make robot `{}` stale ([control.failsafe] stale_after = {} s); raise telemetry_rate_hz to at least {:.1} Hz or stale_after to {:.3} s",
                    1.0 / m.telemetry_rate_hz,
                    r.id,
                    params.failsafe.stale_after,
                    2.0 / params.failsafe.stale_after,
                    2.0 / m.telemetry_rate_hz
                ),
            ));
        }
        params.vehicle = vehicle_model(
            src,
            &with(&path, &[Seg::Key("vehicle")]),
            r.vehicle.as_ref().unwrap_or(&RawVehicle::default()),
            base_vehicle,
        )?;
        robots.push(RobotConfig { id: r.id.clone(), role: r.role.into(), start, params, formation, hal });
    }
    check_cycles(src, &robots)?;
    if let Some(p) = crate::slots::slot_problem(&robots, |i| robots[i].formation.map(|f| f.spec)) {
        return Err(src.invalid(&[Seg::Key("robots"), Seg::Index(p.robot), Seg::Key("slot")], p.message));
    }
    let longest = crate::ranges::max_slot_distance(&map.bounds);
    for (i, r) in robots.iter().enumerate() {
        let d = r.formation.map_or(0.0, |f| crate::slots::longest_distance(&f.spec));
        if d.is_nan() || d > longest {
            return Err(src.invalid(
                &[Seg::Key("robots"), Seg::Index(i), Seg::Key("slot")],
                format!(
                    "slot distance {d} m of robot `{}` does not fit the map (its diagonal is {longest:.1} m)",
                    r.id
                ),
            ));
        }
    }
    if !robots.iter().any(|r| r.role == Role::Leader) {
        return Err(src.invalid(&[Seg::Key("robots")], "the fleet has no leader"));
    }
    let mission = mission(src, raw.mission.as_ref(), &map, &geometry)?;
    if !mission.goals.is_empty()
        && let Some(i) = robots.iter().position(|r| r.role == Role::Leader && r.start.is_none())
    {
        return Err(src.invalid(
            &[Seg::Key("robots"), Seg::Index(i)],
            format!(
                "the mission's goals are planned from the leader's start: give leader `{}` a `start`, or leave `[mission] goals` empty and send goals to the goal server",
                robots[i].id
            ),
        ));
    }
    let frame = map_frame(src, raw.map.as_ref())?;
    if frame == MapFrame::Unspecified
        && let Some(i) = robots.iter().position(|r| matches!(r.hal, HalConfig::Mavlink(_)))
    {
        return Err(src.invalid(
            &[Seg::Key("robots"), Seg::Index(i), Seg::Key("hal")],
            format!(
                "MAVLink robot `{}` needs one map frame for the fleet: `[map] origin = {{ lat = .., lon = .. }}` (each vehicle's EKF origin is placed on the map) or `[map] frame = \"local\"` (every vehicle's EKF origin is the map origin, as with motion capture)",
                robots[i].id
            ),
        ));
    }
    let goal_server = goal_server(src, raw.goal_server.as_ref())?;
    if let Some(i) =
        robots.iter().position(|r| matches!(&r.hal, HalConfig::Mavlink(m) if m.system_id == goal_server.hal_system_id))
    {
        return Err(src.invalid(
            &[Seg::Key("robots"), Seg::Index(i), Seg::Key("hal"), Seg::Key("system_id")],
            format!(
                "vehicle `{}` has system id {}, the id formationd speaks to the vehicles with (`[goal_server] hal_system_id`); give one of them another id",
                robots[i].id, goal_server.hal_system_id
            ),
        ));
    }
    // Two robots on one link with one system id would be one vehicle.
    for (i, r) in robots.iter().enumerate() {
        let HalConfig::Mavlink(m) = &r.hal else { continue };
        let twin = robots[..i]
            .iter()
            .find(|o| matches!(&o.hal, HalConfig::Mavlink(n) if n.url == m.url && n.system_id == m.system_id));
        if let Some(o) = twin {
            return Err(src.invalid(
                &[Seg::Key("robots"), Seg::Index(i), Seg::Key("hal"), Seg::Key("system_id")],
                format!(
                    "robots `{}` and `{}` are both system {} on {}: give each vehicle its own system id (SYSID_THISMAV)",
                    o.id, r.id, m.system_id, m.url
                ),
            ));
        }
    }
    let stale_after = robots.iter().map(|r| r.params.failsafe.stale_after).fold(f64::INFINITY, f64::min);
    let sim = sim(src, raw.sim.as_ref(), g.control.period(), stale_after)?;
    let scenario = ScenarioConfig {
        name: raw.scenario.as_ref().and_then(|s| s.name.clone()).unwrap_or_else(|| "scenario".to_string()),
        time_limit: opt_pos(
            src,
            &[Seg::Key("scenario"), Seg::Key("time_limit")],
            raw.scenario.as_ref().and_then(|s| s.time_limit),
            120.0,
        )?,
    };
    let fleet_name = raw.fleet.and_then(|f| f.name).unwrap_or_else(|| "default".to_string());
    if fleet_name.is_empty() || !fleet_name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') {
        return Err(src.invalid(
            &[Seg::Key("fleet"), Seg::Key("name")],
            format!("fleet name `{fleet_name}` must be [A-Za-z0-9_-]+"),
        ));
    }
    // It is part of every channel's name, and those names (and the files behind them) are
    // bounded.
    if fleet_name.len() > MAX_FLEET_NAME {
        return Err(src.invalid(
            &[Seg::Key("fleet"), Seg::Key("name")],
            format!("fleet name of {} characters: at most {MAX_FLEET_NAME}", fleet_name.len()),
        ));
    }
    Ok(Config {
        source: src.file.to_string(),
        fleet_name,
        robots,
        control: g.control,
        map,
        frame,
        mission,
        goal_server,
        observe: observe(src, raw.observe.as_ref())?,
        sim,
        scenario,
    })
}

/// `[observe]`: the live view's address, an IP address and a port (`127.0.0.1:8765`; a
/// non-loopback address lets anyone on that network watch the fleet, which `run` warns of).
fn observe(src: &Source<'_>, raw: Option<&RawObserve>) -> Result<ObserveConfig, ConfigError> {
    let Some(addr) = raw.and_then(|r| r.foxglove.as_deref()) else { return Ok(ObserveConfig::default()) };
    let foxglove = addr.parse::<std::net::SocketAddr>().map_err(|_| {
        src.invalid(
            &[Seg::Key("observe"), Seg::Key("foxglove")],
            format!("`{addr}` is not an address and port such as \"127.0.0.1:8765\""),
        )
    })?;
    Ok(ObserveConfig { foxglove: Some(foxglove) })
}

impl From<RawRole> for Role {
    fn from(r: RawRole) -> Self {
        match r {
            RawRole::Leader => Role::Leader,
            RawRole::Follower => Role::Follower,
        }
    }
}

fn check_cycles(src: &Source<'_>, robots: &[RobotConfig]) -> Result<(), ConfigError> {
    // Depth-first over the leader links, each robot visited once (a fleet whose robots follow
    // two leaders each has exponentially many leader paths; this walks each link once).
    #[derive(Clone, Copy, PartialEq)]
    enum Mark {
        New,
        OnPath,
        Done,
    }
    let leaders = |i: usize| robots[i].formation.map(|f| f.leaders).unwrap_or([None, None]);
    let mut marks = vec![Mark::New; robots.len()];
    for root in 0..robots.len() {
        if marks[root] != Mark::New {
            continue;
        }
        // (robot, next leader slot to look at)
        let mut stack = vec![(root, 0usize)];
        marks[root] = Mark::OnPath;
        while let Some((i, k)) = stack.pop() {
            if k >= 2 {
                marks[i] = Mark::Done;
                continue;
            }
            stack.push((i, k + 1));
            let Some(l) = leaders(i)[k] else { continue };
            match marks.get(l).copied() {
                Some(Mark::OnPath) => {
                    // The cycle runs from `l` (on the current path) to `i`, which follows `l`.
                    let how = if l == i { String::new() } else { format!(" (through `{}`)", robots[i].id) };
                    return Err(src.invalid(
                        &[Seg::Key("robots"), Seg::Index(l), Seg::Key("leaders")],
                        format!(
                            "leader cycle: robot `{}` follows a chain that comes back to itself{how}",
                            robots[l].id
                        ),
                    ));
                }
                Some(Mark::New) => {
                    marks[l] = Mark::OnPath;
                    stack.push((l, 0));
                }
                _ => {}
            }
        }
    }
    Ok(())
}

fn mission(
    src: &Source<'_>,
    raw: Option<&RawMission>,
    map: &Map,
    geometry: &MapGeometry,
) -> Result<MissionConfig, ConfigError> {
    let Some(raw) = raw else {
        return Ok(MissionConfig::default());
    };
    let mut goals = Vec::with_capacity(raw.goals.len());
    for (i, g) in raw.goals.iter().enumerate() {
        let path = [Seg::Key("mission"), Seg::Key("goals"), Seg::Index(i)];
        let p = point(src, &path, *g)?;
        if !map.bounds.contains(p) {
            return Err(src.invalid(&path, format!("goal ({}, {}) lies outside the map bounds", p.x, p.y)));
        }
        if geometry.clearance(p) <= 0.0 {
            return Err(src.invalid(&path, format!("goal ({}, {}) lies inside an obstacle", p.x, p.y)));
        }
        goals.push(p);
    }
    Ok(MissionConfig { goals, plan: raw.plan.unwrap_or(true) })
}

/// Longest fleet name: it is part of every channel's name.
const MAX_FLEET_NAME: usize = 64;

fn goal_server(src: &Source<'_>, raw: Option<&RawGoalServer>) -> Result<GoalServerConfig, ConfigError> {
    let mut out = GoalServerConfig {
        url: "udpin:127.0.0.1:14550".to_string(),
        system_id: GoalServerConfig::DEFAULT_SYSTEM_ID,
        hal_system_id: GoalServerConfig::DEFAULT_HAL_SYSTEM_ID,
        start_disarmed: false,
        signing_key_file: None,
    };
    let Some(raw) = raw else { return Ok(out) };
    if let Some(url) = &raw.url {
        check_mavlink_url(url).map_err(|m| src.invalid(&[Seg::Key("goal_server"), Seg::Key("url")], m))?;
        out.url = url.clone();
    }
    if let Some(id) = raw.system_id {
        if id == 0 {
            return Err(src.invalid(
                &[Seg::Key("goal_server"), Seg::Key("system_id")],
                "system id 0 is the broadcast id; use 1 to 255",
            ));
        }
        out.system_id = id;
    }
    if let Some(id) = raw.hal_system_id {
        if id == 0 {
            return Err(src.invalid(
                &[Seg::Key("goal_server"), Seg::Key("hal_system_id")],
                "system id 0 is the broadcast id; use 1 to 255",
            ));
        }
        out.hal_system_id = id;
    }
    out.start_disarmed = raw.start_disarmed.unwrap_or(false);
    out.signing_key_file = raw.signing_key_file.as_ref().map(std::path::PathBuf::from);
    if raw.origin.is_some() {
        return Err(src.invalid(
            &[Seg::Key("goal_server"), Seg::Key("origin")],
            "the map's geodetic origin moved to `[map] origin = { lat = .., lon = .., alt = .. }` (the goal server and the vehicles share it)",
        ));
    }
    Ok(out)
}

/// Finest simulation step, s: a finer one would take millions of sub-steps per control tick.
const MIN_SIM_STEP: f64 = 1e-5;

/// `[sim]`; `stale_after` is the fleet's shortest `[control.failsafe] stale_after`.
fn sim(src: &Source<'_>, raw: Option<&RawSim>, period: f64, stale_after: f64) -> Result<SimConfig, ConfigError> {
    let mut out = SimConfig {
        step: period,
        seed: 1,
        pose_noise: 0.0,
        heading_noise: 0.0,
        state_delay: 0.0,
        drop_probability: 0.0,
    };
    let Some(raw) = raw else { return Ok(out) };
    let p = |k: &'static str| [Seg::Key("sim"), Seg::Key(k)];
    if let Some(s) = raw.step {
        out.step = positive(src, &p("step"), s)?;
        if out.step < MIN_SIM_STEP {
            return Err(
                src.invalid(&p("step"), format!("simulation step {} s is finer than {MIN_SIM_STEP} s", out.step))
            );
        }
        if out.step > period * (1.0 + 1e-9) {
            return Err(src.invalid(
                &p("step"),
                format!("simulation step {} s is coarser than the control period {period} s", out.step),
            ));
        }
    }
    out.seed = raw.seed.unwrap_or(out.seed);
    out.pose_noise = raw.pose_noise.map_or(Ok(0.0), |v| non_negative(src, &p("pose_noise"), v))?;
    out.heading_noise = raw.heading_noise.map_or(Ok(0.0), |v| non_negative(src, &p("heading_noise"), v))?;
    out.state_delay = raw.state_delay.map_or(Ok(0.0), |v| non_negative(src, &p("state_delay"), v))?;
    if out.state_delay >= stale_after {
        return Err(src.invalid(
            &p("state_delay"),
            format!(
                "a state delay of {} s is not below [control.failsafe] stale_after ({stale_after} s): every state would arrive stale and every robot stay in FAILSAFE",
                out.state_delay
            ),
        ));
    }
    if let Some(d) = raw.drop_probability {
        if !(0.0..1.0).contains(&d) {
            return Err(src.invalid(&p("drop_probability"), format!("must be in [0, 1), got {d}")));
        }
        out.drop_probability = d;
    }
    Ok(out)
}
