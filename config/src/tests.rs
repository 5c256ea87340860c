//! Validation tests: every shipped file validates, every kind of bad input fails with its own
//! message naming the file, the line and column, and the field path.

use crate::{ConfigErrorKind, EMBEDDED_DEFAULT, load_file, load_map_str, load_str};
use std::collections::HashSet;
use std::path::Path;

/// The embedded default with `from` replaced by `to` (which must occur).
fn patched(from: &str, to: &str) -> String {
    assert!(EMBEDDED_DEFAULT.contains(from), "fixture text `{from}` not in the demo");
    EMBEDDED_DEFAULT.replacen(from, to, 1)
}

fn err(text: &str) -> crate::ConfigError {
    load_str(text, "bad.toml", None).expect_err("config should be rejected")
}

#[test]
fn every_shipped_config_validates() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut n = 0;
    for dir in ["examples", "scenarios"] {
        let Ok(entries) = std::fs::read_dir(root.join(dir)) else {
            continue;
        };
        for e in entries {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                load_file(&p).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
    }
    for e in std::fs::read_dir(root.join("maps")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            crate::load_map_file(&p).unwrap_or_else(|e| panic!("{e}"));
            n += 1;
        }
    }
    assert!(n >= 1);
}

/// Issue 18's switches: the paper's controller unshaped, a follower aligning at rest.
#[test]
fn shaping_and_alignment_switches_reach_every_robot() {
    let cfg = crate::embedded_default().unwrap();
    assert!(cfg.robots.iter().all(|r| !r.params.unshaped && !r.params.formation.align_at_rest));
    let text = patched(
        "[control.failsafe]",
        "[control.formation]\nalign_at_rest = true\nalign_tolerance = 0.05\n\n[control.failsafe]",
    )
    .replacen("sync = \"clock\"", "sync = \"clock\"\nshape_commands = false", 1);
    let cfg = load_str(&text, "switches.toml", None).unwrap_or_else(|e| panic!("{e}"));
    for r in &cfg.robots {
        assert!(r.params.unshaped, "{}", r.id);
        assert!(r.params.formation.align_at_rest, "{}", r.id);
        assert_eq!(r.params.formation.align_tolerance, 0.05, "{}", r.id);
    }
}

#[test]
fn embedded_default_is_the_demo_fleet() {
    let cfg = crate::embedded_default().unwrap();
    assert_eq!(cfg.robots.len(), 4);
    assert_eq!(cfg.robots.iter().filter(|r| r.role == crate::Role::Leader).count(), 1);
    assert!(cfg.map.obstacles.len() >= 3);
    assert!(!cfg.mission.goals.is_empty());
    assert_eq!(cfg.control.rate_hz, 100.0);
    // d_safe defaults to 2R.
    assert!((cfg.robots[0].params.obstacle.d_safe - 0.4).abs() < 1e-12);
    assert_eq!(cfg.control_order()[0], 0);
}

/// Each case: (name, config text, expected fragment of the message, expected path).
fn bad_cases() -> Vec<(&'static str, String, &'static str, &'static str)> {
    vec![
        (
            "unknown key",
            patched("[fleet]\nname = \"demo\"", "[fleet]\nname = \"demo\"\ncolour = 1"),
            "unknown field `colour`",
            "fleet.colour",
        ),
        ("wrong type", patched("rate_hz = 100.0", "rate_hz = \"fast\""), "invalid type", "control.rate_hz"),
        (
            "missing field",
            patched("id = \"tail\"\nrole = \"follower\"", "role = \"follower\""),
            "missing field `id`",
            "robots[3]",
        ),
        ("non-finite size", patched("radius = 0.20 ", "radius = nan "), "finite", "body.radius"),
        (
            "non-positive gain",
            patched("[control]\n", "[control]\nnav = { c1 = -1.0 }\n"),
            "must be positive",
            "control.nav.c1",
        ),
        ("rate too high", patched("rate_hz = 100.0", "rate_hz = 5000.0"), "between 1 and 2000 Hz", "control.rate_hz"),
        (
            "live view address without a port",
            format!("{}\n[observe]\nfoxglove = \"localhost\"\n", EMBEDDED_DEFAULT),
            "not an address and port",
            "observe.foxglove",
        ),
        ("rate too low", patched("rate_hz = 100.0", "rate_hz = 0.5"), "between 1 and 2000 Hz", "control.rate_hz"),
        (
            "unknown leader",
            patched("leaders = [\"leader\"]\nslot = { l_d = 1.6", "leaders = [\"boss\"]\nslot = { l_d = 1.6"),
            "unknown leader id `boss`",
            "robots[3].leaders[0]",
        ),
        (
            "leader cycle",
            patched(
                "id = \"left\"\nrole = \"follower\"\nleaders = [\"leader\"]",
                "id = \"left\"\nrole = \"follower\"\nleaders = [\"tail\"]",
            )
            .replacen(
                "id = \"tail\"\nrole = \"follower\"\nleaders = [\"leader\"]",
                "id = \"tail\"\nrole = \"follower\"\nleaders = [\"left\"]",
                1,
            ),
            "leader cycle",
            "robots[1].leaders",
        ),
        (
            "follower without leader",
            patched("leaders = [\"leader\"]\nslot = { l_d = 1.6", "slot = { l_d = 1.6"),
            "has no leader",
            "robots[3]",
        ),
        ("duplicate id", patched("id = \"tail\"", "id = \"left\""), "duplicate robot id `left`", "robots[3].id"),
        (
            "self-intersecting polygon",
            patched(
                "[[13.5, 3.5], [16.0, 3.5], [16.0, 6.2], [13.5, 6.2]]",
                "[[13.5, 3.5], [16.0, 6.2], [16.0, 3.5], [13.5, 6.2]]",
            ),
            "self-intersects",
            "map.obstacles[1].polygon",
        ),
        (
            "polygon under 3 points",
            patched("[[23.0, 11.0], [26.0, 12.5], [24.0, 14.0]]", "[[23.0, 11.0], [26.0, 12.5]]"),
            "at least 3 points",
            "map.obstacles[3].polygon",
        ),
        (
            "obstacle outside bounds",
            patched("center = [25.5, 4.5], radius = 0.8", "center = [29.5, 4.5], radius = 0.8"),
            "outside the map bounds",
            "map.obstacles[4]",
        ),
        (
            "robot inside obstacle",
            patched("start = [3.0, 8.0, 0.0]", "start = [20.0, 8.4, 0.0]"),
            "starts inside an obstacle",
            "robots[0].start",
        ),
        (
            "robot outside bounds",
            patched("start = [3.0, 8.0, 0.0]", "start = [-3.0, 8.0, 0.0]"),
            "outside the map bounds",
            "robots[0].start",
        ),
        (
            "offset not below radius",
            patched("offset = 0.10 ", "offset = 0.30 "),
            "must be smaller than the body radius",
            "robots[0].body.offset",
        ),
        (
            "l-l slot with one leader",
            patched("slot = { l_d = 1.6, psi_d = 3.141592653589793 }", "slot = { l13_d = 1.2, l23_d = 1.2 }"),
            "needs exactly `l_d` and `psi_d`",
            "robots[3].slot",
        ),
        (
            "unknown automaton",
            patched("automaton = \"sliding\"", "automaton = \"smooth\""),
            "unknown automaton `smooth`",
            "control.automaton",
        ),
        (
            "unknown channel layout",
            patched("channel_layout = \"per-robot\"", "channel_layout = \"shared\""),
            "unknown channel layout `shared`",
            "control.channel_layout",
        ),
        ("unknown sync", patched("sync = \"clock\"", "sync = \"data\""), "unknown sync `data`", "control.sync"),
        (
            "spin over a period",
            patched("sync = \"clock\"", "sync = \"clock\"\n\n[control.realtime]\nspin = 0.02"),
            "spin must be between 0 and the control period (0.01 s)",
            "control.realtime.spin",
        ),
        (
            "CPU latency request beyond the kernel's range",
            patched("sync = \"clock\"", "sync = \"clock\"\n\n[control.realtime]\ncpu_dma_latency_us = 3000000000"),
            "cpu_dma_latency_us must be 0 to 2000000000 (2000 s)",
            "control.realtime.cpu_dma_latency_us",
        ),
        (
            "sync window over half the period",
            patched("sync = \"clock\"", "sync = \"state\"\nsync_window = 0.006"),
            "sync_window must be in (0, 0.005] s",
            "control.sync_window",
        ),
        (
            "goal in obstacle",
            patched("goals = [[27.0, 8.0]]", "goals = [[20.0, 8.4]]"),
            "inside an obstacle",
            "mission.goals[0]",
        ),
        (
            "bad mavlink url",
            patched("url = \"udpin:127.0.0.1:14550\"", "url = \"udp:127.0.0.1\""),
            "unknown MAVLink scheme",
            "goal_server.url",
        ),
        (
            "stale timeout below period",
            patched("stale_after = 0.25", "stale_after = 0.005"),
            "must exceed the control period",
            "control.failsafe.stale_after",
        ),
        ("syntax error", patched("[fleet]", "[fleet"), "", ""),
        (
            "MAVLink robot without a map frame",
            patched(
                "id = \"tail\"\nrole = \"follower\"",
                &format!("id = \"tail\"\n{TAIL_MAVLINK}\nrole = \"follower\""),
            ),
            "needs one map frame",
            "robots[3].hal",
        ),
        (
            "vehicle delay beyond a second",
            patched("[control]\nrate_hz", "[vehicle]\ndelay = 5.0\n\n[control]\nrate_hz"),
            "must be 0 to 1 s, got 5",
            "vehicle.delay",
        ),
        (
            "a robot's vehicle without damping",
            patched(
                "id = \"tail\"\nrole = \"follower\"",
                "id = \"tail\"\nrole = \"follower\"\nvehicle = { turn_damping = 0.0 }",
            ),
            "must be positive",
            "robots[3].vehicle.turn_damping",
        ),
        (
            "an alignment tolerance in degrees",
            patched(
                "[control.failsafe]",
                "[control.formation]\nalign_at_rest = true\nalign_tolerance = 2.0\n\n[control.failsafe]",
            ),
            "heading tolerance in radians (at most 0.5), got 2",
            "control.formation.align_tolerance",
        ),
        (
            "simulated robot without a start",
            patched("start = [1.3, 8.0, 0.0]\n", ""),
            "needs `start = [x, y, heading]`",
            "robots[3]",
        ),
        (
            "a follower's follower on the leader",
            patched("slot = { l_d = 1.0, psi_d = 2.0943951023931953 }", "slot = { l_d = 1.0, psi_d = 3.141592653589793 }").replacen(
                "id = \"tail\"\nrole = \"follower\"\nleaders = [\"leader\"]\nslot = { l_d = 1.6, psi_d = 3.141592653589793 }",
                "id = \"tail\"\nrole = \"follower\"\nleaders = [\"left\"]\nslot = { l_d = 1.0, psi_d = 0.0 }",
                1,
            ),
            "`tail` keeps its slot 0.200 m from `leader`",
            "robots[3].slot",
        ),
        (
            "an l-l triangle that cannot close",
            patched(
                "id = \"tail\"\nrole = \"follower\"\nleaders = [\"leader\"]\nslot = { l_d = 1.6, psi_d = 3.141592653589793 }",
                "id = \"tail\"\nrole = \"follower\"\nleaders = [\"leader\", \"left\"]\nslot = { l13_d = 1.0, l23_d = 3.0 }",
            ),
            "its leaders `leader` and `left` are 1.054 m apart",
            "robots[3].slot",
        ),
        (
            "two l-l slots at one point",
            patched(
                "id = \"tail\"\nrole = \"follower\"\nleaders = [\"leader\"]\nslot = { l_d = 1.6, psi_d = 3.141592653589793 }",
                "id = \"tail\"\nrole = \"follower\"\nleaders = [\"leader\", \"left\"]\nslot = { l13_d = 1.2, l23_d = 1.2 }",
            )
            .replacen(
                "id = \"right\"\nrole = \"follower\"\nleaders = [\"leader\"]\nslot = { l_d = 1.0, psi_d = -2.0943951023931953 }",
                "id = \"right\"\nrole = \"follower\"\nleaders = [\"left\", \"leader\"]\nslot = { l13_d = 1.2, l23_d = 1.2 }",
                1,
            ),
            "l-l slots of `tail` and `right` are the same point",
            "robots[3].slot",
        ),
        (
            "sensing nearer than d_off",
            patched("[control]\n", "[control]\nobstacle = { sensing_range = 0.3 }\n"),
            "must be at least d_off (1 m)",
            "control.obstacle.sensing_range",
        ),
        (
            "a gain the loop's rate cannot follow",
            patched("rate_hz = 100.0", "rate_hz = 5.0\nformation = { k_l = 20.0 }"),
            "outside 0.050 to 4.950 1/s",
            "control.formation.k_l",
        ),
        (
            "d_safe inside the filter's reach",
            patched("[control]\n", "[control]\nobstacle = { d_safe = 0.25 }\n"),
            "outside 0.330 to",
            "control.obstacle.d_safe",
        ),
        (
            "component id 0",
            local_frame(&patched(
                "id = \"tail\"\nrole = \"follower\"",
                "id = \"tail\"\nhal = { kind = \"mavlink\", url = \"udpout:127.0.0.1:14560\", system_id = 4, component_id = 0 }\nrole = \"follower\"",
            )),
            "component id 0 addresses every component",
            "robots[3].hal.component_id",
        ),
        (
            "two robots as one vehicle",
            local_frame(
                &patched(
                    "id = \"tail\"\nrole = \"follower\"",
                    "id = \"tail\"\nhal = { kind = \"mavlink\", url = \"udpout:127.0.0.1:14560\", system_id = 4 }\nrole = \"follower\"",
                )
                .replacen(
                    "id = \"right\"\nrole = \"follower\"",
                    "id = \"right\"\nhal = { kind = \"mavlink\", url = \"udpout:127.0.0.1:14560\", system_id = 4 }\nrole = \"follower\"",
                    1,
                ),
            ),
            "are both system 4 on udpout:127.0.0.1:14560",
            "robots[3].hal.system_id",
        ),
        (
            "keep-alive beyond half the GUIDED timeout",
            local_frame(&patched(
                "id = \"tail\"\nrole = \"follower\"",
                "id = \"tail\"\nhal = { kind = \"mavlink\", url = \"udpout:127.0.0.1:14560\", system_id = 4, keep_alive = 2.0 }\nrole = \"follower\"",
            )),
            "half of ArduPilot Rover's 3 s GUIDED timeout",
            "robots[3].hal.keep_alive",
        ),
        (
            "states older than stale_after",
            format!("{}\n[sim]\nstate_delay = 0.3\n", EMBEDDED_DEFAULT),
            "not below [control.failsafe] stale_after (0.25 s)",
            "sim.state_delay",
        ),
        (
            "followers slower than their least slide speed",
            format!("{}\n[control.slide]\nmin_follower_speed = 0.7\n", EMBEDDED_DEFAULT),
            "must not exceed the point-speed limit of follower `left` (0.6 m/s)",
            "control.slide.min_follower_speed",
        ),
        (
            "simulation step too fine",
            format!("{}\n[sim]\nstep = 1e-12\n", EMBEDDED_DEFAULT),
            "finer than 0.00001 s",
            "sim.step",
        ),
        (
            "throttle set-points without the vehicle check",
            local_frame(&patched(
                "id = \"tail\"\nrole = \"follower\"",
                "id = \"tail\"\nhal = { kind = \"mavlink\", url = \"udpout:127.0.0.1:14560\", system_id = 4, command_message = \"attitude_target\", vehicle_check = false }\nrole = \"follower\"",
            )),
            "needs `vehicle_check = true`",
            "robots[3].hal.command_message",
        ),
        (
            "command rate above ArduPilot's loop",
            local_frame(&patched(
                "id = \"tail\"\nrole = \"follower\"",
                "id = \"tail\"\nhal = { kind = \"mavlink\", url = \"udpout:127.0.0.1:14560\", system_id = 4, command_rate_hz = 400.0 }\nrole = \"follower\"",
            )),
            "above 50 Hz",
            "robots[3].hal.command_rate_hz",
        ),
        (
            "slot beyond the map",
            patched("slot = { l_d = 1.6,", "slot = { l_d = 1e30,"),
            "does not fit the map (its diagonal is 34.0 m)",
            "robots[3].slot",
        ),
        (
            "gain outside its range",
            patched("[control]\n", "[control]\nnav = { c1 = 1e-30 }\n"),
            "is outside 0.050 to 20.000 1/s",
            "control.nav.c1",
        ),
        (
            "telemetry too slow for stale_after",
            local_frame(&patched(
                "id = \"tail\"\nrole = \"follower\"",
                "id = \"tail\"\nhal = { kind = \"mavlink\", url = \"serial:/dev/ttyUSB0:57600\", system_id = 4 }\nrole = \"follower\"",
            )),
            "one lost sample would make robot `tail` stale",
            "robots[3].hal.telemetry_rate_hz",
        ),
        (
            "goal server origin moved to the map",
            patched("system_id = 1 ", "origin = [47.0, 8.0, 400.0]\nsystem_id = 1 "),
            "moved to `[map] origin",
            "goal_server.origin",
        ),
        (
            "origin off the Earth",
            patched("[map.bounds]", "[map]\norigin = { lat = 95.0, lon = 8.0 }\n\n[map.bounds]"),
            "origin must be { lat = degrees",
            "map.origin",
        ),
        (
            "unknown map frame",
            patched("[map.bounds]", "[map]\nframe = \"ned\"\n\n[map.bounds]"),
            "unknown frame `ned`",
            "map.frame",
        ),
        (
            "geodetic frame without an origin",
            patched("[map.bounds]", "[map]\nframe = \"geodetic\"\n\n[map.bounds]"),
            "needs `origin = { lat, lon }`",
            "map.frame",
        ),
        (
            "a mission without the leader's start",
            local_frame(&patched(
                "role = \"leader\"\nstart = [3.0, 8.0, 0.0]",
                "role = \"leader\"\nhal = { kind = \"mavlink\", url = \"udpout:127.0.0.1:14560\", system_id = 1 }",
            )),
            "planned from the leader's start",
            "robots[0]",
        ),
    ]
}

/// The tail robot on a MAVLink link.
const TAIL_MAVLINK: &str = "hal = { kind = \"mavlink\", url = \"udpout:127.0.0.1:14560\", system_id = 4 }";

/// `text` with `[map] frame = "local"`.
fn local_frame(text: &str) -> String {
    text.replacen("[map.bounds]", "[map]\nframe = \"local\"\n\n[map.bounds]", 1)
}

#[test]
fn map_frames_and_optional_hardware_starts() {
    use crate::{HalConfig, MapFrame};
    // A MAVLink robot may leave its start to the vehicle; the frame is explicit.
    let text = local_frame(&patched(
        "id = \"tail\"\nrole = \"follower\"\nleaders = [\"leader\"]\nslot = { l_d = 1.6, psi_d = 3.141592653589793 }    # 1.6 m straight behind\nstart = [1.3, 8.0, 0.0]",
        &format!(
            "id = \"tail\"\n{TAIL_MAVLINK}\nrole = \"follower\"\nleaders = [\"leader\"]\nslot = {{ l_d = 1.6, psi_d = 3.141592653589793 }}"
        ),
    ));
    let cfg = load_str(&text, "ok.toml", None).unwrap();
    assert_eq!(cfg.frame, MapFrame::Local(None));
    assert_eq!(cfg.robots[3].start, None);
    let HalConfig::Mavlink(m) = &cfg.robots[3].hal else { panic!("not MAVLink") };
    assert_eq!((m.command_rate_hz, m.telemetry_rate_hz, m.keep_alive), (10.0, 25.0, 1.0), "network-link defaults");
    // A serial link gets the radio defaults (3 Hz telemetry: stale_after must be 0.667 s).
    let serial = text
        .replace("udpout:127.0.0.1:14560", "serial:/dev/ttyUSB0:57600")
        .replace("stale_after = 0.25", "stale_after = 0.7");
    let cfg = load_str(&serial, "ok.toml", None).unwrap();
    let HalConfig::Mavlink(m) = &cfg.robots[3].hal else { panic!("not MAVLink") };
    assert_eq!((m.command_rate_hz, m.telemetry_rate_hz), (3.0, 3.0), "radio defaults");
    // An origin makes the frame geodetic; its altitude defaults to 0.
    let geo = text.replace("frame = \"local\"", "origin = { lat = 47.397742, lon = 8.545594 }");
    let cfg = load_str(&geo, "ok.toml", None).unwrap();
    let MapFrame::Geodetic(o) = cfg.frame else { panic!("{:?}", cfg.frame) };
    assert_eq!((o.lat, o.lon, o.alt), (47.397742, 8.545594, 0.0));
}

#[test]
fn bad_configs_each_fail_with_their_own_message() {
    let mut messages = HashSet::new();
    let cases = bad_cases();
    assert!(cases.len() >= 15);
    let mut failures = Vec::new();
    for (name, text, fragment, path) in cases {
        let e = err(&text);
        let shown = e.to_string();
        let ok = shown.starts_with("bad.toml:")
            && e.location.is_some()
            && shown.contains(fragment)
            && e.path == path
            && messages.insert(e.kind.to_string());
        if !ok {
            failures.push(format!("{name}: got `{shown}` (path `{}`), want `{fragment}` at `{path}`", e.path));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn the_live_view_is_off_unless_an_address_is_given() {
    assert_eq!(load_str(EMBEDDED_DEFAULT, "ok.toml", None).unwrap().observe.foxglove, None);
    let text = format!("{EMBEDDED_DEFAULT}\n[observe]\nfoxglove = \"127.0.0.1:8765\"\n");
    let cfg = load_str(&text, "ok.toml", None).unwrap();
    assert_eq!(cfg.observe.foxglove, Some("127.0.0.1:8765".parse().unwrap()));
}

#[test]
fn location_points_at_the_offending_line() {
    let text = patched("rate_hz = 100.0", "rate_hz = 5000.0");
    let e = err(&text);
    let line = text.lines().position(|l| l.starts_with("rate_hz")).unwrap() + 1;
    assert_eq!(e.location.unwrap().0, line, "{e}");
}

#[test]
fn garbage_never_panics() {
    let inputs = [
        "",
        "\u{0}",
        "[[[",
        "robots = 3",
        "[map]\nfile = \"/nonexistent/map.toml\"",
        "x = 1e999",
        "[[robots]]\nid=\"\"\nrole=\"leader\"\nstart=[0,0,0]",
    ];
    for t in inputs {
        assert!(load_str(t, "g.toml", None).is_err(), "{t:?} accepted");
    }
    // Random byte soup made into strings.
    let mut x: u64 = 0x9E3779B97F4A7C15;
    for _ in 0..2000 {
        let mut s = String::new();
        for _ in 0..(x % 200) {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let alphabet = b"[]{}=\"., \n0123456789abcdefgrobtsmaplxyz_-#";
            s.push(alphabet[(x % alphabet.len() as u64) as usize] as char);
        }
        let _ = load_str(&s, "soup.toml", None);
        let _ = load_str(&format!("{EMBEDDED_DEFAULT}\n{s}"), "soup.toml", None);
    }
}

#[test]
fn missing_map_file_is_an_io_error_naming_the_file() {
    let text =
        EMBEDDED_DEFAULT.split("[map.bounds]").next().unwrap().to_string() + "[map]\nfile = \"no-such-map.toml\"\n";
    let e = err(&text);
    assert!(matches!(e.kind, ConfigErrorKind::Io(_)), "{e}");
    assert!(e.file.contains("no-such-map.toml"), "{e}");
}

#[test]
fn map_file_errors() {
    let e = load_map_str("[bounds]\nmin = [0.0, 0.0]\nmax = [-1.0, 5.0]\n", "m.toml").unwrap_err();
    assert_eq!(e.path, "bounds");
    assert!(e.to_string().contains("must exceed min"), "{e}");
    let e = load_map_str("[bounds]\nmin = [0.0, 0.0]\nmax = [10.0, 10.0]\n[[obstacles]]\nsquare = 1\n", "m.toml")
        .unwrap_err();
    assert!(e.to_string().contains("unknown variant `square`"), "{e}");
}

#[test]
fn a_ladder_of_two_leader_followers_loads_at_once() {
    // Robot k follows robots k-2 and k-1: about 1.6^k leader paths, each link walked once.
    let mut text = String::from(
        "[fleet]\nname = \"ladder\"\n\n[control]\nrate_hz = 100.0\n\n[map.bounds]\nmin = [-10.0, -10.0]\nmax = [200.0, 10.0]\n",
    );
    let n = 60;
    for k in 0..n {
        let x = -2.0 * k as f64 + 150.0;
        text += &format!("\n[[robots]]\nid = \"r{k}\"\nstart = [{x}, 0.0, 0.0]\n");
        text += &match k {
            0 => "role = \"leader\"\n".to_string(),
            1 => {
                "role = \"follower\"\nleaders = [\"r0\"]\nslot = { l_d = 2.0, psi_d = 3.141592653589793 }\n".to_string()
            }
            _ => format!(
                "role = \"follower\"\nleaders = [\"r{}\", \"r{}\"]\nslot = {{ l13_d = 4.0, l23_d = 2.0 }}\n",
                k - 2,
                k - 1
            ),
        };
    }
    // Walking every leader path would take hours (1.6^60 paths); one walk per link is instant.
    let cfg = load_str(&text, "ladder.toml", None).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(cfg.robots.len(), n);
}
