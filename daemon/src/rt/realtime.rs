//! Optional real-time set-up: memory locking, SCHED_FIFO priority, CPU pinning and a CPU
//! latency request. Each step that is not permitted gives one clear warning (to stderr
//! unconditionally, and to the log), and the loop runs on without it.

use formation_config::RealtimeConfig;
use std::fs::File;
use std::io::Write;

/// What the set-up achieved. Keep it for as long as the loop runs: it holds the CPU latency
/// request, which the kernel drops when its file closes.
#[derive(Debug, Default)]
pub struct RealtimeStatus {
    /// `mlockall` succeeded.
    pub memory_locked: bool,
    /// SCHED_FIFO is in force at this priority.
    pub fifo_priority: Option<u8>,
    /// Pinned to this CPU.
    pub cpu: Option<usize>,
    /// The CPU latency request in force, if one was asked for and granted.
    pub cpu_latency: Option<CpuLatencyRequest>,
}

/// A PM QoS CPU latency request (`/dev/cpu_dma_latency`), in force while this value lives:
/// no CPU enters an idle state that takes longer than the request to leave.
#[derive(Debug)]
pub struct CpuLatencyRequest {
    _file: File,
    /// The requested latency, us.
    pub us: u32,
}

impl CpuLatencyRequest {
    /// The kernel's interface to the system-wide CPU latency request.
    pub const DEVICE: &'static str = "/dev/cpu_dma_latency";

    /// Asks that no CPU take longer than `us` to leave its idle state (0: idle CPUs poll
    /// instead of halting). Needs write access to [`CpuLatencyRequest::DEVICE`] (root, or a
    /// udev rule: see `daemon/systemd/`).
    pub fn new(us: u32) -> std::io::Result<Self> {
        let value = i32::try_from(us).map_err(|_| std::io::Error::from(std::io::ErrorKind::InvalidInput))?;
        let mut file = File::options().write(true).open(Self::DEVICE)?;
        // The device takes a native-endian s32; the request lasts until the file is closed.
        file.write_all(&value.to_ne_bytes())?;
        Ok(Self { _file: file, us })
    }
}

fn warn(what: &str) {
    warn_with(what, std::io::Error::last_os_error());
}

fn warn_with(what: &str, err: std::io::Error) {
    eprintln!("formationd: warning: {what}: {err}; running without it");
    tracing::warn!("{what}: {err}; running without it");
}

/// Pins the calling thread to `cpu`; false when the CPU does not exist or is not allowed.
/// Async-signal-safe (one system call), so it may run between fork and exec.
pub fn pin_to_cpu(cpu: usize) -> bool {
    if cpu >= libc::CPU_SETSIZE as usize {
        return false;
    }
    // SAFETY: a zeroed cpu_set_t is valid; CPU_SET writes within it for cpu < CPU_SETSIZE;
    // pid 0 is the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    }
}

/// Lowers the calling thread's nice value to `nice` (0 to 19; higher is kinder), for helper
/// threads whose bulk work (encoding a recording) should yield the CPU to the loop and the
/// HAL. False when it could not.
pub fn be_nice(nice: i32) -> bool {
    // SAFETY: gettid takes no arguments; on Linux, setpriority(PRIO_PROCESS, tid) sets that
    // one thread's nice value.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, nice.clamp(0, 19)) == 0
    }
}

/// Switches the calling thread to SCHED_FIFO at `priority`; false when not permitted.
/// Async-signal-safe (one system call), so it may run between fork and exec.
pub fn set_fifo(priority: u8) -> bool {
    let param = libc::sched_param { sched_priority: i32::from(priority) };
    // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 }
}

/// Applies `cfg` to the calling thread (and the process for memory locking).
pub fn setup(cfg: &RealtimeConfig) -> RealtimeStatus {
    let mut status = RealtimeStatus::default();
    if cfg.lock_memory {
        // SAFETY: mlockall takes flags only.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
            status.memory_locked = true;
        } else {
            warn("cannot lock memory (mlockall; needs CAP_IPC_LOCK or LimitMEMLOCK=infinity)");
        }
    }
    if let Some(cpu) = cfg.cpu {
        if pin_to_cpu(cpu) {
            status.cpu = Some(cpu);
        } else {
            warn(&format!("cannot pin the control loop to CPU {cpu}"));
        }
    }
    if let Some(us) = cfg.cpu_dma_latency_us {
        match CpuLatencyRequest::new(us) {
            Ok(request) => status.cpu_latency = Some(request),
            Err(e) => warn_with(
                &format!(
                    "cannot hold a CPU latency request of {us} us ({} needs root or a udev rule)",
                    CpuLatencyRequest::DEVICE
                ),
                e,
            ),
        }
    }
    if let Some(prio) = cfg.fifo_priority {
        if set_fifo(prio) {
            status.fifo_priority = Some(prio);
        } else {
            warn(&format!(
                "cannot switch to SCHED_FIFO priority {prio} (needs CAP_SYS_NICE or LimitRTPRIO; kernels with RT group scheduling refuse it inside services)"
            ));
        }
    }
    status
}

/// Raises the soft open-file limit to the hard limit: every iceoryx2 service keeps a few
/// descriptors open, and large fleets need thousands.
pub fn raise_fd_limit() {
    let mut lim = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit/setrlimit with a valid rlimit struct.
    unsafe {
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) == 0 && lim.rlim_cur < lim.rlim_max {
            lim.rlim_cur = lim.rlim_max;
            let _ = libc::setrlimit(libc::RLIMIT_NOFILE, &lim);
        }
    }
}
