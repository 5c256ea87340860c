//! The `formationd` binary: exit codes, messages and output files.

use crate::{formationd, scenario, workspace};
use std::process::Command;

fn run(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(formationd()).args(args).output().expect("running formationd");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn check_config_embedded_default() {
    let (code, out, _) = run(&["check-config"]);
    assert_eq!(code, 0);
    assert!(out.contains("fleet `demo`, 4 robots") && out.contains("map:"), "{out}");
}

#[test]
fn check_config_every_shipped_file() {
    for dir in ["config/examples", "config/scenarios"] {
        for e in std::fs::read_dir(workspace().join(dir)).unwrap() {
            let p = e.unwrap().path();
            let (code, out, err) = run(&["check-config", p.to_str().unwrap()]);
            assert_eq!(code, 0, "{}: {out}{err}", p.display());
        }
    }
}

#[test]
fn check_config_bad_files_exit_2_with_location() {
    let dir = std::env::temp_dir().join(format!("formation-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cases = [
        ("garbage.toml", "\u{1}\u{2}[[[", "garbage.toml:1:"),
        ("binary.toml", "\u{0}\u{0}\u{ff}", "binary.toml:1:"),
        ("unknown.toml", "[fleet]\nnmae = \"x\"\n", "unknown field `nmae`"),
    ];
    for (name, text, expect) in cases {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        let (code, _, err) = run(&["check-config", p.to_str().unwrap()]);
        assert_eq!(code, 2, "{name}: {err}");
        assert!(err.contains(expect), "{name}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    let (code, _, err) = run(&["check-config", "/nonexistent/formation.toml"]);
    assert_eq!(code, 2);
    assert!(err.contains("cannot read the file"), "{err}");
}

#[test]
fn simulate_writes_metrics_trace_and_plot() {
    let dir = std::env::temp_dir().join(format!("formation-sim-{}", std::process::id()));
    let (code, out, err) =
        run(&["simulate", "--scenario", scenario("corridor").to_str().unwrap(), "--out", dir.to_str().unwrap()]);
    assert_eq!(code, 0, "{out}{err}");
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    for key in ["goal_reached", "sim_time_s", "wall_time_s", "automaton", "robots"] {
        assert!(metrics.get(key).is_some(), "metrics.json lacks {key}");
    }
    let robot = &metrics["robots"][0];
    for key in [
        "id",
        "role",
        "formation_error_final_m",
        "formation_error_rms_m",
        "min_obstacle_clearance_m",
        "min_robot_clearance_m",
        "collisions",
        "mode_transitions",
        "zeno_bursts",
        "path_length_m",
    ] {
        assert!(robot.get(key).is_some(), "robot metrics lack {key}");
    }
    assert_eq!(metrics["goal_reached"], serde_json::Value::Bool(true));
    let trace = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    assert!(trace.starts_with("time_s,robot,x_m,y_m,theta_rad,v_mps,w_radps,mode"));
    assert!(trace.lines().count() > 100);
    let svg = std::fs::read_to_string(dir.join("plot.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("x east [m]") && svg.contains("leader (leader)"));
}

/// `run.mcap` of `simulate`, read back with an independent reader (the `mcap` package from
/// PyPI): every channel with its schema, one transform and one state per robot and traced tick,
/// monotonic times, the poses of trace.csv, the scene, one log line per mode change.
#[test]
fn simulate_records_an_mcap_file_that_the_mcap_package_reads_back() {
    let dir = std::env::temp_dir().join(format!("formation-sim-mcap-{}", std::process::id()));
    let (code, out, err) = run(&["simulate", "--out", dir.to_str().unwrap()]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("run.mcap"), "{out}");
    let check = Command::new(crate::goals::python())
        .arg(workspace().join("tests/python/mcap_check.py"))
        .args(["--mcap", dir.join("run.mcap").to_str().unwrap()])
        .args(["--trace", dir.join("trace.csv").to_str().unwrap()])
        .args(["--metrics", dir.join("metrics.json").to_str().unwrap()])
        .output()
        .expect("running mcap_check.py");
    let report = format!("{}{}", String::from_utf8_lossy(&check.stdout), String::from_utf8_lossy(&check.stderr));
    assert_eq!(check.status.code(), Some(0), "{report}");
    for step in ["channels", "time", "summary", "counts", "poses", "scene", "log", "metrics"] {
        assert!(report.contains(&format!("ok {step}:")), "{step} not checked: {report}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `docs/foxglove-layout.json` names only what a recording of the demo fleet has: every topic
/// of its panels is a channel, every plotted field a property of that channel's schema, and
/// every panel of the layout tree has a configuration.
#[test]
fn the_foxglove_layout_names_real_channels_and_fields() {
    let text = std::fs::read_to_string(workspace().join("docs/foxglove-layout.json")).unwrap();
    let layout: serde_json::Value = serde_json::from_str(&text).unwrap();
    let cfg = formation_config::load_str(formation_config::EMBEDDED_DEFAULT, "demo", None).unwrap();
    let ids: Vec<String> = cfg.robots.iter().map(|r| r.id.clone()).collect();
    let table = formationd::record::Channels::new(&ids);
    let schema_of = |topic: &str| -> serde_json::Value {
        let spec = table.specs.iter().find(|c| c.topic == topic).unwrap_or_else(|| panic!("no channel {topic}"));
        serde_json::from_str(&spec.schema).unwrap()
    };
    let panels = layout["configById"].as_object().unwrap();
    let mut plotted = 0;
    for (id, panel) in panels {
        for path in panel["paths"].as_array().map(Vec::as_slice).unwrap_or_default() {
            let value = path["value"].as_str().unwrap();
            let (topic, field) = value.split_once('.').unwrap_or_else(|| panic!("{id}: {value}"));
            assert!(schema_of(topic)["properties"].get(field).is_some(), "{id}: {topic} has no field {field}");
            plotted += 1;
        }
        if let Some(topic) = panel["topicToRender"].as_str() {
            schema_of(topic);
        }
        for topic in panel["topics"].as_object().map(|t| t.keys().collect::<Vec<_>>()).unwrap_or_default() {
            schema_of(topic);
        }
    }
    assert!(plotted >= 4, "the layout plots {plotted} fields");
    fn leaves<'a>(node: &'a serde_json::Value, out: &mut Vec<&'a str>) {
        match node {
            serde_json::Value::String(s) => out.push(s),
            n => {
                leaves(&n["first"], out);
                leaves(&n["second"], out);
            }
        }
    }
    let mut ids = Vec::new();
    leaves(&layout["layout"], &mut ids);
    assert!(ids.iter().any(|i| i.starts_with("3D!")) && ids.iter().any(|i| i.starts_with("RosOut!")), "{ids:?}");
    for i in ids {
        assert!(panels.contains_key(i), "panel {i} of the layout has no configuration");
    }
}

#[test]
fn simulate_rejects_a_scenario_that_cannot_start() {
    let dir = std::env::temp_dir().join(format!("formation-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(scenario("corridor"))
        .unwrap()
        .replace("start = [0.7, 6.0, 0.0]", "start = [1.9, 6.1, 0.0]");
    let p = dir.join("overlap.toml");
    std::fs::write(&p, text).unwrap();
    let (code, _, err) =
        run(&["simulate", "--scenario", p.to_str().unwrap(), "--out", dir.join("o").to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("cannot start") && err.contains("overlaps robot `tail`"), "{err}");
    let inside = std::fs::read_to_string(scenario("corridor"))
        .unwrap()
        .replace("start = [2.0, 6.0, 0.0]", "start = [10.0, 3.0, 0.0]");
    std::fs::write(&p, inside).unwrap();
    let (code, _, err) =
        run(&["simulate", "--scenario", p.to_str().unwrap(), "--out", dir.join("o").to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("robots[0].start") && err.contains("starts inside an obstacle"), "{err}");
    let (code, _, err) = run(&["simulate", "--automaton", "fuzzy"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("unknown automaton `fuzzy`"), "{err}");
}

#[test]
fn plan_prints_json_and_draws_the_roadmap() {
    let dir = std::env::temp_dir().join(format!("formation-plan-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let svg = dir.join("maze.svg");
    let maze = workspace().join("config/maps/maze.toml");
    let (code, out, err) = run(&[
        "plan",
        "--map",
        maze.to_str().unwrap(),
        "--from",
        "4,4",
        "--to",
        "36,36",
        "--svg",
        svg.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let subgoals = v["subgoals"].as_array().unwrap();
    assert_eq!(subgoals.last().unwrap(), &serde_json::json!([36.0, 36.0]));
    assert!(v["length_m"].as_f64().unwrap() > 45.0 && v["min_clearance_m"].as_f64().unwrap() >= 0.5);
    assert!(v["roadmap_nodes"].as_u64().unwrap() > 10 && v["roadmap_edges"].as_u64().unwrap() > 10);
    assert!(std::fs::read_to_string(&svg).unwrap().contains("Voronoi roadmap"));
    // Each failure has its own message and a non-zero exit, never a panic.
    let cases: [(&[&str], &str); 5] = [
        (&["--from", "-5,4", "--to", "36,36"], "outside"),
        (&["--from", "4,4", "--to", "36,36", "--clearance", "1.6"], "no path"),
        (&["--from", "8.1,4", "--to", "36,36"], "is blocked"),
        (&["--from", "nan,4", "--to", "36,36"], "not a finite point"),
        (&["--from", "4;4", "--to", "36,36"], "is not x,y"),
    ];
    let mut codes = std::collections::HashSet::new();
    for (args, expect) in cases {
        let mut all = vec!["plan", "--map", maze.to_str().unwrap()];
        all.extend_from_slice(args);
        let (code, _, err) = run(&all);
        assert!(code != 0 && !err.contains("panicked"), "{args:?}: {code} {err}");
        assert!(err.to_lowercase().contains(expect), "{args:?}: {err}");
        codes.insert(code);
    }
    assert!(codes.len() >= 4, "distinct exit codes expected: {codes:?}");
    let (code, _, err) = run(&["plan", "--map", "/nonexistent.toml", "--from", "1,1", "--to", "2,2"]);
    assert!(code != 0 && err.contains("bad map file"), "{err}");
}

/// `simulate` of a run in which a body touched something exits 1 (its files written), so that
/// a script around it sees the crash: the reactive repro through overlapping circles with the
/// safety filter off drives into them.
#[test]
fn simulate_exits_1_after_a_contact() {
    let dir = std::env::temp_dir().join(format!("formation-contact-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let repro = workspace().join("../shared/repro/safety/overlapping_circles_reactive.toml");
    let text = std::fs::read_to_string(repro)
        .unwrap()
        .replace("[control]\nrate_hz = 50.0\n", "[control]\nrate_hz = 50.0\n\n[control.safety]\nenabled = false\n");
    assert!(text.contains("enabled = false"));
    let p = dir.join("unfiltered.toml");
    std::fs::write(&p, text).unwrap();
    let out = dir.join("o");
    let (code, _, err) = run(&["simulate", "--scenario", p.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("contacts (robot-obstacle"), "{err}");
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert!(metrics["robots"][0]["collisions"].as_u64().unwrap() >= 1, "{metrics}");
}

/// Logs written to a pipe carry no terminal colour codes.
#[test]
fn logs_to_a_pipe_are_plain_text() {
    let file = workspace().join("../shared/repro/safety/follower_hits_cluster_planned.toml");
    let out = std::env::temp_dir().join(format!("formation-cli-plain-{}", std::process::id()));
    let (code, _, err) = run(&["simulate", "--scenario", file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("WARN"), "the run logs a warning: {err}");
    assert!(!err.contains('\u{1b}'), "colour codes in a piped log: {err:?}");
}

/// A configuration that validates but that `run` would not start with: `check-config` says
/// so with exit 2 (as `run` does), naming the reason.
#[test]
fn check_config_makes_every_check_run_makes() {
    let dir = std::env::temp_dir().join(format!("formation-preflight-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let demo = formation_config::EMBEDDED_DEFAULT;
    // 1100 robots on a grid, 1.5 m apart, in the per-robot layout (at most 1024).
    let mut crowd = String::from("[fleet]\nname = \"crowd\"\n[control]\nchannel_layout = \"per-robot\"\n");
    crowd += "[[robots]]\nid = \"r0\"\nrole = \"leader\"\nstart = [1.0, 1.0, 0.0]\n";
    for i in 1..1100 {
        let (x, y) = (1.0 + (i % 25) as f64 * 1.5, 1.0 + (i / 25) as f64 * 1.5);
        let (dx, dy) = (x - 1.0, y - 1.0);
        crowd += &format!(
            "[[robots]]\nid = \"r{i}\"\nrole = \"follower\"\nleaders = [\"r0\"]\nslot = {{ l_d = {:.4}, psi_d = {:.4} }}\nstart = [{x}, {y}, 0.0]\n",
            dx.hypot(dy),
            dy.atan2(dx)
        );
    }
    crowd += "[map.bounds]\nmin = [0.0, 0.0]\nmax = [40.0, 70.0]\n";
    let cases = [
        ("overlap.toml", demo.replacen("start = [2.4, 8.866, 0.0]", "start = [3.1, 8.1, 0.0]", 1), "overlaps robot"),
        (
            "nokey.toml",
            demo.replacen("system_id = 1 ", "signing_key_file = \"/nonexistent/fleet.key\"\nsystem_id = 1 ", 1),
            "signing_key_file",
        ),
        (
            "longname.toml",
            demo.replacen("name = \"demo\"", &format!("name = \"{}\"", "f".repeat(300)), 1),
            "at most 64",
        ),
        ("crowd.toml", crowd, "channel_layout = \"fleet\""),
    ];
    for (name, text, expect) in cases {
        let p = dir.join(name);
        std::fs::write(&p, &text).unwrap();
        let (code, _, err) = run(&["check-config", p.to_str().unwrap()]);
        assert_eq!(code, 2, "{name}: {err}");
        assert!(err.contains(expect), "{name}: {err}");
        // `run` refuses it the same way, before driving anything.
        if name != "longname.toml" {
            let (code, _, err) = run(&["run", "--config", p.to_str().unwrap(), "--duration", "1"]);
            assert_eq!(code, 2, "run {name}: {err}");
            assert!(err.contains(expect), "run {name}: {err}");
        }
    }
}

/// Issue 18: `run --record-response` logs what the HAL sent and what the rovers did, and
/// `identify` fits the vehicle model back from that log: here the simulated rover-corner
/// vehicles (the scenario's `[vehicle]`: delay, speed lag, yaw lag and damping, turn-rate cap),
/// driven in real time through the whole loop and HAL on a short route with two corners.
#[test]
fn a_recorded_run_identifies_the_vehicle_it_drove() {
    let dir = std::env::temp_dir().join(format!("formation-identify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let base = std::fs::read_to_string(scenario("rover-corner")).unwrap();
    let short = base.replace("goals = [[3.0, 23.0], [23.0, 23.0]]", "goals = [[3.0, 4.5], [4.5, 4.5], [4.5, 6.0]]");
    assert_ne!(short, base, "the route of rover-corner changed; update this test");
    let config = dir.join("short-corners.toml");
    std::fs::write(&config, short).unwrap();
    let log = dir.join("response.csv");
    let (code, out, err) = run(&[
        "run",
        "--config",
        config.to_str().unwrap(),
        "--duration",
        "8",
        "--no-goal-server",
        "--record-response",
        log.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{out}{err}");
    let (code, fit, err) = run(&["identify", "--log", log.to_str().unwrap(), "--robot", "leader"]);
    assert_eq!(code, 0, "{fit}{err}");
    let value = |key: &str| -> f64 {
        let line = fit.lines().find(|l| l.starts_with(&format!("{key} = "))).unwrap_or_else(|| panic!("{key}: {fit}"));
        line.split(" = ").nth(1).unwrap().parse().unwrap()
    };
    let truth = formation_config::load_file(&scenario("rover-corner")).unwrap().robots[0].params.vehicle;
    for (key, truth, tolerance) in [
        ("delay", truth.delay, 0.03),
        ("speed_time_constant", truth.speed_time_constant, 0.1),
        ("turn_time_constant", truth.turn_time_constant, 0.03),
        ("turn_damping", truth.turn_damping, 0.1),
    ] {
        assert!((value(key) - truth).abs() <= tolerance, "{key} = {} (true {truth}):\n{fit}", value(key));
    }
    // A cap is what the log showed, never more than the vehicle's; here the controller itself
    // keeps within the configured cap, so the log need not show it acting.
    let cap = truth.max_turn_rate;
    assert!(fit.contains("# max_turn_rate: not seen acting") || value("max_turn_rate") <= cap + 0.01, "{fit}");
    assert!(fit.contains("id = \"leader\"") && !fit.contains("id = \"tail\""), "{fit}");
    // Bad input is a clear error.
    std::fs::write(dir.join("bad.csv"), "time_s,robot,kind,v_mps,w_radps\n0.0,leader,sent,0,0\n").unwrap();
    let (code, _, err) = run(&["identify", "--log", dir.join("bad.csv").to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(err.contains("bad.csv:2") && err.contains("kind `sent`"), "{err}");
}
