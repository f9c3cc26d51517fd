//! The signals a bridge takes from a drive (or a log) and the updates that carry them.

use core::fmt;

/// One measured quantity, in the unit of the matching [`pushsense_shared::MotorChannel`] field
/// (or, for [`Signal::Force`], of [`pushsense_shared::GroundTruth::external_force_n`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Signal {
    /// DC-link current in amperes (`dc_current_a`).
    DcCurrent,
    /// DC-link voltage in volts (`dc_voltage_v`).
    DcVoltage,
    /// Mechanical rotor speed in rpm (`speed_rpm`).
    Speed,
    /// Torque-producing motor current in amperes (`motor_current_a`).
    MotorCurrent,
    /// External force from a force sensor in newtons (replays only; published as truth).
    Force,
    /// Shaft position from the drive's encoder in motor revolutions, multi-turn: a swerve
    /// module's steer angle (a robot's steer motor, [`crate::robot`]); unused for a drive motor.
    Position,
}

impl Signal {
    /// Every signal, in [`Signal::index`] order.
    pub const ALL: [Signal; 6] = [
        Signal::DcCurrent,
        Signal::DcVoltage,
        Signal::Speed,
        Signal::MotorCurrent,
        Signal::Force,
        Signal::Position,
    ];

    /// The signals of a [`pushsense_shared::MotorChannel`] (all but [`Signal::Force`]).
    pub const CHANNEL: [Signal; 4] = [
        Signal::DcCurrent,
        Signal::DcVoltage,
        Signal::Speed,
        Signal::MotorCurrent,
    ];

    /// A motor's held signals: those of a channel and the encoder position (a steer motor's
    /// angle), all but [`Signal::Force`].
    pub const MOTOR: [Signal; 5] = [
        Signal::DcCurrent,
        Signal::DcVoltage,
        Signal::Speed,
        Signal::MotorCurrent,
        Signal::Position,
    ];

    /// Position in [`Signal::ALL`].
    pub const fn index(self) -> usize {
        match self {
            Signal::DcCurrent => 0,
            Signal::DcVoltage => 1,
            Signal::Speed => 2,
            Signal::MotorCurrent => 3,
            Signal::Force => 4,
            Signal::Position => 5,
        }
    }

    /// The name of the field it fills (`dc_current_a`, …, `external_force_n`; a steer motor's
    /// position becomes its `angle_rad`).
    pub const fn field(self) -> &'static str {
        match self {
            Signal::DcCurrent => "dc_current_a",
            Signal::DcVoltage => "dc_voltage_v",
            Signal::Speed => "speed_rpm",
            Signal::MotorCurrent => "motor_current_a",
            Signal::Force => "external_force_n",
            Signal::Position => "position_rev",
        }
    }
}

impl Signal {
    /// The command-line names, in [`Signal::ALL`] order (`--negate`, `--signals`).
    pub const NAMES: &'static [&'static str] = &[
        "dc-current",
        "dc-voltage",
        "speed",
        "motor-current",
        "force",
        "position",
    ];
}

impl core::str::FromStr for Signal {
    type Err = pushsense_shared::UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        pushsense_shared::by_name(s, Self::NAMES, &Self::ALL)
    }
}

impl fmt::Display for Signal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.field())
    }
}

/// A set of [`Signal`]s.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SignalSet(u8);

impl SignalSet {
    /// No signal.
    pub const EMPTY: SignalSet = SignalSet(0);

    /// The set of `signals`.
    pub fn of(signals: &[Signal]) -> Self {
        let mut set = Self::EMPTY;
        for &s in signals {
            set.insert(s);
        }
        set
    }

    /// Adds `signal`.
    pub fn insert(&mut self, signal: Signal) {
        self.0 |= 1 << signal.index();
    }

    /// Whether `signal` is in the set.
    pub const fn contains(self, signal: Signal) -> bool {
        self.0 & (1 << signal.index()) != 0
    }
}

/// What a frame or a log row says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Update {
    /// A new value of a signal, already converted to the signal's unit.
    Value(Signal, f32),
    /// The drive's fault state (`true`: it reports a fault).
    Fault(bool),
}

/// Most updates one frame or one log row carries.
pub const MAX_UPDATES: usize = Signal::ALL.len() + 1;

/// The updates of one frame or row (fixed capacity [`MAX_UPDATES`], no allocation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Updates {
    items: [Update; MAX_UPDATES],
    len: usize,
}

impl Default for Updates {
    fn default() -> Self {
        Self {
            items: [Update::Fault(false); MAX_UPDATES],
            len: 0,
        }
    }
}

impl Updates {
    /// Appends `update`; hands it back when full.
    pub fn push(&mut self, update: Update) -> Result<(), Update> {
        let slot = self.items.get_mut(self.len).ok_or(update)?;
        *slot = update;
        self.len += 1;
        Ok(())
    }

    /// The updates, in order.
    pub fn as_slice(&self) -> &[Update] {
        &self.items[..self.len]
    }

    /// The same updates with `negate` applied.
    pub fn negated(&self, negate: Negate) -> Self {
        let mut out = *self;
        for u in &mut out.items[..out.len] {
            *u = negate.apply(*u);
        }
        out
    }
}

impl<const N: usize> From<[Update; N]> for Updates {
    fn from(items: [Update; N]) -> Self {
        const { assert!(N <= MAX_UPDATES) };
        let mut u = Updates::default();
        for item in items {
            // Cannot fail: N ≤ MAX_UPDATES, checked at compile time.
            let _ = u.push(item);
        }
        u
    }
}

/// Sign flips applied to decoded or read values (a drive's sign convention differs from the
/// model's: positive current drawn from the DC link when motoring, positive speed forward).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Negate(pub SignalSet);

impl Negate {
    /// `update` with its value negated if its signal is in the set.
    pub fn apply(self, update: Update) -> Update {
        match update {
            Update::Value(s, v) if self.0.contains(s) => Update::Value(s, -v),
            other => other,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sets_hold_what_was_inserted() {
        let s = SignalSet::of(&[Signal::Speed, Signal::Force]);
        assert!(s.contains(Signal::Speed) && s.contains(Signal::Force));
        assert!(!s.contains(Signal::DcCurrent));
        assert!(!s.contains(Signal::DcVoltage) && !s.contains(Signal::MotorCurrent));
        assert!(Signal::ALL.iter().all(|&x| !SignalSet::EMPTY.contains(x)));
    }

    #[test]
    fn updates_are_bounded_and_hand_back_the_overflow() {
        let mut u = Updates::default();
        for k in 0..MAX_UPDATES {
            u.push(Update::Value(Signal::Speed, k as f32)).unwrap();
        }
        assert_eq!(
            u.push(Update::Fault(true)),
            Err(Update::Fault(true)),
            "full"
        );
        assert_eq!(u.as_slice().len(), MAX_UPDATES);
    }

    #[test]
    fn negation_flips_only_the_chosen_signals() {
        let n = Negate(SignalSet::of(&[Signal::Speed]));
        assert_eq!(
            n.apply(Update::Value(Signal::Speed, 3.0)),
            Update::Value(Signal::Speed, -3.0)
        );
        assert_eq!(
            n.apply(Update::Value(Signal::DcCurrent, 3.0)),
            Update::Value(Signal::DcCurrent, 3.0)
        );
        assert_eq!(n.apply(Update::Fault(true)), Update::Fault(true));
        let u = Updates::from([
            Update::Value(Signal::Speed, 1.0),
            Update::Value(Signal::DcCurrent, 2.0),
        ]);
        assert_eq!(
            u.negated(n).as_slice(),
            [
                Update::Value(Signal::Speed, -1.0),
                Update::Value(Signal::DcCurrent, 2.0)
            ]
        );
    }
}
