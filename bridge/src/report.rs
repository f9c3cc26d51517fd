//! What a bridge run did: counters logged periodically and printed (or as JSON) at the end.

use pushsense_shared::motor_flags;
use pushsense_shared::pace::PaceStats;

use crate::candump::CandumpCounters;

/// What a bridge run did (printed as the final summary, and as JSON with `--json`).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Report {
    /// Samples published.
    pub published: u64,
    /// Truths published.
    pub truths: u64,
    /// Published samples flagged `STALE` (a signal older than the bound: NaN).
    pub stale_samples: u64,
    /// Grid ticks without a sample (every signal stale): nothing published.
    pub silent_ticks: u64,
    /// Passes over the source started.
    pub passes: u64,
    /// Lateness and resyncs (real-time pace).
    #[serde(flatten)]
    pub pace: PaceStats,
    /// Frame and line counters of a CAN source.
    pub can: Option<CandumpCounters>,
    /// A robot with its IMU (`--imu`): samples published without a reading (none fresh).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub samples_without_imu: Option<u64>,
    /// A robot with a force sensor (`--force-sensor`): samples published without a truth
    /// (no fresh reading).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub samples_without_truth: Option<u64>,
    /// `true` if SIGINT/SIGTERM ended the run.
    pub stopped_by_signal: bool,
}

impl Report {
    /// Logs the counters at info level.
    pub fn log(&self, what: &str) {
        match &self.can {
            Some(c) => tracing::info!(
                published = self.published,
                truths = self.truths,
                stale_samples = self.stale_samples,
                silent_ticks = self.silent_ticks,
                frames = c.frames.frames,
                decoded = c.frames.decoded,
                ignored = c.frames.ignored,
                unknown_id = c.frames.unknown_id,
                malformed = c.frames.malformed,
                error_frames = c.frames.error_frames,
                fd_frames = c.frames.unsupported,
                bad_lines = c.bad_lines,
                other_interface = c.other_interface,
                late_ticks = self.pace.late_ticks,
                "{what}"
            ),
            None => tracing::info!(
                published = self.published,
                truths = self.truths,
                stale_samples = self.stale_samples,
                silent_ticks = self.silent_ticks,
                passes = self.passes,
                late_ticks = self.pace.late_ticks,
                "{what}"
            ),
        }
    }

    /// Counts one tick's outcome.
    pub fn count(&mut self, flags: Option<u32>, truth_sent: bool) {
        match flags {
            Some(flags) => {
                self.published += 1;
                self.truths += u64::from(truth_sent);
                self.stale_samples += u64::from(flags & motor_flags::STALE != 0);
            }
            None => self.silent_ticks += 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_counts_published_stale_and_silent_ticks() {
        let mut r = Report::default();
        r.count(Some(motor_flags::REPLAYED), true);
        r.count(Some(motor_flags::STALE), false);
        r.count(None, false);
        assert_eq!(
            (r.published, r.truths, r.stale_samples, r.silent_ticks),
            (2, 1, 1, 1)
        );
    }
}
