//! The disturbance-observer parameter table: the drive's mechanical constants, the identified
//! friction model and the observer's filter, checksummed like the weight table.
//!
//! # File layout (format version 1)
//!
//! ```text
//! offset  size  field
//! 0       8     MAGIC  b"PSDOBT\r\n"
//! 8       2     format version, u16 little-endian
//! 10      4     body length n, u32 little-endian
//! 14      n     body: postcard encoding of [`ObserverBody`]
//! 14+n    4     CRC-32 ([`crate::weight_table::crc32`]) of bytes 0..14+n, LE
//! ```
//!
//! [`decode`] checks the header, the checksum and then every field against its bounds
//! ([`ObserverBody::validate`]); an error names the field. [`encode`] validates too, so no
//! table that the reader would refuse is ever written.

use core::fmt;

use serde::{Deserialize, Serialize};

use crate::weight_table::crc32;

/// First eight bytes of every observer table.
pub const MAGIC: [u8; 8] = *b"PSDOBT\r\n";
/// The table format version this crate reads and writes.
pub const FORMAT_VERSION: u16 = 1;
/// Bytes before the body: magic, version, body length.
pub const HEADER_LEN: usize = 14;
/// Bytes after the body: the CRC-32.
pub const CHECKSUM_LEN: usize = 4;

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
    /// |motor current| above this is invalid input, A (> 0).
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
    /// Fewer bytes than the header (or the header's length) needs.
    Truncated {
        /// Bytes needed.
        needed: usize,
        /// Bytes present.
        found: usize,
    },
    /// The first eight bytes are not [`MAGIC`].
    BadMagic {
        /// The bytes found.
        found: [u8; 8],
    },
    /// The format version is not [`FORMAT_VERSION`].
    UnsupportedVersion {
        /// Version in the file.
        found: u16,
    },
    /// Bytes follow the checksum.
    TrailingBytes {
        /// Bytes the header says the table has.
        expected: usize,
        /// Bytes present.
        found: usize,
    },
    /// The stored CRC-32 does not match the bytes.
    ChecksumMismatch {
        /// CRC-32 stored in the table.
        stored: u32,
        /// CRC-32 computed over the table.
        computed: u32,
    },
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
            Self::Truncated { needed, found } => {
                write!(
                    f,
                    "observer table truncated: {found} bytes, expected {needed}"
                )
            }
            Self::BadMagic { found } => write!(
                f,
                "not an observer table: magic is b\"{}\", expected b\"{}\"",
                found.escape_ascii(),
                MAGIC.escape_ascii()
            ),
            Self::UnsupportedVersion { found } => write!(
                f,
                "observer table format version {found} is not the supported version \
                 {FORMAT_VERSION}"
            ),
            Self::TrailingBytes { expected, found } => write!(
                f,
                "observer table has {found} bytes, the header says {expected}: trailing bytes"
            ),
            Self::ChecksumMismatch { stored, computed } => write!(
                f,
                "observer table checksum mismatch: stored {stored:#010x}, computed \
                 {computed:#010x}"
            ),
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

/// Decodes and validates a table, borrowing its strings from `bytes`. Checks, in this order:
/// header length, magic, version, total length, checksum, body, field bounds.
pub fn decode(bytes: &[u8]) -> Result<ObserverTable<'_>, ObserverTableError> {
    let found = bytes.len();
    let truncated = |needed| ObserverTableError::Truncated { needed, found };
    if found < MAGIC.len() {
        return Err(truncated(HEADER_LEN));
    }
    let mut magic = [0u8; 8];
    magic.copy_from_slice(&bytes[..8]);
    if magic != MAGIC {
        return Err(ObserverTableError::BadMagic { found: magic });
    }
    if found < HEADER_LEN {
        return Err(truncated(HEADER_LEN));
    }
    let version = u16::from_le_bytes([bytes[8], bytes[9]]);
    if version != FORMAT_VERSION {
        return Err(ObserverTableError::UnsupportedVersion { found: version });
    }
    let body_len = u32::from_le_bytes([bytes[10], bytes[11], bytes[12], bytes[13]]) as usize;
    let expected = HEADER_LEN
        .saturating_add(body_len)
        .saturating_add(CHECKSUM_LEN);
    if found < expected {
        return Err(truncated(expected));
    }
    if found > expected {
        return Err(ObserverTableError::TrailingBytes { expected, found });
    }
    let (covered, stored) = bytes.split_at(HEADER_LEN + body_len);
    let stored = u32::from_le_bytes([stored[0], stored[1], stored[2], stored[3]]);
    let computed = crc32(covered);
    if stored != computed {
        return Err(ObserverTableError::ChecksumMismatch { stored, computed });
    }
    let (body, rest) = postcard::take_from_bytes::<ObserverBody<'_>>(&covered[HEADER_LEN..])
        .map_err(|_| ObserverTableError::Malformed {
            reason: "not a postcard ObserverBody",
        })?;
    if !rest.is_empty() {
        return Err(ObserverTableError::Malformed {
            reason: "trailing body bytes",
        });
    }
    body.validate()?;
    Ok(ObserverTable {
        body,
        checksum: stored,
    })
}

/// Validates `body` and writes the table at the start of `out`; returns its length. 512 bytes
/// suffice when the two identification strings together are under 400 bytes.
pub fn encode(body: &ObserverBody<'_>, out: &mut [u8]) -> Result<usize, ObserverTableError> {
    body.validate()?;
    let capacity = out.len();
    let too_small = ObserverTableError::BufferTooSmall { capacity };
    if capacity < HEADER_LEN + CHECKSUM_LEN {
        return Err(too_small);
    }
    let body_space = capacity - HEADER_LEN - CHECKSUM_LEN;
    let body_len = postcard::to_slice(body, &mut out[HEADER_LEN..HEADER_LEN + body_space])
        .map_err(|_| too_small.clone())?
        .len();
    out[..8].copy_from_slice(&MAGIC);
    out[8..10].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
    out[10..14].copy_from_slice(&(body_len as u32).to_le_bytes());
    let end = HEADER_LEN + body_len;
    let crc = crc32(&out[..end]);
    out[end..end + CHECKSUM_LEN].copy_from_slice(&crc.to_le_bytes());
    Ok(end + CHECKSUM_LEN)
}

#[cfg(test)]
mod tests {
    use super::*;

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
            Err(ObserverTableError::ChecksumMismatch { .. })
        ));
        assert!(matches!(
            decode(&bytes[..bytes.len() - 1]),
            Err(ObserverTableError::Truncated { .. })
        ));
        let mut magic = bytes.clone();
        magic[0] = b'X';
        assert!(matches!(
            decode(&magic),
            Err(ObserverTableError::BadMagic { .. })
        ));
        let mut version = bytes.clone();
        version[8] = 9;
        assert_eq!(
            decode(&version),
            Err(ObserverTableError::UnsupportedVersion { found: 9 })
        );
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(matches!(
            decode(&longer),
            Err(ObserverTableError::TrailingBytes { .. })
        ));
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
