//! Recordings and the live view opened in Foxglove Studio itself: the open-source
//! `@foxglove/studio-base` 1.48.0 in headless Chromium, driven by `tests/foxglove-app/check.js`
//! (provisioned by `.ci/provision`). What the app cannot read (a JSON schema it rejects, a
//! message it cannot decode) shows as a "Player problem" and fails the test.

use crate::procs::Proc;
use crate::{formationd, workspace};
use std::path::Path;
use std::process::Command;

/// The layout of the demo fleet.
fn layout() -> String {
    workspace().join("docs/foxglove-layout.json").to_string_lossy().into_owned()
}

/// Runs `check.js` with `args`; its exit code and everything it printed.
fn check(args: &[&str]) -> (Option<i32>, String) {
    let dir = workspace().join("tests/foxglove-app");
    assert!(
        dir.join("node_modules/@foxglove/studio-base/assets").is_dir(),
        "{}/node_modules missing: run `bash .ci/provision` (installs the app and Chromium)",
        dir.display()
    );
    let out = Command::new("node").arg(dir.join("check.js")).args(args).output().expect("running node");
    (out.status.code(), format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)))
}

/// Every channel of the demo fleet's recording, by topic and by schema name.
fn channel_names() -> Vec<String> {
    let cfg = formation_config::load_str(formation_config::EMBEDDED_DEFAULT, "demo", None).unwrap();
    let ids: Vec<String> = cfg.robots.iter().map(|r| r.id.clone()).collect();
    let table = formationd::record::Channels::new(&ids);
    table.specs.iter().flat_map(|c| [c.topic.clone(), c.schema_name.to_string()]).collect()
}

/// The first mode change in `trace.csv`: its time (s) and the log line the recording has
/// for it (`id: FROM -> TO`).
fn first_mode_change(trace: &Path) -> (f64, String) {
    let text = std::fs::read_to_string(trace).unwrap();
    let mut last: std::collections::HashMap<String, String> = Default::default();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (time, id, mode) = (f[0].parse::<f64>().unwrap(), f[1].to_string(), f[7].to_string());
        if let Some(before) = last.insert(id.clone(), mode.clone()).filter(|b| *b != mode) {
            return (time, format!("{id}: {before} -> {mode}"));
        }
    }
    panic!("no mode change in {}", trace.display())
}

#[test]
fn a_recording_opens_in_foxglove_studio_with_the_layout() {
    let out = std::env::temp_dir().join(format!("formation-foxglove-app-{}", std::process::id()));
    let sim = Command::new(formationd()).args(["simulate", "--out", out.to_str().unwrap()]).output().unwrap();
    assert!(sim.status.success(), "{}", String::from_utf8_lossy(&sim.stderr));
    let (t, line) = first_mode_change(&out.join("trace.csv"));
    let mcap = out.join("run.mcap").to_string_lossy().into_owned();
    // Played from a second before it, the Log panel shows the first mode change.
    let seek = format!("{:.2}", (t - 1.0).max(0.0));
    let layout = layout();
    let mut args = vec!["--mcap", mcap.as_str(), "--layout", layout.as_str(), "--seek", &seek, "--log", &line];
    let names = channel_names();
    for n in &names {
        args.extend(["--expect", n.as_str()]);
    }
    let (code, report) = check(&args);
    assert_eq!(code, Some(0), "{report}");
    for step in ["load", "topics", "panels", "log"] {
        assert!(report.contains(&format!("ok {step}:")), "{step} not checked: {report}");
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_live_view_opens_in_foxglove_studio_with_the_layout() {
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let addr = format!("127.0.0.1:{port}");
    let out = std::env::temp_dir().join(format!("formation-foxglove-live-{}", std::process::id()));
    let log = out.with_extension("log");
    let mut sim = Proc::spawn_logged(
        &["simulate", "--realtime", "--foxglove", &addr, "--out", out.to_str().unwrap()],
        Some(&log),
    );
    let url = format!("ws://{addr}");
    let layout = layout();
    let mut args = vec!["--ws", url.as_str(), "--layout", layout.as_str()];
    let names = channel_names();
    for n in &names {
        args.extend(["--expect", n.as_str()]);
    }
    let (code, report) = check(&args);
    let stopped = sim.term();
    let log = std::fs::read_to_string(&log).unwrap_or_default();
    assert_eq!(code, Some(0), "{report}\nsimulate log:\n{log}");
    for step in ["load", "topics", "panels"] {
        assert!(report.contains(&format!("ok {step}:")), "{step} not checked: {report}");
    }
    assert_eq!(stopped, Some(0), "simulate did not stop cleanly: {log}");
    let _ = std::fs::remove_dir_all(&out);
}
