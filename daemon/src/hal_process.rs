//! The HAL bridge of `formationd run` in its own supervised process, for fleets with MAVLink
//! robots: a crash of the control loop must not leave rovers driving on their last set-point
//! until ArduPilot's own 3 s GUIDED timeout.
//!
//! The child is `formationd hal --config FILE` (every robot of the fleet, simulated ones too,
//! so that either channel layout works). It gets SIGTERM when the loop dies
//! (`PR_SET_PDEATHSIG`), on which it commands every robot to zero (and HOLD) and exits; even
//! without that signal its bridge stops every robot that gets no command for
//! `[control.failsafe] command_timeout`. The loop restarts a child that exits (after
//! [`RESTART_DELAY`]); while it is down the robots' states go stale and the loop's automata
//! fall to FAILSAFE. Under systemd the child lives in the service's control group: a stop
//! signals both, a restart of the service kills the old child.

use anyhow::{Context, Result};
use formation_hal::clock::{now_ns, secs_to_ns};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A HAL process that exited is started again this long after, s.
pub const RESTART_DELAY: f64 = 1.0;
/// A HAL process asked to stop is killed if it has not exited after this long.
const STOP_GRACE: Duration = Duration::from_secs(5);

/// The supervised HAL process.
#[derive(Debug)]
pub struct HalProcess {
    config: PathBuf,
    /// The set-point / response log the HAL records (`formationd hal --record-response`).
    record: Option<PathBuf>,
    child: Option<Child>,
    /// When a HAL that exited is started again (monotonic ns).
    restart_at: Option<u64>,
    restarts: u32,
    /// The CPUs this process could run on before the loop's real-time setup pinned it: every
    /// child gets them back (a restarted child is forked from the pinned loop thread).
    cpus: libc::cpu_set_t,
}

impl HalProcess {
    /// Starts `formationd hal --config config` as a child of this process.
    pub fn spawn(config: &Path, record: Option<&Path>) -> Result<Self> {
        let record = record.map(Path::to_path_buf);
        // SAFETY: a zeroed cpu_set_t is an empty set; sched_getaffinity fills it (on failure,
        // every CPU: the kernel keeps the child to those it may use).
        let mut cpus: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        if unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut cpus) } != 0 {
            for cpu in 0..libc::CPU_SETSIZE as usize {
                unsafe { libc::CPU_SET(cpu, &mut cpus) };
            }
        }
        let mut p = Self { config: config.to_path_buf(), record, child: None, restart_at: None, restarts: 0, cpus };
        p.start()?;
        Ok(p)
    }

    /// The child's process id, while it runs.
    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }

    /// How often the child was started again.
    pub fn restarts(&self) -> u32 {
        self.restarts
    }

    fn start(&mut self) -> Result<()> {
        let exe = std::env::current_exe().context("locating the formationd binary for the HAL process")?;
        let parent = std::process::id();
        let mut cmd = Command::new(exe);
        cmd.arg("hal").arg("--config").arg(&self.config);
        if let Some(r) = &self.record {
            // A restarted HAL goes on with the same log.
            cmd.arg("--record-response").arg(r);
            if self.restarts > 0 {
                cmd.arg("--record-append");
            }
        }
        cmd.stdin(Stdio::null())
            // systemd's notifications and watchdog belong to the loop (NotifyAccess=main).
            .env_remove("NOTIFY_SOCKET")
            .env_remove("WATCHDOG_USEC")
            .env_remove("WATCHDOG_PID");
        let cpus = self.cpus;
        // SAFETY: between fork and exec only async-signal-safe calls (system calls: prctl,
        // getppid, sched_setscheduler, sched_setaffinity).
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // The loop died before the signal was armed: do not start. (Raising SIGTERM
                // would only reach the loop's inherited handler until exec.)
                if libc::getppid() as u32 != parent {
                    return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
                }
                // A child forked from the loop thread inherits its SCHED_FIFO priority and its
                // CPU: the HAL gets the default policy and the CPUs it had before that setup.
                let normal = libc::sched_param { sched_priority: 0 };
                if libc::sched_setscheduler(0, libc::SCHED_OTHER, &normal) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // Best effort: a cpuset may have changed since; the kernel then keeps the mask.
                let _ = libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &cpus);
                Ok(())
            });
        }
        let child = cmd.spawn().context("starting the HAL process (formationd hal)")?;
        tracing::info!(pid = child.id(), config = %self.config.display(), "HAL bridge started in its own process");
        self.child = Some(child);
        self.restart_at = None;
        Ok(())
    }

    /// Checks the child: one that exited is logged and started again after [`RESTART_DELAY`].
    /// Call it every few ticks (it does not block).
    pub fn supervise(&mut self) {
        let now = now_ns();
        if let Some(child) = self.child.as_mut() {
            match child.try_wait() {
                Ok(None) => return,
                Ok(Some(status)) => {
                    tracing::error!(
                        pid = child.id(),
                        %status,
                        "the HAL process exited: the robots' states go stale (FAILSAFE); starting it again in {RESTART_DELAY} s"
                    );
                }
                Err(e) => {
                    // Not known to have exited: it is stopped before another one starts (two
                    // HALs must never command the same vehicles).
                    tracing::error!(error = %e, "cannot check the HAL process: stopping it; starting it again in {RESTART_DELAY} s");
                    let _ = child.kill();
                    let _ = child.wait();
                }
            }
            self.child = None;
            self.restart_at = Some(now + secs_to_ns(RESTART_DELAY));
        }
        if self.restart_at.is_some_and(|t| now >= t) {
            self.restarts += 1;
            if let Err(e) = self.start() {
                tracing::error!(error = %format!("{e:#}"), "the HAL process did not start; trying again in {RESTART_DELAY} s");
                self.restart_at = Some(now + secs_to_ns(RESTART_DELAY));
            }
        }
    }

    /// Asks the child to stop (SIGTERM: every robot commanded to zero) and waits for it.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        let Some(mut child) = self.child.take() else { return };
        // SAFETY: signalling our own child.
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
        let t0 = Instant::now();
        while t0.elapsed() < STOP_GRACE {
            match child.try_wait() {
                Ok(Some(status)) => {
                    tracing::info!(%status, "HAL process stopped");
                    return;
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(10)),
                Err(_) => break,
            }
        }
        tracing::error!(pid = child.id(), "the HAL process did not stop in time: killed");
        let _ = child.kill();
        let _ = child.wait();
    }
}

impl Drop for HalProcess {
    fn drop(&mut self) {
        self.shutdown();
    }
}
