//! The monotonic clock and absolute-deadline sleeping: the only module that reads the clock or
//! sleeps. Times are `CLOCK_MONOTONIC` nanoseconds, comparable across processes on one machine.

/// Nanoseconds per second.
pub const NS_PER_S: u64 = 1_000_000_000;

/// Now, in `CLOCK_MONOTONIC` nanoseconds.
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * NS_PER_S + ts.tv_nsec as u64
}

/// Sleeps until the absolute monotonic time `deadline_ns` (`clock_nanosleep` with
/// `TIMER_ABSTIME`): no drift accumulates, and a signal only shortens the sleep.
/// Returns immediately when the deadline has passed.
#[inline]
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / NS_PER_S) as libc::time_t,
        tv_nsec: (deadline_ns % NS_PER_S) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be null with TIMER_ABSTIME.
        let rc =
            unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
        if rc != libc::EINTR {
            return;
        }
        if now_ns() >= deadline_ns {
            return;
        }
    }
}

/// Sleeps until `spin_ns` before the absolute deadline, then spins (reading the clock) until the
/// deadline: the core stays awake for the last stretch, so it does not pay the wake-up from an
/// idle state. `spin_ns = 0` is [`sleep_until_ns`].
#[inline]
pub fn sleep_then_spin_until_ns(deadline_ns: u64, spin_ns: u64) {
    if spin_ns > 0 {
        // Spinning a whole period (or more) never sleeps, not even a system call.
        let wake = deadline_ns.saturating_sub(spin_ns);
        if now_ns() < wake {
            sleep_until_ns(wake);
        }
        while now_ns() < deadline_ns {
            std::hint::spin_loop();
        }
    } else {
        sleep_until_ns(deadline_ns);
    }
}

/// Seconds to nanoseconds, saturating at zero for negative input.
#[inline]
pub fn secs_to_ns(s: f64) -> u64 {
    if s > 0.0 { (s * NS_PER_S as f64).round() as u64 } else { 0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleeps_to_an_absolute_deadline() {
        let start = now_ns();
        let deadline = start + 5_000_000;
        sleep_until_ns(deadline);
        let woke = now_ns();
        assert!(woke >= deadline, "woke {} ns early", deadline - woke);
        // A past deadline returns at once.
        let t = now_ns();
        sleep_until_ns(t - 1_000_000);
        assert!(now_ns() - t < 50_000_000);
    }

    #[test]
    fn spins_to_the_deadline_never_before() {
        for spin in [0, 200_000, 10_000_000] {
            let deadline = now_ns() + 2_000_000;
            sleep_then_spin_until_ns(deadline, spin);
            assert!(now_ns() >= deadline, "spin {spin} ns: woke early");
        }
    }
}
