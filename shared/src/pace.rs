//! Pacing of a periodic publisher (feature `std`): the one set of absolute deadlines, the one
//! lateness count and the one resync rule that drive-sim, the bridge and the latency harness
//! share.
//!
//! Tick `i` is due at `anchor + (i − anchor_index) · period`: absolute deadlines, so the rate
//! does not drift whatever the per-tick work, and a tick that has nothing to publish (a silent
//! stretch of a log) still takes its time. A tick published more than `late_ns` after its
//! deadline counts as late. A publisher more than [`RESYNC_PERIODS`] periods behind does not
//! burst to catch up: the next tick is re-anchored one period after the late one was published
//! (counted as a resync).
//!
//! The bookkeeping takes the time as an argument ([`Pacer::account`]), so tests drive it with
//! a hand-set clock; [`Pacer::sleep_until_due`] is the one place that sleeps.

use crate::clock::{monotonic_ns, sleep_until};

/// How far behind (in periods) a publisher may fall before it skips ahead.
pub const RESYNC_PERIODS: u64 = 100;

/// How fast a publisher goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// One tick per period, on absolute CLOCK_MONOTONIC deadlines ([`Pacer`]).
    Realtime,
    /// As fast as possible (no sleeping). A live consumer that cannot keep up loses samples
    /// (the queue keeps the newest 256); use it for recordings and offline consumers.
    Max,
}

impl Pace {
    /// The names [`Pace`] parses from (`--pace`).
    pub const NAMES: &'static [&'static str] = &["realtime", "max"];
}

impl core::str::FromStr for Pace {
    type Err = crate::UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        crate::by_name(s, Self::NAMES, &[Pace::Realtime, Pace::Max])
    }
}

impl Pace {
    /// Logs a warning when `self` is [`Pace::Max`] and live consumers are subscribed: a
    /// publisher at full speed outruns a consumer that works per sample, which then loses
    /// samples (a replay of 43,602 samples into a live runtime lost 24,929 of them).
    pub fn warn_if_outrunning(self, subscribers: usize) {
        if self == Pace::Max && subscribers > 0 {
            tracing::warn!(
                subscribers,
                "--pace max publishes as fast as possible: a live consumer that cannot keep up \
                 loses samples (its queue keeps the newest 256); use --pace realtime for a \
                 live runtime"
            );
        }
    }
}

/// Counters of a [`Pacer`].
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct PaceStats {
    /// Ticks published more than the lateness bound after their deadline.
    pub late_ticks: u64,
    /// Largest lateness seen, µs.
    pub max_late_us: f64,
    /// Times the publisher fell more than [`RESYNC_PERIODS`] periods behind and skipped ahead.
    pub resyncs: u64,
}

/// Absolute deadlines with lateness accounting and resync (see the module docs).
#[derive(Debug, Clone)]
pub struct Pacer {
    period_ns: u64,
    late_ns: u64,
    anchor_ns: u64,
    anchor_index: u64,
    stats: PaceStats,
}

impl Pacer {
    /// Deadlines every `period_ns` (at least 1 ns) whose tick `first_index` is due one period
    /// after `now_ns`; a tick later than `late_ns` counts as late.
    pub fn new(period_ns: u64, late_ns: u64, first_index: u64, now_ns: u64) -> Self {
        let period_ns = period_ns.max(1);
        Self {
            period_ns,
            late_ns,
            anchor_ns: now_ns.saturating_add(period_ns),
            anchor_index: first_index,
            stats: PaceStats::default(),
        }
    }

    /// A pacer whose first tick `first_index` is due one period from now.
    pub fn start(period_ns: u64, late_ns: u64, first_index: u64) -> Self {
        Self::new(period_ns, late_ns, first_index, monotonic_ns())
    }

    /// The deadline of tick `index` (CLOCK_MONOTONIC ns).
    pub fn deadline(&self, index: u64) -> u64 {
        let ahead = index.saturating_sub(self.anchor_index);
        self.anchor_ns
            .saturating_add(ahead.saturating_mul(self.period_ns))
    }

    /// Sleeps until tick `index` is due; `false` (at once) when `running` says to stop, which
    /// is asked after every wake-up (a signal interrupts the sleep).
    pub fn sleep_until_due(&self, index: u64, mut running: impl FnMut() -> bool) -> bool {
        let deadline = self.deadline(index);
        while monotonic_ns() < deadline {
            sleep_until(deadline);
            if !running() {
                return false;
            }
        }
        true
    }

    /// Accounts tick `index` published at `now_ns`: counts it late beyond the bound, and
    /// re-anchors (the next tick due one period after `now_ns`) when it is more than
    /// [`RESYNC_PERIODS`] periods late. Returns its lateness, ns.
    pub fn account(&mut self, index: u64, now_ns: u64) -> u64 {
        let late = now_ns.saturating_sub(self.deadline(index));
        if late > self.late_ns {
            self.stats.late_ticks += 1;
            if self.stats.late_ticks.is_power_of_two() {
                tracing::warn!(
                    seq = index,
                    late_us = late as f64 / 1e3,
                    late_ticks = self.stats.late_ticks,
                    "late tick"
                );
            }
        }
        self.stats.max_late_us = self.stats.max_late_us.max(late as f64 / 1e3);
        if late > RESYNC_PERIODS * self.period_ns {
            self.stats.resyncs += 1;
            self.anchor_ns = now_ns.saturating_add(self.period_ns);
            self.anchor_index = index.saturating_add(1);
        }
        late
    }

    /// The counters so far.
    pub fn stats(&self) -> PaceStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn deadlines_are_absolute_and_count_late_ticks() {
        let mut p = Pacer::new(MS, MS / 5, 10, 0);
        assert_eq!((p.deadline(10), p.deadline(12)), (MS, 3 * MS));
        assert_eq!(p.account(10, MS + MS / 10), MS / 10);
        assert_eq!(p.stats().late_ticks, 0, "100 µs late is within 200 µs");
        p.account(11, 2 * MS + MS / 2);
        assert_eq!((p.stats().late_ticks, p.stats().resyncs), (1, 0));
        assert_eq!(p.stats().max_late_us, 500.0);
        // A late tick does not move the later deadlines.
        assert_eq!(p.deadline(12), 3 * MS);
        // A skipped index (a silent tick) keeps its slot.
        assert_eq!(p.deadline(20), 11 * MS);
    }

    #[test]
    fn far_behind_it_skips_ahead_instead_of_bursting() {
        let mut p = Pacer::new(MS, MS / 5, 0, 0);
        // Exactly RESYNC_PERIODS late: no resync yet.
        p.account(0, MS + RESYNC_PERIODS * MS);
        assert_eq!(p.stats().resyncs, 0);
        assert_eq!(p.deadline(1), 2 * MS);
        // 150 periods behind: re-anchored one period after now.
        p.account(1, 152 * MS);
        assert_eq!((p.stats().late_ticks, p.stats().resyncs), (2, 1));
        assert_eq!(p.deadline(2), 153 * MS);
        assert_eq!(p.deadline(3), 154 * MS);
    }

    #[test]
    fn a_zero_period_is_one_nanosecond_and_nothing_overflows() {
        // A zero period is taken as 1 ns: consecutive deadlines 1 ns apart.
        let mut p = Pacer::new(0, 0, u64::MAX - 1, u64::MAX - 5);
        assert_eq!(p.deadline(u64::MAX - 1), u64::MAX - 4);
        assert_eq!(p.deadline(u64::MAX), u64::MAX - 3);
        p.account(u64::MAX - 1, u64::MAX);
        assert_eq!(p.stats().late_ticks, 1);
        // Far behind at the last index: the resync saturates instead of wrapping.
        let mut p = Pacer::new(1, 0, u64::MAX, 0);
        p.account(u64::MAX, u64::MAX);
        assert_eq!(p.stats().resyncs, 1);
        assert_eq!(p.deadline(u64::MAX), u64::MAX);
    }

    #[test]
    fn sleeping_stops_when_told_and_returns_at_a_past_deadline() {
        let p = Pacer::new(MS, MS, 0, monotonic_ns());
        let mut asked = 0;
        let done = p.sleep_until_due(0, || {
            asked += 1;
            false
        });
        // Either it slept, woke at the deadline, asked and was told to stop, or the deadline
        // had already passed and it returned without asking.
        assert_eq!(done, asked == 0);
        assert!(monotonic_ns() >= p.deadline(0));
        // A past deadline: no sleep, `running` never asked.
        let past = Pacer::new(MS, MS, 5, 0);
        assert!(past.sleep_until_due(5, || panic!("asked")));
    }
}
