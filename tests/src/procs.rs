//! Child processes of the end-to-end tests: `formationd` commands that are killed when a test
//! ends (pass or fail), and waiting on the fleet's status service.

use crate::formationd;
use formation_control::automaton::Mode;
use formation_hal::wire::StatusMsg;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A child process, killed on drop.
pub struct Proc(pub Child);

impl Proc {
    /// `formationd ARGS` with stdin, stdout and stderr discarded.
    pub fn spawn(args: &[&str]) -> Self {
        Self::spawn_logged(args, None)
    }

    /// `formationd ARGS` with stderr (the log) written to `log`, if given.
    pub fn spawn_logged(args: &[&str], log: Option<&std::path::Path>) -> Self {
        let stderr = match log {
            Some(p) => Stdio::from(std::fs::File::create(p).expect("creating the log file")),
            None => Stdio::null(),
        };
        Proc(
            Command::new(formationd())
                .args(args)
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(stderr)
                .spawn()
                .expect("spawn formationd"),
        )
    }
    /// SIGKILL, then reap.
    pub fn kill9(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
    /// SIGTERM, then the exit code (`None`: killed after 10 s without exiting).
    pub fn term(&mut self) -> Option<i32> {
        // SAFETY: signalling our own child.
        unsafe { libc::kill(self.0.id() as libc::pid_t, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if let Ok(Some(s)) = self.0.try_wait() {
                return s.code();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        self.kill9();
        None
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            self.kill9();
        }
    }
}

/// Waits until `pred` holds for the newest status, or panics after `timeout`.
pub fn wait_status(
    sub: &formation_hal::channels::Subscriber<StatusMsg>,
    timeout: Duration,
    what: &str,
    pred: impl Fn(&StatusMsg) -> bool,
) -> StatusMsg {
    let t0 = Instant::now();
    let mut last = None;
    while t0.elapsed() < timeout {
        if let Some(s) = sub.newest().unwrap() {
            if pred(&s) {
                return s;
            }
            last = Some(s);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let modes: Vec<&str> = last
        .map(|s| s.modes[..s.robots as usize].iter().map(|&m| Mode::from_u8(m).map_or("?", |m| m.name())).collect())
        .unwrap_or_default();
    panic!("timed out waiting for {what}; last modes {modes:?}");
}

/// The text of `file` between `after` and the next `"` (a value of a TOML file).
pub fn quoted_after(file: &std::path::Path, after: &str) -> String {
    let text = std::fs::read_to_string(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    let rest = text.split(after).nth(1).unwrap_or_else(|| panic!("`{after}` not in {}", file.display()));
    rest.split('"').next().unwrap_or_default().to_string()
}

/// Every robot's mode in a status.
pub fn modes(s: &StatusMsg) -> Vec<Mode> {
    s.modes[..s.robots as usize].iter().map(|&m| Mode::from_u8(m).unwrap()).collect()
}
