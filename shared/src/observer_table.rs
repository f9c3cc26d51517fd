//! The disturbance-observer parameter table: the drive's mechanical constants, the identified
//! friction model and the observer's filter, checksummed like the weight table.
//!
//! # File layout (format version 1)
//!
//! The [`crate::table_frame`] framing with magic [`MAGIC`] (`b"PSDOBT\r\n"`): a 14-byte header
//! (magic, version, body length), the body — the postcard encoding of [`ObserverBody`] — and a
//! CRC-32 over both.
//!
//! [`decode`] checks the framing and then every field against its bounds
//! ([`ObserverBody::validate`]); an error names the field. [`encode`] validates too, so no
//! table that the reader would refuse is ever written.

use core::fmt;
use core::ops::{Mul, Neg};

use serde::{Deserialize, Serialize};

pub use crate::table_frame::{CHECKSUM_LEN, HEADER_LEN};
use crate::table_frame::{Frame, FrameError};

/// First eight bytes of every observer table.
pub const MAGIC: [u8; 8] = *b"PSDOBT\r\n";
/// The table format version this crate reads and writes.
pub const FORMAT_VERSION: u16 = 1;

const FRAME: Frame = Frame {
    magic: MAGIC,
    version: FORMAT_VERSION,
};

/// How the sign of the torque current is obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum CurrentSign {
    /// `motor_current_a` is signed (FOC Iq, VESC motor current): positive drives the motor in
    /// the positive speed direction.
    Signed,
    /// `motor_current_a` is a magnitude (drive-sim, six-step drives reporting the conducting
    /// pair's current); the sign is that of the DC-link current `dc_current_a` (negative when
    /// the motor brakes and returns energy to the link; 0 A counts as positive).
    FromDcCurrent,
}

impl CurrentSign {
    /// The signed torque current of a sample from its `motor_current_a` and `dc_current_a`
    /// (the rule the observer and the identification share). With
    /// [`CurrentSign::FromDcCurrent`], a DC-link current that is NaN or ±∞ gives NaN: the sign
    /// is unknown, so the sample is invalid. A NaN motor current stays NaN.
    pub fn apply(self, motor_current_a: f32, dc_current_a: f32) -> f32 {
        match self {
            CurrentSign::Signed => motor_current_a,
            CurrentSign::FromDcCurrent if !dc_current_a.is_finite() => f32::NAN,
            CurrentSign::FromDcCurrent if dc_current_a < 0.0 => -motor_current_a,
            CurrentSign::FromDcCurrent => motor_current_a,
        }
    }
}

/// The drive's mechanics as the observer sees them (all at the motor shaft).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Mechanics {
    /// Torque constant: shaft torque per ampere of `motor_current_a`, N·m/A (> 0).
    pub torque_constant_nm_per_a: f32,
    /// Where the current's sign comes from.
    pub current_sign: CurrentSign,
    /// Total inertia at the motor shaft (rotor + reflected robot mass), kg·m² (≥ 0).
    pub inertia_kg_m2: f32,
    /// Wheel radius, m (> 0).
    pub wheel_radius_m: f32,
    /// Gear ratio, motor turns per wheel turn (> 0).
    pub gear_ratio: f32,
}

/// Friction torque at shaft speed ω (rad/s):
/// `coulomb · sign(ω) + linear · ω + quadratic · ω · |ω|`, N·m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Friction {
    /// Coulomb (constant) friction, N·m (≥ 0).
    pub coulomb_nm: f32,
    /// Viscous friction, N·m per rad/s (≥ 0).
    pub linear_nm_per_rad_s: f32,
    /// Quadratic (drag) friction, N·m per (rad/s)² (≥ 0).
    pub quadratic_nm_per_rad_s2: f32,
}

impl Friction {
    /// No friction (the "friction ignored" observer).
    pub const NONE: Friction = Friction {
        coulomb_nm: 0.0,
        linear_nm_per_rad_s: 0.0,
        quadratic_nm_per_rad_s2: 0.0,
    };

    /// The regressors of the three coefficients at shaft speed `w` rad/s, in field order:
    /// `[sign(ω), ω, ω·|ω|]`, with `sign(0) = 0` and NaN for a NaN speed. Generic so that the
    /// observer (f32) and the identification (f64) share one rule.
    pub fn regressors<T>(w: T) -> [T; 3]
    where
        T: Copy + PartialOrd + From<f32> + Neg<Output = T> + Mul<Output = T>,
    {
        let zero = T::from(0.0);
        let sign = if w > zero {
            T::from(1.0)
        } else if w < zero {
            T::from(-1.0)
        } else if w == zero {
            zero
        } else {
            w
        };
        let abs = if w < zero { -w } else { w };
        [sign, w, w * abs]
    }

    /// Friction torque at shaft speed `w` rad/s, N·m: the coefficients times
    /// [`Friction::regressors`].
    pub fn torque_nm(&self, w: f32) -> f32 {
        let [sign, linear, quadratic] = Self::regressors(w);
        self.coulomb_nm * sign
            + self.linear_nm_per_rad_s * linear
            + self.quadratic_nm_per_rad_s2 * quadratic
    }
}

/// The observer's filter and input bounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Filter {
    /// Time constant of the first-order low-pass on the disturbance, s (> 0).
    pub time_constant_s: f32,
    /// Nominal sample period, s (> 0): the time one sequence number stands for.
    pub sample_period_s: f32,
    /// A gap of more than this many sample periods restarts the observer (≥ 1).
    pub max_gap_samples: u32,
    /// |speed| above this is invalid input, rpm (> 0).
    pub max_speed_rpm: f32,
    /// |motor current| above this is invalid input, A (> 0); with
    /// [`CurrentSign::FromDcCurrent`], so is |DC-link current| above it.
    pub max_current_a: f32,
}

/// How the friction was identified (least squares over push-free runs), for provenance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Identification<'a> {
    /// What the identification ran on (e.g. the scenario and seed).
    pub source: &'a str,
    /// The program that identified it (name and version).
    pub tool: &'a str,
    /// Rows of the least-squares problem (samples used).
    pub samples: u32,
    /// RMS of the torque residual `K_t·i − J·ω̇ − friction(ω)`, N·m.
    pub residual_rms_nm: f32,
    /// 2-norm condition number of the column-scaled regressor matrix.
    pub condition_number: f32,
}

/// Everything after the header (postcard-encoded).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObserverBody<'a> {
    /// Shaft mechanics.
    pub mechanics: Mechanics,
    /// Friction model.
    pub friction: Friction,
    /// Filter and input bounds.
    pub filter: Filter,
    /// Provenance of the friction coefficients.
    #[serde(borrow)]
    pub identification: Identification<'a>,
}

/// A decoded table, borrowed from the file bytes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObserverTable<'a> {
    /// The body (validated).
    pub body: ObserverBody<'a>,
    /// The CRC-32 stored in (and verified against) the file; it identifies the table.
    pub checksum: u32,
}

/// Why an observer table was refused.
#[derive(Debug, Clone, PartialEq)]
pub enum ObserverTableError {
    /// The header, length or checksum is wrong (truncated, magic, version, trailing bytes,
    /// checksum).
    Frame(FrameError),
    /// The body is not a valid postcard [`ObserverBody`] of the declared length.
    Malformed {
        /// postcard's reason, or "trailing body bytes".
        reason: &'static str,
    },
    /// A field is out of its bounds.
    Field {
        /// The field's path (`friction.linear_nm_per_rad_s`).
        field: &'static str,
        /// Its value.
        value: f32,
        /// The bound it breaks.
        requirement: &'static str,
    },
    /// The output buffer is too small to encode the table.
    BufferTooSmall {
        /// Size of the buffer given.
        capacity: usize,
    },
}

impl fmt::Display for ObserverTableError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Frame(e @ FrameError::BadMagic { .. }) => {
                write!(f, "not an observer table: {e}")
            }
            Self::Frame(e) => write!(f, "observer table {e}"),
            Self::Malformed { reason } => write!(f, "observer table body is malformed: {reason}"),
            Self::Field {
                field,
                value,
                requirement,
            } => write!(
                f,
                "observer table field {field} = {value}: must be {requirement}"
            ),
            Self::BufferTooSmall { capacity } => write!(
                f,
                "a {capacity}-byte buffer is too small for the observer table"
            ),
        }
    }
}

impl core::error::Error for ObserverTableError {}

impl From<FrameError> for ObserverTableError {
    fn from(e: FrameError) -> Self {
        Self::Frame(e)
    }
}

fn check(
    field: &'static str,
    value: f32,
    ok: bool,
    requirement: &'static str,
) -> Result<(), ObserverTableError> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(ObserverTableError::Field {
            field,
            value,
            requirement,
        })
    }
}

impl ObserverBody<'_> {
    /// Checks every field against its bound (see the field docs); the error names the first
    /// field out of bounds.
    pub fn validate(&self) -> Result<(), ObserverTableError> {
        let m = &self.mechanics;
        let positive = "finite and > 0";
        let non_negative = "finite and >= 0";
        check(
            "mechanics.torque_constant_nm_per_a",
            m.torque_constant_nm_per_a,
            m.torque_constant_nm_per_a > 0.0,
            positive,
        )?;
        check(
            "mechanics.inertia_kg_m2",
            m.inertia_kg_m2,
            m.inertia_kg_m2 >= 0.0,
            non_negative,
        )?;
        check(
            "mechanics.wheel_radius_m",
            m.wheel_radius_m,
            m.wheel_radius_m > 0.0,
            positive,
        )?;
        check(
            "mechanics.gear_ratio",
            m.gear_ratio,
            m.gear_ratio > 0.0,
            positive,
        )?;
        let fr = &self.friction;
        check(
            "friction.coulomb_nm",
            fr.coulomb_nm,
            fr.coulomb_nm >= 0.0,
            non_negative,
        )?;
        check(
            "friction.linear_nm_per_rad_s",
            fr.linear_nm_per_rad_s,
            fr.linear_nm_per_rad_s >= 0.0,
            non_negative,
        )?;
        check(
            "friction.quadratic_nm_per_rad_s2",
            fr.quadratic_nm_per_rad_s2,
            fr.quadratic_nm_per_rad_s2 >= 0.0,
            non_negative,
        )?;
        let fl = &self.filter;
        check(
            "filter.time_constant_s",
            fl.time_constant_s,
            fl.time_constant_s > 0.0,
            positive,
        )?;
        check(
            "filter.sample_period_s",
            fl.sample_period_s,
            fl.sample_period_s > 0.0,
            positive,
        )?;
        check(
            "filter.max_gap_samples",
            fl.max_gap_samples as f32,
            fl.max_gap_samples >= 1,
            ">= 1",
        )?;
        check(
            "filter.max_speed_rpm",
            fl.max_speed_rpm,
            fl.max_speed_rpm > 0.0,
            positive,
        )?;
        check(
            "filter.max_current_a",
            fl.max_current_a,
            fl.max_current_a > 0.0,
            positive,
        )?;
        let id = &self.identification;
        check(
            "identification.residual_rms_nm",
            id.residual_rms_nm,
            id.residual_rms_nm >= 0.0,
            non_negative,
        )?;
        check(
            "identification.condition_number",
            id.condition_number,
            id.condition_number >= 1.0,
            "finite and >= 1",
        )
    }
}

/// Decodes and validates a table, borrowing its strings from `bytes`. Checks the framing first
/// ([`Frame::decode`]: header, total length, checksum), then the body, then the field bounds.
pub fn decode(bytes: &[u8]) -> Result<ObserverTable<'_>, ObserverTableError> {
    let framed = FRAME.decode(bytes)?;
    let (body, rest) =
        postcard::take_from_bytes::<ObserverBody<'_>>(framed.body).map_err(|_| {
            ObserverTableError::Malformed {
                reason: "not a postcard ObserverBody",
            }
        })?;
    if !rest.is_empty() {
        return Err(ObserverTableError::Malformed {
            reason: "trailing body bytes",
        });
    }
    body.validate()?;
    Ok(ObserverTable {
        body,
        checksum: framed.checksum,
    })
}

/// Validates `body` and writes the table at the start of `out`; returns its length. 512 bytes
/// suffice when the two identification strings together are under 400 bytes.
pub fn encode(body: &ObserverBody<'_>, out: &mut [u8]) -> Result<usize, ObserverTableError> {
    body.validate()?;
    let capacity = out.len();
    FRAME
        .encode(out, |space| {
            postcard::to_slice(body, space).ok().map(|b| b.len())
        })
        .ok_or(ObserverTableError::BufferTooSmall { capacity })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::table_frame::crc32;

    fn body() -> ObserverBody<'static> {
        ObserverBody {
            mechanics: Mechanics {
                torque_constant_nm_per_a: 0.134,
                current_sign: CurrentSign::FromDcCurrent,
                inertia_kg_m2: 5e-4,
                wheel_radius_m: 0.05,
                gear_ratio: 1.0,
            },
            friction: Friction {
                coulomb_nm: 0.0,
                linear_nm_per_rad_s: 1e-3,
                quadratic_nm_per_rad_s2: 2e-5,
            },
            filter: Filter {
                time_constant_s: 0.005,
                sample_period_s: 0.001,
                max_gap_samples: 50,
                max_speed_rpm: 6000.0,
                max_current_a: 200.0,
            },
            identification: Identification {
                source: "test",
                tool: "unit test",
                samples: 10,
                residual_rms_nm: 0.1,
                condition_number: 3.0,
            },
        }
    }

    fn encoded(b: &ObserverBody<'_>) -> std::vec::Vec<u8> {
        let mut out = std::vec![0u8; 512];
        let n = encode(b, &mut out).unwrap();
        out.truncate(n);
        out
    }

    #[test]
    fn the_current_sign_rule() {
        let s = CurrentSign::FromDcCurrent;
        assert_eq!(s.apply(3.0, 1.0), 3.0);
        assert_eq!(s.apply(3.0, 0.0), 3.0);
        assert_eq!(s.apply(3.0, -0.5), -3.0);
        assert!(s.apply(3.0, f32::NAN).is_nan());
        assert!(s.apply(3.0, f32::NEG_INFINITY).is_nan());
        assert!(s.apply(f32::NAN, 1.0).is_nan());
        assert_eq!(CurrentSign::Signed.apply(-3.0, f32::NAN), -3.0);
    }

    #[test]
    fn friction_regressors_count_standstill_as_zero() {
        assert_eq!(Friction::regressors(0.0f32), [0.0, 0.0, 0.0]);
        assert_eq!(Friction::regressors(-2.0f64), [-1.0, -2.0, -4.0]);
        assert_eq!(Friction::regressors(3.0f32), [1.0, 3.0, 9.0]);
        assert!(Friction::regressors(f64::NAN).iter().all(|r| r.is_nan()));
        let f = Friction {
            coulomb_nm: 0.5,
            linear_nm_per_rad_s: 0.1,
            quadratic_nm_per_rad_s2: 0.01,
        };
        assert_eq!(f.torque_nm(0.0), 0.0);
        assert!((f.torque_nm(10.0) - 2.5).abs() < 1e-6);
        assert!((f.torque_nm(-10.0) + 2.5).abs() < 1e-6);
    }

    #[test]
    fn round_trips() {
        let bytes = encoded(&body());
        let t = decode(&bytes).unwrap();
        assert_eq!(t.body, body());
        assert_eq!(t.checksum, crc32(&bytes[..bytes.len() - 4]));
    }

    #[test]
    fn refuses_corruption_with_a_named_reason() {
        let bytes = encoded(&body());
        let mut flipped = bytes.clone();
        flipped[20] ^= 1;
        assert!(matches!(
            decode(&flipped),
            Err(ObserverTableError::Frame(
                FrameError::ChecksumMismatch { .. }
            ))
        ));
        assert!(matches!(
            decode(&bytes[..bytes.len() - 1]),
            Err(ObserverTableError::Frame(FrameError::Truncated { .. }))
        ));
        let mut magic = bytes.clone();
        magic[0] = b'X';
        assert!(matches!(
            decode(&magic),
            Err(ObserverTableError::Frame(FrameError::BadMagic { .. }))
        ));
        let mut version = bytes.clone();
        version[8] = 9;
        assert_eq!(
            decode(&version),
            Err(ObserverTableError::Frame(FrameError::UnsupportedVersion {
                found: 9,
                supported: FORMAT_VERSION
            }))
        );
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(matches!(
            decode(&longer),
            Err(ObserverTableError::Frame(FrameError::TrailingBytes { .. }))
        ));
    }

    #[test]
    fn the_committed_table_re_encodes_byte_for_byte() {
        let bytes = include_bytes!("../../models/dob/default.psdob");
        let table = decode(bytes).unwrap();
        let mut out = std::vec![0u8; bytes.len()];
        assert_eq!(encode(&table.body, &mut out), Ok(bytes.len()));
        assert_eq!(out, bytes);
    }

    #[test]
    fn framing_errors_name_the_observer_table() {
        let mut bytes = encoded(&body());
        bytes[8] = 0;
        assert_eq!(
            decode(&bytes).unwrap_err().to_string(),
            "observer table format version 0 is older than the supported version 1"
        );
        bytes[..6].copy_from_slice(b"PSWTBL");
        assert_eq!(
            decode(&bytes).unwrap_err().to_string(),
            "not an observer table: magic is b\"PSWTBL\\r\\n\", expected b\"PSDOBT\\r\\n\""
        );
    }

    #[test]
    fn out_of_bounds_fields_are_named() {
        let mut b = body();
        b.friction.linear_nm_per_rad_s = -1.0;
        let e = encode(&b, &mut [0u8; 512]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "observer table field friction.linear_nm_per_rad_s = -1: must be finite and >= 0"
        );
        let mut b = body();
        b.filter.time_constant_s = f32::NAN;
        assert!(matches!(
            b.validate(),
            Err(ObserverTableError::Field {
                field: "filter.time_constant_s",
                ..
            })
        ));
        // A table written with a bad field by hand (valid checksum) is refused by decode.
        let mut good = encoded(&body());
        let mut bad_body = body();
        bad_body.mechanics.wheel_radius_m = 0.0;
        let mut raw = [0u8; 512];
        let n = postcard::to_slice(&bad_body, &mut raw).unwrap().len();
        good.truncate(HEADER_LEN);
        good[10..14].copy_from_slice(&(n as u32).to_le_bytes());
        good.extend_from_slice(&raw[..n]);
        let crc = crc32(&good);
        good.extend_from_slice(&crc.to_le_bytes());
        assert!(matches!(
            decode(&good),
            Err(ObserverTableError::Field {
                field: "mechanics.wheel_radius_m",
                ..
            })
        ));
    }
}
