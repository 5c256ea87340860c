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
/// On x86-64 CPUs without PREFETCHW the instruction is a no-op.
#[inline(always)]
pub fn for_write<T>(value: &T) {
    each_line(value, |line| {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: PREFETCHW never faults and changes no program state (it only moves a cache
        // line), whatever the address; CPUs without it execute the encoding as a NOP.
        unsafe {
            core::arch::asm!("prefetchw [{0}]", in(reg) line, options(nostack, preserves_flags, readonly));
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = line;
    });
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
