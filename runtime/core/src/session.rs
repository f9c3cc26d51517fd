//! The per-sample policy of the runtime process, independent of any IPC: a [`Session`] takes
//! [`MotorSample`]s and a CLOCK_MONOTONIC time, and returns the [`ForceEstimate`] to publish.
//! The process feeds it from iceoryx2; tests feed it directly and drive the clock by hand.
//!
//! Policy (checked in this order for every sample):
//! 1. **Replay**: a sample whose timestamp is not newer than the last accepted one (an old run's
//!    history, a duplicate) is ignored — no estimate, counted in [`SessionStats::replayed`].
//! 2. **Publisher restart**: a newer timestamp with a sequence number that did not increase
//!    (a restarted publisher starts over at 0) resets the estimator state and flags the
//!    estimate `PUBLISHER_RESTART`.
//! 3. **Sequence gap**: a sequence number more than one ahead counts the missing samples in
//!    [`SessionStats::lost`] and flags the estimate `SEQUENCE_GAP`. The state is kept: a few
//!    lost milliseconds perturb a streaming LSTM far less than a cold start would; the
//!    disturbance observer integrates over the gap (and restarts after a long one).
//! 4. **Invalid input** (NaN, ±∞, |z| > `MAX_INPUT_Z`; for the observer, speed or current
//!    beyond its table's bounds; for every estimator, a channel flagged `DRIVE_FAULT`: a
//!    faulted drive's currents are not the motor's): the estimator flags it `INVALID_INPUT`
//!    with a NaN force and leaves its state untouched; the sample still counts as seen
//!    (sequence and timestamp advance).
//! 5. **Out of range** (an input outside the LSTM table's trained range, and the
//!    `OUT_OF_RANGE_HOLD_SAMPLES` after it): estimated as usual, flagged `OUT_OF_RANGE`,
//!    counted in [`SessionStats::out_of_range`].
//! 6. **No data**: when no sample arrived for `stale_after_ns` (since the last sample, or since
//!    the start), [`Session::poll_stale`] returns a heartbeat flagged `STALE` with a NaN force
//!    (repeated every `stale_after_ns` while silence lasts), so a consumer can tell "no push"
//!    (a valid estimate near 0 N) from "no data".
//!
//! The policy is the same for every estimator behind the [`SampleEstimator`] trait: the LSTM
//! ([`Session`]), the disturbance observer ([`DobSession`]) and the platform observer
//! ([`PlatformSession`]).
//!
//! Nothing here allocates.

use pushsense_shared::{DriveKinds, ForceEstimate, MotorSample, Push, estimate_flags};

use crate::dob::Dob;
use crate::{Estimator, PlatformObserver};

/// What an [`EstimatorSession`] needs from an estimator.
pub trait SampleEstimator {
    /// The `model_id` put on every estimate (the parameter table's checksum).
    fn model_id(&self) -> u32;
    /// Forgets the state (a publisher restart).
    fn reset(&mut self);
    /// The push for one sample (NaN when invalid) with its [`estimate_flags`].
    fn estimate(&mut self, sample: &MotorSample) -> Push;
    /// Whether samples from drives of the kinds `drives` are in its range (an LSTM: the
    /// kinds its table was trained on; the observers: any).
    fn accepts_drives(&self, _drives: DriveKinds) -> bool {
        true
    }
}

impl SampleEstimator for Estimator<'_> {
    fn model_id(&self) -> u32 {
        self.model().checksum()
    }

    fn reset(&mut self) {
        Estimator::reset(self);
    }

    fn estimate(&mut self, sample: &MotorSample) -> Push {
        let e = self.push_sample(sample);
        e.push(self.model().output_layout())
    }

    fn accepts_drives(&self, drives: DriveKinds) -> bool {
        self.model().trained_drives().accepts(drives)
    }
}

impl SampleEstimator for Dob {
    fn model_id(&self) -> u32 {
        self.id()
    }

    fn reset(&mut self) {
        Dob::reset(self);
    }

    fn estimate(&mut self, sample: &MotorSample) -> Push {
        let (force_n, flags) = self.push(sample);
        Push::along(force_n, flags)
    }
}

impl SampleEstimator for PlatformObserver {
    fn model_id(&self) -> u32 {
        self.id()
    }

    fn reset(&mut self) {
        PlatformObserver::reset(self);
    }

    fn estimate(&mut self, sample: &MotorSample) -> Push {
        self.push(sample)
    }
}

/// What a [`Fallback`] chooses by, on each publisher session's first sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Choice {
    /// `first` when the sample carries an IMU reading
    /// ([`Imu::is_reading`](pushsense_shared::Imu::is_reading)).
    ReadsImu,
    /// `first` when `first` was trained on the kinds of drive of the sample's channels
    /// ([`SampleEstimator::accepts_drives`]).
    DriveKinds,
}

/// Two estimators of one push: each publisher session (from the start, and again after every
/// restart) is answered by `first` when its first sample suits it ([`Self::by_imu`],
/// [`Self::by_drive_kinds`]) and by `other` when it does not. The choice holds for the
/// session: an IMU that stops reading later makes an IMU model answer `INVALID_INPUT`,
/// another kind of drive later is
/// `OUT_OF_RANGE`, as each would alone. Estimates carry the answering table's `model_id`
/// (`first`'s before the first sample).
#[derive(Debug, Clone)]
pub struct Fallback<A, B> {
    first: A,
    other: B,
    by: Choice,
    /// Whether `first` answers this session; `None` until its first sample.
    first_answers: Option<bool>,
}

impl<A, B> Fallback<A, B> {
    /// `imu` for sessions whose first sample carries an IMU reading, `fallback` for the others.
    pub fn by_imu(imu: A, fallback: B) -> Self {
        Self::new(imu, fallback, Choice::ReadsImu)
    }

    /// `first` for sessions whose first sample's kinds of drive it was trained on, `other` for
    /// the others.
    pub fn by_drive_kinds(first: A, other: B) -> Self {
        Self::new(first, other, Choice::DriveKinds)
    }

    fn new(first: A, other: B, by: Choice) -> Self {
        Self {
            first,
            other,
            by,
            first_answers: None,
        }
    }
}

impl<A: SampleEstimator, B: SampleEstimator> SampleEstimator for Fallback<A, B> {
    fn model_id(&self) -> u32 {
        match self.first_answers {
            Some(false) => self.other.model_id(),
            _ => self.first.model_id(),
        }
    }

    fn reset(&mut self) {
        self.first.reset();
        self.other.reset();
        self.first_answers = None;
    }

    fn accepts_drives(&self, drives: DriveKinds) -> bool {
        self.first.accepts_drives(drives) || self.other.accepts_drives(drives)
    }

    fn estimate(&mut self, sample: &MotorSample) -> Push {
        let (first, by) = (&self.first, self.by);
        if *self.first_answers.get_or_insert_with(|| match by {
            Choice::ReadsImu => sample.imu.is_reading(),
            Choice::DriveKinds => first.accepts_drives(DriveKinds::of_sample(sample)),
        }) {
            self.first.estimate(sample)
        } else {
            self.other.estimate(sample)
        }
    }
}

/// The session of the fixed-point LSTM.
pub type Session<'a> = EstimatorSession<Estimator<'a>>;
/// The session of the disturbance observer.
pub type DobSession = EstimatorSession<Dob>;
/// The session of the platform observer.
pub type PlatformSession = EstimatorSession<PlatformObserver>;

/// Counters of a [`Session`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SessionStats {
    /// Samples received (all of them, replays included).
    pub received: u64,
    /// Estimates made from samples (valid or flagged invalid).
    pub answered: u64,
    /// Samples flagged `INVALID_INPUT`.
    pub invalid: u64,
    /// Samples flagged `OUT_OF_RANGE`.
    pub out_of_range: u64,
    /// Sequence gaps seen.
    pub gaps: u64,
    /// Samples missing in those gaps.
    pub lost: u64,
    /// Publisher restarts detected.
    pub restarts: u64,
    /// Samples ignored because their timestamp was not newer than the last one.
    pub replayed: u64,
    /// `STALE` heartbeats produced.
    pub stale_heartbeats: u64,
}

/// The runtime's per-sample state machine around an estimator.
#[derive(Debug, Clone)]
pub struct EstimatorSession<E> {
    estimator: E,
    stale_after_ns: u64,
    last: Option<(u64, u64)>,
    /// Time of the last sample, or of the last heartbeat, or of the start.
    quiet_since_ns: u64,
    stats: SessionStats,
}

impl<E: SampleEstimator> EstimatorSession<E> {
    /// A session over `estimator`, starting at `now_ns`; heartbeats after `stale_after_ns` of
    /// silence (at least 1 ns).
    pub fn new(estimator: E, stale_after_ns: u64, now_ns: u64) -> Self {
        Self {
            estimator,
            stale_after_ns: stale_after_ns.max(1),
            last: None,
            quiet_since_ns: now_ns,
            stats: SessionStats::default(),
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> SessionStats {
        self.stats
    }

    /// The `model_id` put on the next estimate (the answering table's checksum).
    pub fn model_id(&self) -> u32 {
        self.estimator.model_id()
    }

    /// Handles one sample received at `now_ns`; `None` if it is ignored as a replay.
    pub fn on_sample(&mut self, sample: &MotorSample, now_ns: u64) -> Option<ForceEstimate> {
        self.stats.received += 1;
        let mut flags = 0;
        if let Some((last_seq, last_ts)) = self.last {
            if sample.timestamp_ns <= last_ts {
                self.stats.replayed += 1;
                return None;
            }
            if sample.seq <= last_seq {
                self.stats.restarts += 1;
                self.estimator.reset();
                flags |= estimate_flags::PUBLISHER_RESTART;
            } else if sample.seq > last_seq + 1 {
                self.stats.gaps += 1;
                // Saturating: two jumps to near u64::MAX (garbage sequence numbers) must
                // not overflow the counter (found by fuzzing/).
                self.stats.lost = self.stats.lost.saturating_add(sample.seq - last_seq - 1);
                flags |= estimate_flags::SEQUENCE_GAP;
            }
        }
        self.last = Some((sample.seq, sample.timestamp_ns));
        self.quiet_since_ns = now_ns;
        let mut push = self.estimator.estimate(sample);
        self.stats.answered += 1;
        if push.flags & estimate_flags::INVALID_INPUT != 0 {
            self.stats.invalid += 1;
        }
        if push.flags & estimate_flags::OUT_OF_RANGE != 0 {
            self.stats.out_of_range += 1;
        }
        push.flags |= flags;
        Some(push.message(sample.seq, sample.timestamp_ns, now_ns, self.model_id()))
    }

    /// When the next heartbeat is due if no sample arrives (CLOCK_MONOTONIC ns).
    pub fn stale_deadline_ns(&self) -> u64 {
        self.quiet_since_ns.saturating_add(self.stale_after_ns)
    }

    /// A `STALE` heartbeat if `now_ns` is at or past [`Self::stale_deadline_ns`]; it carries the
    /// last sample's sequence number and timestamp (0 before the first sample) and a NaN force.
    pub fn poll_stale(&mut self, now_ns: u64) -> Option<ForceEstimate> {
        if now_ns < self.stale_deadline_ns() {
            return None;
        }
        self.quiet_since_ns = now_ns;
        self.stats.stale_heartbeats += 1;
        let (seq, ts) = self.last.unwrap_or((0, 0));
        Some(Push::none(estimate_flags::STALE).message(seq, ts, now_ns, self.model_id()))
    }
}
