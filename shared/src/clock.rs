//! The clock of every message timestamp (feature `std`): CLOCK_MONOTONIC in nanoseconds, and
//! an absolute-deadline sleep on it for drift-free periodic publishing.

/// CLOCK_MONOTONIC in nanoseconds.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid clock id and a valid out pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (absolute, `clock_nanosleep` with
/// `TIMER_ABSTIME`, so periods do not accumulate drift); returns early only on a signal
/// (EINTR), so the caller can check for termination. Returns `false`, without sleeping,
/// when the deadline has already passed.
pub fn sleep_until(deadline_ns: u64) -> bool {
    if monotonic_ns() >= deadline_ns {
        return false;
    }
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: valid pointers; a null remainder is allowed with TIMER_ABSTIME.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        );
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleeps_until_the_deadline_and_the_clock_advances() {
        let start = monotonic_ns();
        let deadline = start + 2_000_000;
        assert!(sleep_until(deadline), "a future deadline is slept to");
        assert!(monotonic_ns() >= deadline);
        // A deadline in the past returns without sleeping.
        assert!(!sleep_until(start));
    }
}
