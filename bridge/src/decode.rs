//! Frame → signal decoding for ODrive CANSimple and VESC, shared by the live SocketCAN path
//! and the `candump` log path, and the frame counters.
//!
//! # ODrive CANSimple
//! Standard 11-bit ids, `id = node << 5 | cmd` (node 0–63), payloads little-endian
//! (ODrive docs, `docs/can-protocol.md`: "All multibyte values are little endian").
//!
//! | cmd | message | bytes | used as |
//! |---|---|---|---|
//! | `0x01` | Heartbeat | 0–3 `Axis_Error` u32, 4 state, … (8) | fault ⇔ `Axis_Error ≠ 0` |
//! | `0x09` | Get_Encoder_Estimates | 0–3 `Pos_Estimate` f32 \[rev\], 4–7 `Vel_Estimate` f32 \[rev/s\] (8) | speed = vel · 60 rpm; position = pos rev |
//! | `0x14` | Get_Iq | 0–3 `Iq_Setpoint` f32 \[A\], 4–7 `Iq_Measured` f32 \[A\] (8) | motor current = `Iq_Measured` |
//! | `0x17` | Get_Bus_Voltage_Current | 0–3 `Bus_Voltage` f32 \[V\], 4–7 `Bus_Current` f32 \[A\] (8; firmware ≤ 0.5.4 sends only the voltage, 4) | DC-link voltage, DC-link current |
//!
//! # VESC
//! Extended 29-bit ids, `id = packet << 8 | controller_id`, payloads big-endian scaled
//! integers (vedderb/bldc `comm/comm_can.c`: `comm_can_send_status1/4/5` pack them with
//! `buffer_append_int32/int16`, which write the most significant byte first, and
//! `decode_msg` reads them back with the matching `buffer_get_*` divisions):
//!
//! | packet | message | bytes (all 8) | used as |
//! |---|---|---|---|
//! | 9 | `CAN_PACKET_STATUS` | 0–3 ERPM i32, 4–5 current ×10 i16, 6–7 duty ×1000 i16 | speed = ERPM / pole pairs; motor current |
//! | 16 | `CAN_PACKET_STATUS_4` | 0–1 FET temp ×10, 2–3 motor temp ×10, 4–5 input current ×10, 6–7 PID pos ×50 (i16) | DC-link current = input current |
//! | 27 | `CAN_PACKET_STATUS_5` | 0–3 tachometer i32, 4–5 input voltage ×10 i16, 6–7 reserved | DC-link voltage; position = tachometer / (6 · pole pairs) rev |
//!
//! The tachometer counts motor steps, six per electrical revolution (`mc_interface.c`,
//! `mc_interface_get_tachometer_value`: "the number of motor revolutions will be this number
//! divided by (3 * MOTOR_POLE_NUMBER)", the pole number being twice the pole pairs).
//!
//! # Classification
//! A frame is, in this order: an [`Decoded::ErrorFrame`]; [`Decoded::Unsupported`] (CAN FD);
//! [`Decoded::UnknownId`] (another id format, another node, another protocol);
//! [`Decoded::Ignored`] (the configured node's remote requests and messages that carry no
//! model signal); [`Decoded::Malformed`] (a signal message of the wrong length, or with a
//! value that is not finite as sent or once in the model's unit: it updates nothing); or
//! [`Decoded::Signals`].

use core::fmt;

use crate::frame::{Frame, FrameKind};
use crate::signal::{Signal, Update, Updates};

/// ODrive CANSimple command ids used.
pub mod odrive {
    /// Heartbeat (axis error, state).
    pub const HEARTBEAT: u32 = 0x01;
    /// Encoder position and velocity estimates.
    pub const ENCODER_ESTIMATES: u32 = 0x09;
    /// Iq setpoint and measurement.
    pub const IQ: u32 = 0x14;
    /// Bus voltage and current.
    pub const BUS_VOLTAGE_CURRENT: u32 = 0x17;
    /// Largest node id (6 bits).
    pub const MAX_NODE: u32 = 0x3F;
}

/// VESC CAN packet ids used.
pub mod vesc {
    /// ERPM, motor current, duty.
    pub const STATUS: u32 = 9;
    /// Temperatures, input current, PID position.
    pub const STATUS_4: u32 = 16;
    /// Tachometer, input voltage.
    pub const STATUS_5: u32 = 27;
    /// Largest controller id (8 bits).
    pub const MAX_NODE: u32 = 0xFF;
}

/// Which drive protocol, and its node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Protocol {
    /// ODrive CANSimple, axis node id 0–63.
    ODrive {
        /// The axis's `can_node_id`.
        node: u32,
    },
    /// VESC CAN status messages, controller id 0–255.
    Vesc {
        /// The VESC's `controller_id`.
        node: u32,
        /// Motor pole pairs: mechanical rpm = ERPM / pole pairs.
        pole_pairs: f32,
    },
}

/// Why a [`Protocol`] is not usable.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ProtocolError {
    /// The node id does not fit the protocol's id field.
    Node {
        /// The given node.
        node: u32,
        /// The largest allowed.
        max: u32,
    },
    /// VESC pole pairs must be a whole number, at least 1.
    PolePairs(f32),
}

impl fmt::Display for ProtocolError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ProtocolError::Node { node, max } => {
                write!(f, "node id {node} does not fit the protocol (0..={max})")
            }
            ProtocolError::PolePairs(p) => {
                write!(
                    f,
                    "pole pairs must be a whole number of at least 1, not {p}"
                )
            }
        }
    }
}

impl core::error::Error for ProtocolError {}

impl Protocol {
    /// Checks the node id range and the pole pairs (a motor's magnets come in whole pairs).
    pub fn validate(self) -> Result<Self, ProtocolError> {
        let (node, max) = match self {
            Protocol::ODrive { node } => (node, odrive::MAX_NODE),
            Protocol::Vesc { node, pole_pairs } => {
                if !(pole_pairs >= 1.0 && pole_pairs.is_finite() && pole_pairs.fract() == 0.0) {
                    return Err(ProtocolError::PolePairs(pole_pairs));
                }
                (node, vesc::MAX_NODE)
            }
        };
        if node > max {
            return Err(ProtocolError::Node { node, max });
        }
        Ok(self)
    }
}

/// Why a signal message was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MalformedReason {
    /// The payload length is not the message's.
    Length {
        /// What the message has.
        expected: u8,
        /// What arrived.
        found: u8,
    },
    /// A float field is NaN or infinite, as sent or in the model's unit (a finite speed so
    /// large that it overflows when scaled to rpm).
    NotFinite,
}

impl fmt::Display for MalformedReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MalformedReason::Length { expected, found } => {
                write!(f, "{found} data bytes, the message has {expected}")
            }
            MalformedReason::NotFinite => {
                f.write_str("a value is NaN or infinite (as sent, or in the model's unit)")
            }
        }
    }
}

/// What one frame means for the configured drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decoded {
    /// Signal (and fault) updates, converted to the model's units.
    Signals(Updates),
    /// The configured node's frame that carries no model signal (another command, a request).
    Ignored,
    /// Not the configured node's: another node, another id format or protocol.
    UnknownId,
    /// A signal message that cannot be decoded; nothing is updated.
    Malformed(MalformedReason),
    /// A CAN controller error frame.
    ErrorFrame,
    /// A CAN FD frame (neither protocol uses FD).
    Unsupported,
}

fn f32_le(b: &[u8], at: usize) -> f32 {
    f32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn i32_be(b: &[u8], at: usize) -> i32 {
    i32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn i16_be(b: &[u8], at: usize) -> i16 {
    i16::from_be_bytes([b[at], b[at + 1]])
}

fn need(frame: &Frame, len: u8) -> Result<&[u8], MalformedReason> {
    if frame.len != len {
        return Err(MalformedReason::Length {
            expected: len,
            found: frame.len,
        });
    }
    Ok(frame.payload())
}

fn finite(values: &[f32]) -> Result<(), MalformedReason> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(MalformedReason::NotFinite)
    }
}

impl Protocol {
    /// Decodes `frame` (see the module docs for the layouts and the classification).
    pub fn decode(&self, frame: &Frame) -> Decoded {
        match frame.kind {
            FrameKind::Error => return Decoded::ErrorFrame,
            FrameKind::Fd => return Decoded::Unsupported,
            FrameKind::Data | FrameKind::Remote => {}
        }
        let result = match *self {
            Protocol::ODrive { node } => {
                if frame.extended || frame.id >> 5 != node {
                    return Decoded::UnknownId;
                }
                if frame.kind == FrameKind::Remote {
                    return Decoded::Ignored;
                }
                decode_odrive(frame)
            }
            Protocol::Vesc { node, pole_pairs } => {
                if !frame.extended || frame.id & 0xFF != node {
                    return Decoded::UnknownId;
                }
                if frame.kind == FrameKind::Remote {
                    return Decoded::Ignored;
                }
                decode_vesc(frame, pole_pairs)
            }
        };
        match result {
            Ok(Some(updates)) => Decoded::Signals(updates),
            Ok(None) => Decoded::Ignored,
            Err(reason) => Decoded::Malformed(reason),
        }
    }
}

fn decode_odrive(frame: &Frame) -> Result<Option<Updates>, MalformedReason> {
    Ok(Some(match frame.id & 0x1F {
        odrive::HEARTBEAT => {
            let b = need(frame, 8)?;
            let axis_error = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            Updates::from([Update::Fault(axis_error != 0)])
        }
        odrive::ENCODER_ESTIMATES => {
            let b = need(frame, 8)?;
            let (pos_rev, rpm) = (f32_le(b, 0), f32_le(b, 4) * 60.0);
            finite(&[pos_rev, rpm])?;
            Updates::from([
                Update::Value(Signal::Speed, rpm),
                Update::Value(Signal::Position, pos_rev),
            ])
        }
        odrive::IQ => {
            let b = need(frame, 8)?;
            let measured = f32_le(b, 4);
            finite(&[f32_le(b, 0), measured])?;
            Updates::from([Update::Value(Signal::MotorCurrent, measured)])
        }
        odrive::BUS_VOLTAGE_CURRENT if frame.len == 4 => {
            let v = f32_le(frame.payload(), 0);
            finite(&[v])?;
            Updates::from([Update::Value(Signal::DcVoltage, v)])
        }
        odrive::BUS_VOLTAGE_CURRENT => {
            let b = need(frame, 8)?;
            let (v, i) = (f32_le(b, 0), f32_le(b, 4));
            finite(&[v, i])?;
            Updates::from([
                Update::Value(Signal::DcVoltage, v),
                Update::Value(Signal::DcCurrent, i),
            ])
        }
        _ => return Ok(None),
    }))
}

fn decode_vesc(frame: &Frame, pole_pairs: f32) -> Result<Option<Updates>, MalformedReason> {
    Ok(Some(match frame.id >> 8 {
        vesc::STATUS => {
            let b = need(frame, 8)?;
            let rpm = i32_be(b, 0) as f32 / pole_pairs;
            let current = f32::from(i16_be(b, 4)) / 10.0;
            finite(&[rpm])?;
            Updates::from([
                Update::Value(Signal::Speed, rpm),
                Update::Value(Signal::MotorCurrent, current),
            ])
        }
        vesc::STATUS_4 => {
            let b = need(frame, 8)?;
            let current_in = f32::from(i16_be(b, 4)) / 10.0;
            Updates::from([Update::Value(Signal::DcCurrent, current_in)])
        }
        vesc::STATUS_5 => {
            let b = need(frame, 8)?;
            let revolutions = (f64::from(i32_be(b, 0)) / (6.0 * f64::from(pole_pairs))) as f32;
            let v_in = f32::from(i16_be(b, 4)) / 10.0;
            finite(&[revolutions])?;
            Updates::from([
                Update::Value(Signal::DcVoltage, v_in),
                Update::Value(Signal::Position, revolutions),
            ])
        }
        _ => return Ok(None),
    }))
}

/// How many frames of each class were seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct FrameCounters {
    /// Every frame.
    pub frames: u64,
    /// Frames that updated signals.
    pub decoded: u64,
    /// The node's frames without a model signal.
    pub ignored: u64,
    /// Frames of other ids.
    pub unknown_id: u64,
    /// Signal messages refused (wrong length, non-finite value).
    pub malformed: u64,
    /// CAN error frames.
    pub error_frames: u64,
    /// CAN FD frames.
    pub unsupported: u64,
}

impl FrameCounters {
    /// Counts `frame` as `decoded`; logs a warning for the 1st, 2nd, 4th, 8th, … unknown id,
    /// malformed, error and FD frame (rate-limited, with the running count).
    pub fn count(&mut self, frame: &Frame, decoded: &Decoded) {
        self.frames += 1;
        let (counter, what) = match decoded {
            Decoded::Signals(_) => (&mut self.decoded, None),
            Decoded::Ignored => (&mut self.ignored, None),
            Decoded::UnknownId => (&mut self.unknown_id, Some("unknown CAN id")),
            Decoded::Malformed(_) => (&mut self.malformed, Some("malformed frame")),
            Decoded::ErrorFrame => (&mut self.error_frames, Some("CAN error frame")),
            Decoded::Unsupported => (&mut self.unsupported, Some("CAN FD frame ignored")),
        };
        *counter += 1;
        let n = *counter;
        if let Some(what) = what
            && n.is_power_of_two()
        {
            let width = if frame.extended { 8 } else { 3 };
            match decoded {
                Decoded::Malformed(reason) => tracing::warn!(
                    id = format_args!("{:0width$X}", frame.id),
                    count = n,
                    "{what}: {reason}"
                ),
                _ => tracing::warn!(
                    id = format_args!("{:0width$X}", frame.id),
                    count = n,
                    "{what}"
                ),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    //! Expected values are built by hand from the protocol tables in the module docs.
    use super::*;

    const ODRIVE: Protocol = Protocol::ODrive { node: 3 };
    const VESC: Protocol = Protocol::Vesc {
        node: 0x1A,
        pole_pairs: 7.0,
    };

    fn odrive_frame(cmd: u32, a: f32, b: f32) -> Frame {
        let mut d = [0u8; 8];
        d[..4].copy_from_slice(&a.to_le_bytes());
        d[4..].copy_from_slice(&b.to_le_bytes());
        Frame::data(3 << 5 | cmd, false, &d).unwrap()
    }

    fn signals(d: Decoded) -> Vec<Update> {
        match d {
            Decoded::Signals(u) => u.as_slice().to_vec(),
            other => panic!("expected signals, got {other:?}"),
        }
    }

    #[test]
    fn odrive_bus_voltage_and_current() {
        // 24.5 V = 0x41C40000 and 3.25 A = 0x40500000, little-endian on the wire; id 3<<5|0x17.
        let f = Frame::data(0x077, false, &[0, 0, 0xC4, 0x41, 0, 0, 0x50, 0x40]).unwrap();
        assert_eq!(
            signals(ODRIVE.decode(&f)),
            [
                Update::Value(Signal::DcVoltage, 24.5),
                Update::Value(Signal::DcCurrent, 3.25)
            ]
        );
        // Old firmware: the voltage alone.
        let f = Frame::data(0x077, false, &[0, 0, 0xC4, 0x41]).unwrap();
        assert_eq!(
            signals(ODRIVE.decode(&f)),
            [Update::Value(Signal::DcVoltage, 24.5)]
        );
    }

    #[test]
    fn odrive_encoder_iq_and_heartbeat() {
        // 2.5 rev/s = 150 rpm, at 12 rev.
        assert_eq!(
            signals(ODRIVE.decode(&odrive_frame(0x09, 12.0, 2.5))),
            [
                Update::Value(Signal::Speed, 150.0),
                Update::Value(Signal::Position, 12.0)
            ]
        );
        assert_eq!(
            signals(ODRIVE.decode(&odrive_frame(0x14, 4.0, -1.5))),
            [Update::Value(Signal::MotorCurrent, -1.5)]
        );
        let ok = Frame::data(0x061, false, &[0, 0, 0, 0, 8, 0, 0, 0]).unwrap();
        assert_eq!(signals(ODRIVE.decode(&ok)), [Update::Fault(false)]);
        let fault = Frame::data(0x061, false, &[0x40, 0, 0, 0, 8, 0, 0, 0]).unwrap();
        assert_eq!(signals(ODRIVE.decode(&fault)), [Update::Fault(true)]);
    }

    #[test]
    fn odrive_classification() {
        // Another node (4 << 5 | 0x17), an extended id, a command we do not use, a request.
        let other = Frame::data(0x097, false, &[0; 8]).unwrap();
        assert_eq!(ODRIVE.decode(&other), Decoded::UnknownId);
        let ext = Frame::data(0x077, true, &[0; 8]).unwrap();
        assert_eq!(ODRIVE.decode(&ext), Decoded::UnknownId);
        let set_vel = Frame::data(3 << 5 | 0x0D, false, &[0; 8]).unwrap();
        assert_eq!(ODRIVE.decode(&set_vel), Decoded::Ignored);
        let mut rtr = Frame::data(0x074, false, &[]).unwrap();
        rtr.kind = FrameKind::Remote;
        assert_eq!(ODRIVE.decode(&rtr), Decoded::Ignored);
        let short = Frame::data(0x074, false, &[0; 6]).unwrap();
        assert_eq!(
            ODRIVE.decode(&short),
            Decoded::Malformed(MalformedReason::Length {
                expected: 8,
                found: 6
            })
        );
        assert_eq!(
            ODRIVE.decode(&odrive_frame(0x17, f32::NAN, 1.0)),
            Decoded::Malformed(MalformedReason::NotFinite)
        );
        let mut err = Frame::data(0x4, true, &[0; 8]).unwrap();
        err.kind = FrameKind::Error;
        assert_eq!(ODRIVE.decode(&err), Decoded::ErrorFrame);
        let mut fd = other;
        fd.kind = FrameKind::Fd;
        assert_eq!(ODRIVE.decode(&fd), Decoded::Unsupported);
    }

    #[test]
    fn vesc_status_messages() {
        // STATUS (9) of controller 0x1A: ERPM 7000 = 0x00001B58, current 12.3 A → 123 = 0x007B,
        // duty 0.5 → 500 = 0x01F4; big-endian.
        let f = Frame::data(
            0x091A,
            true,
            &[0x00, 0x00, 0x1B, 0x58, 0x00, 0x7B, 0x01, 0xF4],
        )
        .unwrap();
        let u = signals(VESC.decode(&f));
        assert_eq!(
            u[0],
            Update::Value(Signal::Speed, 1000.0),
            "7000 / 7 pole pairs"
        );
        assert_eq!(u[1], Update::Value(Signal::MotorCurrent, 12.3));
        // Negative ERPM −700 = 0xFFFFFD44, current −2.0 A → −20 = 0xFFEC.
        let f = Frame::data(0x091A, true, &[0xFF, 0xFF, 0xFD, 0x44, 0xFF, 0xEC, 0, 0]).unwrap();
        let u = signals(VESC.decode(&f));
        assert_eq!(u[0], Update::Value(Signal::Speed, -100.0));
        assert_eq!(u[1], Update::Value(Signal::MotorCurrent, -2.0));
        // STATUS_4 (16 = 0x10): FET 35.2 °C, motor 40.0 °C, input current 5.5 A → 55 = 0x0037.
        let f = Frame::data(
            0x101A,
            true,
            &[0x01, 0x60, 0x01, 0x90, 0x00, 0x37, 0x00, 0x00],
        )
        .unwrap();
        assert_eq!(
            signals(VESC.decode(&f)),
            [Update::Value(Signal::DcCurrent, 5.5)]
        );
        // STATUS_5 (27 = 0x1B): tachometer 1260 = 0x04EC (30 revolutions of 6 steps per
        // electrical revolution × 7 pole pairs), input voltage 24.2 V → 242 = 0x00F2.
        let f = Frame::data(
            0x1B1A,
            true,
            &[0x00, 0x00, 0x04, 0xEC, 0x00, 0xF2, 0x00, 0x00],
        )
        .unwrap();
        assert_eq!(
            signals(VESC.decode(&f)),
            [
                Update::Value(Signal::DcVoltage, 24.2),
                Update::Value(Signal::Position, 30.0)
            ]
        );
        // Backwards: −42 steps = 0xFFFFFFD6 is −1 revolution.
        let f = Frame::data(0x1B1A, true, &[0xFF, 0xFF, 0xFF, 0xD6, 0x00, 0xF2, 0, 0]).unwrap();
        assert_eq!(
            signals(VESC.decode(&f))[1],
            Update::Value(Signal::Position, -1.0)
        );
    }

    #[test]
    fn a_finite_value_that_overflows_in_the_models_unit_is_malformed() {
        // −6.3e37 rev/s is a finite f32, −3.8e39 rpm is not (found by the can_frame fuzzer:
        // regressions/can_frame-156b7334.bin).
        assert_eq!(
            ODRIVE.decode(&odrive_frame(0x09, 1.0, -6.3e37)),
            Decoded::Malformed(MalformedReason::NotFinite)
        );
        let tiny = Protocol::Vesc {
            node: 0x1A,
            pole_pairs: 1e-40,
        };
        let status = Frame::data(0x091A, true, &[0x7F, 0xFF, 0xFF, 0xFF, 0, 0, 0, 0]).unwrap();
        assert_eq!(
            tiny.decode(&status),
            Decoded::Malformed(MalformedReason::NotFinite),
            "ERPM over 1e-40 pole pairs"
        );
    }

    #[test]
    fn vesc_classification() {
        let other = Frame::data(0x091B, true, &[0; 8]).unwrap();
        assert_eq!(VESC.decode(&other), Decoded::UnknownId, "controller 0x1B");
        let std_id = Frame::data(0x01A, false, &[0; 8]).unwrap();
        assert_eq!(VESC.decode(&std_id), Decoded::UnknownId);
        let status_2 = Frame::data(0x0E1A, true, &[0; 8]).unwrap();
        assert_eq!(VESC.decode(&status_2), Decoded::Ignored);
        let short = Frame::data(0x1B1A, true, &[0; 4]).unwrap();
        assert!(matches!(VESC.decode(&short), Decoded::Malformed(_)));
    }

    #[test]
    fn protocols_validate_nodes_and_pole_pairs() {
        assert!(Protocol::ODrive { node: 63 }.validate().is_ok());
        assert_eq!(
            Protocol::ODrive { node: 64 }.validate(),
            Err(ProtocolError::Node { node: 64, max: 63 })
        );
        for bad in [0.0, 0.5, 7.5, 1e-40, f32::INFINITY, f32::NAN] {
            assert!(
                matches!(
                    Protocol::Vesc {
                        node: 1,
                        pole_pairs: bad
                    }
                    .validate(),
                    Err(ProtocolError::PolePairs(_))
                ),
                "{bad}"
            );
        }
        assert!(
            Protocol::Vesc {
                node: 1,
                pole_pairs: 15.0
            }
            .validate()
            .is_ok()
        );
    }

    #[test]
    fn counters_count_each_class() {
        let mut c = FrameCounters::default();
        let f = Frame::data(0x077, false, &[0; 8]).unwrap();
        for d in [
            Decoded::Signals(Updates::default()),
            Decoded::Ignored,
            Decoded::UnknownId,
            Decoded::UnknownId,
            Decoded::Malformed(MalformedReason::NotFinite),
            Decoded::ErrorFrame,
            Decoded::Unsupported,
        ] {
            c.count(&f, &d);
        }
        assert_eq!(
            c,
            FrameCounters {
                frames: 7,
                decoded: 1,
                ignored: 1,
                unknown_id: 2,
                malformed: 1,
                error_frames: 1,
                unsupported: 1
            }
        );
    }
}
