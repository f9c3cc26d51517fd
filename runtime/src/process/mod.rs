//! The runtime process (feature `std`): the live iceoryx2 loop ([`live`]) and the offline
//! evaluation over a drive-sim dataset ([`eval`]). The `pushsense-runtime` binary is a thin
//! clap front end over these.

pub mod eval;
pub mod live;

/// The shipped default model (`models/default.pstable`), embedded in the binary.
pub const DEFAULT_MODEL: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/default.pstable"
));

/// CLOCK_MONOTONIC in nanoseconds (the clock of every message timestamp).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid clock id and a valid out pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}
