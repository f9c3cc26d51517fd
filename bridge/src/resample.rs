//! Zero-order-hold resampling of asynchronous signal updates onto the fixed sample grid.
//!
//! Each signal keeps its last value and the time it arrived. A sample at time `t` holds every
//! signal's last value whose age `t − arrival` is at most the staleness bound. A signal that
//! is older than the bound, or has never arrived, is **not** held: its field is NaN (never a
//! fabricated or extrapolated value), and the channel is flagged
//! [`motor_flags::STALE`]. The runtime refuses a NaN input of its model with
//! `INVALID_INPUT` and a NaN force, leaving its state untouched, so a stale model input can
//! never produce a plausible-looking estimate; a stale signal the model does not use leaves
//! the estimate valid.
//!
//! When no signal of the channel is fresh at all (the drive or the bus went silent), there
//! is no sample: [`Resampler::sample`] returns `None` and the bridge publishes nothing, so the
//! runtime's own "no data" heartbeat (`STALE`, NaN force) takes over.
//!
//! The drive's fault state (ODrive's heartbeat) is held the same way with its own bound,
//! [`DEFAULT_FAULT_STALE_MS`]: once reported, a fault state older than that is unknown, so
//! the channel is flagged `STALE` (and not `DRIVE_FAULT`: neither "fault" nor "no fault" is
//! claimed). A source that never reports a fault state (VESC, CSV) is not flagged for it.
//!
//! Signals the source does not provide (not in [`Resampler::new`]'s set) are NaN and never
//! make a sample stale.

use pushsense_shared::{MotorChannel, motor_flags};

use crate::signal::{Signal, SignalSet, Update};

/// Default staleness bound, ms. See the README ("Staleness"): at least one missed frame of a
/// drive streaming at ≥ 50 Hz (VESC's default status rate, 20 ms) passes, and a lost signal
/// is flagged within a quarter of the model's 100-sample window.
pub const DEFAULT_STALE_MS: u64 = 25;

/// Default staleness bound of the drive's fault state, ms: 3 × ODrive's default heartbeat
/// period (100 ms), so two missed heartbeats pass and a third flags the channel.
pub const DEFAULT_FAULT_STALE_MS: u64 = 300;

#[derive(Debug, Clone, Copy)]
struct HeldFault {
    fault: bool,
    at_ns: u64,
}

#[derive(Debug, Clone, Copy)]
struct Held {
    value: f32,
    at_ns: u64,
}

/// One resampled grid point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resampled {
    /// The drive channel (NaN for stale or absent signals; flags as described above).
    pub channel: MotorChannel,
    /// The force signal: `None` if the source has none, NaN if stale.
    pub force_n: Option<f32>,
    /// The encoder position, rev: `None` if not provided, NaN if stale (then the channel is
    /// flagged `STALE` as for a channel signal).
    pub position_rev: Option<f32>,
}

/// Holds the latest value of each signal (see the module docs).
#[derive(Debug, Clone)]
pub struct Resampler {
    held: [Option<Held>; Signal::ALL.len()],
    fault: Option<HeldFault>,
    provided: SignalSet,
    stale_after_ns: u64,
    fault_stale_after_ns: u64,
    base_flags: u32,
}

impl Resampler {
    /// A resampler for the `provided` signals with staleness bound `stale_after_ns`; every
    /// channel gets `base_flags` (e.g. [`motor_flags::REPLAYED`]) in addition. The fault
    /// state's bound is [`DEFAULT_FAULT_STALE_MS`].
    pub fn new(provided: SignalSet, stale_after_ns: u64, base_flags: u32) -> Self {
        Self {
            held: [None; Signal::ALL.len()],
            fault: None,
            provided,
            stale_after_ns,
            fault_stale_after_ns: DEFAULT_FAULT_STALE_MS * 1_000_000,
            base_flags,
        }
    }

    /// The same with staleness bound `fault_stale_after_ns` for the drive's fault state.
    pub fn with_fault_stale_after(mut self, fault_stale_after_ns: u64) -> Self {
        self.fault_stale_after_ns = fault_stale_after_ns;
        self
    }

    /// The flags every channel carries (given to [`Self::new`]).
    pub fn base_flags(&self) -> u32 {
        self.base_flags
    }

    /// Forgets every value (a replay starting over).
    pub fn reset(&mut self) {
        self.held = [None; Signal::ALL.len()];
        self.fault = None;
    }

    /// Records `update`, which arrived at `at_ns`. Updates of signals not provided are
    /// dropped.
    pub fn update(&mut self, update: Update, at_ns: u64) {
        match update {
            Update::Value(signal, value) if self.provided.contains(signal) => {
                self.held[signal.index()] = Some(Held { value, at_ns });
            }
            Update::Value(..) => {}
            Update::Fault(fault) => self.fault = Some(HeldFault { fault, at_ns }),
        }
    }

    fn fresh(&self, signal: Signal, t_ns: u64) -> Option<f32> {
        self.held[signal.index()]
            .filter(|h| t_ns.saturating_sub(h.at_ns) <= self.stale_after_ns)
            .map(|h| h.value)
    }

    /// The sample at `t_ns`, or `None` if no provided channel signal (or position) is fresh.
    pub fn sample(&self, t_ns: u64) -> Option<Resampled> {
        let mut values = [f32::NAN; Signal::MOTOR.len()];
        let mut any_stale = false;
        let mut any_fresh = false;
        for (slot, signal) in values.iter_mut().zip(Signal::MOTOR) {
            if !self.provided.contains(signal) {
                continue;
            }
            match self.fresh(signal, t_ns) {
                Some(v) => {
                    *slot = v;
                    any_fresh = true;
                }
                None => any_stale = true,
            }
        }
        if !any_fresh {
            return None;
        }
        let force_n = self
            .provided
            .contains(Signal::Force)
            .then(|| self.fresh(Signal::Force, t_ns).unwrap_or(f32::NAN));
        let mut flags = self.base_flags;
        if any_stale {
            flags |= motor_flags::STALE;
        }
        match self.fault {
            Some(f) if t_ns.saturating_sub(f.at_ns) > self.fault_stale_after_ns => {
                flags |= motor_flags::STALE;
            }
            Some(HeldFault { fault: true, .. }) => flags |= motor_flags::DRIVE_FAULT,
            Some(HeldFault { fault: false, .. }) | None => {}
        }
        Some(Resampled {
            channel: MotorChannel {
                dc_current_a: values[0],
                dc_voltage_v: values[1],
                speed_rpm: values[2],
                motor_current_a: values[3],
                flags,
                ..MotorChannel::default()
            },
            force_n,
            position_rev: self
                .provided
                .contains(Signal::Position)
                .then_some(values[4]),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn two_signals() -> Resampler {
        Resampler::new(
            SignalSet::of(&[Signal::DcCurrent, Signal::DcVoltage]),
            5 * MS,
            motor_flags::REPLAYED,
        )
    }

    #[test]
    fn holds_the_last_value_until_the_bound() {
        let mut r = two_signals();
        r.update(Update::Value(Signal::DcCurrent, 1.0), 0);
        r.update(Update::Value(Signal::DcVoltage, 24.0), 0);
        r.update(Update::Value(Signal::DcCurrent, 2.0), 2 * MS);
        let s = r.sample(3 * MS).unwrap();
        assert_eq!(
            (s.channel.dc_current_a, s.channel.dc_voltage_v),
            (2.0, 24.0)
        );
        assert_eq!(s.channel.flags, motor_flags::REPLAYED, "fresh, not stale");
        assert!(s.channel.speed_rpm.is_nan() && s.channel.motor_current_a.is_nan());
        assert_eq!(s.force_n, None);
        // Exactly at the bound the voltage (age 5 ms) is still held.
        assert_eq!(r.sample(5 * MS).unwrap().channel.dc_voltage_v, 24.0);
    }

    #[test]
    fn a_stale_signal_becomes_nan_and_flags_the_sample() {
        let mut r = two_signals();
        r.update(Update::Value(Signal::DcCurrent, 1.0), 0);
        r.update(Update::Value(Signal::DcVoltage, 24.0), 0);
        r.update(Update::Value(Signal::DcCurrent, 1.5), 4 * MS);
        let s = r.sample(6 * MS).unwrap();
        assert_eq!(s.channel.dc_current_a, 1.5);
        assert!(s.channel.dc_voltage_v.is_nan(), "never the old 24 V");
        assert_eq!(s.channel.flags, motor_flags::REPLAYED | motor_flags::STALE);
        // A fresh value clears it.
        r.update(Update::Value(Signal::DcVoltage, 23.0), 6 * MS);
        assert_eq!(
            r.sample(6 * MS).unwrap().channel.flags,
            motor_flags::REPLAYED
        );
    }

    #[test]
    fn nothing_is_fabricated_before_the_first_value_or_after_silence() {
        let mut r = two_signals();
        assert_eq!(r.sample(0), None, "nothing arrived");
        r.update(Update::Value(Signal::DcVoltage, 24.0), 0);
        let s = r.sample(MS).unwrap();
        assert!(s.channel.dc_current_a.is_nan(), "current never arrived");
        assert_eq!(s.channel.flags, motor_flags::REPLAYED | motor_flags::STALE);
        assert_eq!(r.sample(6 * MS), None, "everything stale: no sample");
        r.update(Update::Value(Signal::DcCurrent, 9.0), 7 * MS);
        r.reset();
        assert_eq!(r.sample(7 * MS), None, "reset forgets");
    }

    #[test]
    fn signals_not_provided_are_dropped_and_never_stale() {
        let mut r = two_signals();
        r.update(Update::Value(Signal::Speed, 100.0), 0);
        r.update(Update::Value(Signal::DcCurrent, 1.0), 0);
        r.update(Update::Value(Signal::DcVoltage, 24.0), 0);
        let s = r.sample(0).unwrap();
        assert!(s.channel.speed_rpm.is_nan());
        assert_eq!(
            s.channel.flags,
            motor_flags::REPLAYED,
            "the absent speed is not stale"
        );
    }

    #[test]
    fn force_and_fault() {
        let mut r = Resampler::new(SignalSet::of(&[Signal::DcCurrent, Signal::Force]), MS, 0);
        r.update(Update::Value(Signal::DcCurrent, 1.0), 0);
        r.update(Update::Value(Signal::Force, 80.0), 0);
        r.update(Update::Fault(true), 0);
        let s = r.sample(0).unwrap();
        assert_eq!(s.force_n, Some(80.0));
        assert_eq!(s.channel.flags, motor_flags::DRIVE_FAULT);
        r.update(Update::Value(Signal::DcCurrent, 1.0), 2 * MS);
        r.update(Update::Fault(false), 2 * MS);
        let s = r.sample(2 * MS).unwrap();
        assert!(s.force_n.unwrap().is_nan(), "stale force is NaN truth");
        assert_eq!(
            s.channel.flags, 0,
            "a stale force does not flag the channel"
        );
    }

    #[test]
    fn a_fault_state_goes_stale_after_its_own_bound() {
        let mut r = Resampler::new(SignalSet::of(&[Signal::DcCurrent]), 5 * MS, 0)
            .with_fault_stale_after(300 * MS);
        r.update(Update::Fault(true), 0);
        for t in [0, 300 * MS, 301 * MS] {
            r.update(Update::Value(Signal::DcCurrent, 1.0), t);
        }
        assert_eq!(
            r.sample(300 * MS).unwrap().channel.flags,
            motor_flags::DRIVE_FAULT
        );
        let s = r.sample(301 * MS).unwrap();
        assert_eq!(
            s.channel.flags,
            motor_flags::STALE,
            "an old fault is unknown: stale, neither fault nor no fault"
        );
        assert_eq!(
            s.channel.dc_current_a, 1.0,
            "the fresh signal is still held"
        );
        r.update(Update::Fault(false), 302 * MS);
        r.update(Update::Value(Signal::DcCurrent, 1.0), 302 * MS);
        assert_eq!(
            r.sample(302 * MS).unwrap().channel.flags,
            0,
            "a heartbeat clears it"
        );
        r.update(Update::Value(Signal::DcCurrent, 1.0), 603 * MS);
        assert_eq!(
            r.sample(603 * MS).unwrap().channel.flags,
            motor_flags::STALE,
            "an old \"no fault\" is not held either"
        );
        r.reset();
        r.update(Update::Value(Signal::DcCurrent, 1.0), 700 * MS);
        assert_eq!(
            r.sample(700 * MS).unwrap().channel.flags,
            0,
            "without a fault report (VESC, CSV, a new pass) there is nothing to go stale"
        );
    }
}
