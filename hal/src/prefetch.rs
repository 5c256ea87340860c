//! Cache prefetch hints for the fleet samples, whose cache lines the other process's core
//! last touched: asking for the lines a few entries ahead lets the misses overlap instead of
//! each waiting for the one before. Hints only: they never fault and change no program state,
//! and they compile to nothing off x86-64.

/// Asks the CPU to bring every cache line of `value` into its caches for reading.
#[inline(always)]
pub fn for_read<T>(value: &T) {
    each_line(value, |line| {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: PREFETCHT0 never faults and changes no program state, whatever the address.
        unsafe {
            core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T0 }>(line.cast());
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = line;
    });
}

/// Asks the CPU to bring every cache line of `value` into its caches in the exclusive state,
/// ready to be written: the request for ownership then overlaps the work before the stores.
/// On x86-64 CPUs without PREFETCHW (checked once, with CPUID) it is a read prefetch.
#[inline(always)]
pub fn for_write<T>(value: &T) {
    #[cfg(target_arch = "x86_64")]
    write_hint(value, has_prefetchw());
    #[cfg(not(target_arch = "x86_64"))]
    let _ = value;
}

/// Asks the CPU once, now, whether it has PREFETCHW, so that no [`for_write`] does. CPUID makes
/// a virtual machine exit to its hypervisor: call this at start-up, not in a tick.
pub fn init() {
    #[cfg(target_arch = "x86_64")]
    let _ = has_prefetchw();
}

/// [`for_write`] with the CPU's answer given: PREFETCHW if `with_intent_to_write` (only where
/// the CPU has it), a read prefetch otherwise.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn write_hint<T>(value: &T, with_intent_to_write: bool) {
    each_line(value, |line| {
        #[cfg(target_arch = "x86_64")]
        if with_intent_to_write {
            // SAFETY: PREFETCHW exists on this CPU (CPUID said so); it never faults and
            // changes no program state (it only moves a cache line), whatever the address.
            unsafe {
                core::arch::asm!("prefetchw [{0}]", in(reg) line, options(nostack, preserves_flags, readonly));
            }
        } else {
            // SAFETY: as in `for_read`.
            unsafe {
                core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T0 }>(line.cast());
            }
        }
    });
}

/// Whether the CPU has PREFETCHW (CPUID leaf 0x8000_0001, ECX bit 8), asked once.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn has_prefetchw() -> bool {
    use core::sync::atomic::{AtomicU8, Ordering};
    const UNKNOWN: u8 = 0;
    const YES: u8 = 1;
    const NO: u8 = 2;
    static ANSWER: AtomicU8 = AtomicU8::new(UNKNOWN);
    match ANSWER.load(Ordering::Relaxed) {
        YES => true,
        NO => false,
        _ => {
            use core::arch::x86_64::__cpuid;
            let yes = __cpuid(0x8000_0000).eax >= 0x8000_0001 && __cpuid(0x8000_0001).ecx & (1 << 8) != 0;
            ANSWER.store(if yes { YES } else { NO }, Ordering::Relaxed);
            yes
        }
    }
}

/// Calls `f` with one address in each 64-byte cache line that `value` touches.
#[inline(always)]
fn each_line<T>(value: &T, mut f: impl FnMut(*const u8)) {
    let start = (value as *const T).cast::<u8>();
    let size = size_of::<T>();
    let mut offset = 0;
    while offset < size + 63 {
        f(start.wrapping_add(offset.min(size.saturating_sub(1))));
        offset += 64;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hints_leave_the_data_alone() {
        // Sizes below, at and above a cache line, and a zero-sized value.
        let small = [7u8; 3];
        let line = [9u64; 8];
        let big = [[1.5f64; 9]; 5];
        for_read(&small);
        for_write(&small);
        for_read(&line);
        for_write(&line);
        for_read(&big);
        for_write(&big);
        for_write(&());
        // The fallback of CPUs without PREFETCHW, whatever this one has.
        #[cfg(target_arch = "x86_64")]
        {
            write_hint(&small, false);
            write_hint(&big, false);
        }
        assert_eq!((small, line, big), ([7u8; 3], [9u64; 8], [[1.5f64; 9]; 5]));
    }

    /// The CPUID answer agrees with the kernel's (`3dnowprefetch` is Linux's name for it).
    #[cfg(all(target_arch = "x86_64", target_os = "linux"))]
    #[test]
    fn prefetchw_detection_agrees_with_the_kernel() {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap();
        let flags = cpuinfo.lines().find(|l| l.starts_with("flags")).unwrap();
        let kernel = flags.split_whitespace().any(|f| f == "3dnowprefetch");
        assert_eq!(has_prefetchw(), kernel, "{flags}");
        assert_eq!(has_prefetchw(), kernel, "the cached answer");
    }
}
