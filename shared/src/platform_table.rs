//! The platform observer's parameter table: the robot's geometry, the motor-current-to-tyre-force
//! gains and the rolling resistance identified by `trainer identify-platform`, and the
//! observer's filters, checksummed like the weight table.
//!
//! # File layout (format version 1)
//!
//! The [`crate::table_frame`] framing with magic [`MAGIC`] (`b"PSPLAT\r\n"`): a 14-byte header,
//! the body — the postcard encoding of [`PlatformBody`] — and a CRC-32 over both. [`decode`]
//! and [`encode`] check every field against its bounds ([`PlatformBody::validate`]); an error
//! names the field.

use core::fmt;

use serde::{Deserialize, Serialize};

use crate::table_frame::{Frame, FrameError};

/// First eight bytes of every platform table.
pub const MAGIC: [u8; 8] = *b"PSPLAT\r\n";
/// The table format version this crate reads and writes.
pub const FORMAT_VERSION: u16 = 1;

const FRAME: Frame = Frame {
    magic: MAGIC,
    version: FORMAT_VERSION,
};

/// The robot as the platform observer sees it (robot frame `base_link`: x forward, y left).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlatformParams {
    /// Steer-axis position of each swerve module, m: `[[x0, y0], [x1, y1]]` (distinct).
    pub modules_m: [[f32; 2]; 2],
    /// Drive wheel radius, m (> 0).
    pub wheel_radius_m: f32,
    /// Drive gear ratio, motor turns per wheel turn (> 0).
    pub drive_gear_ratio: f32,
    /// Tyre force along the wheel per ampere of drive motor current, N/A (identified).
    pub drive_force_n_per_a: f32,
    /// Tyre force across the wheel per ampere of steer motor current, N/A (identified; the
    /// aligning torque through the trail and the steer gear).
    pub steer_force_n_per_a: f32,
    /// Rolling resistance as a fraction of the robot's weight m·g, against the velocity
    /// (identified, ≥ 0 expected but not required: it is a fit).
    pub rolling_coefficient: f32,
    /// Viscous resistance, N per m/s (identified).
    pub viscous_n_s_per_m: f32,
    /// Yaw inertia per kg of mass (radius of gyration squared), m² (identified, > 0).
    pub yaw_gyration_m2: f32,
    /// Cut-off of the velocity filter the accelerations are taken from, Hz (> 0).
    pub velocity_filter_hz: f32,
    /// Cut-off of the first-order filter on the estimate, Hz (> 0).
    pub output_filter_hz: f32,
    /// Sample rate the filters are discretised for, Hz (> 0).
    pub sample_rate_hz: f32,
}

impl PlatformParams {
    /// The gain of the first-order filter on the estimate per sample (`y += α·(x − y)`).
    pub fn output_alpha(&self) -> f32 {
        let w = core::f32::consts::TAU * self.output_filter_hz * (1.0 / self.sample_rate_hz);
        w / (1.0 + w)
    }
}

/// What the identification was run on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlatformIdentification<'a> {
    /// Identifies the data (dataset names, seeds, hashes).
    pub dataset_id: &'a str,
    /// Least-squares rows of the force fit.
    pub rows: u64,
    /// RMS residual of the force fit, N.
    pub residual_rms_n: f32,
}

/// Everything after the header (postcard-encoded).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlatformBody<'a> {
    /// The observer's parameters.
    pub params: PlatformParams,
    /// Where the identified ones came from.
    #[serde(borrow)]
    pub identification: PlatformIdentification<'a>,
}

/// A decoded table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlatformTable<'a> {
    /// The body.
    pub body: PlatformBody<'a>,
    /// The CRC-32 stored in (and verified against) the file; it identifies the parameters.
    pub checksum: u32,
}

/// Why bytes are not a usable platform table.
#[derive(Debug, Clone, PartialEq)]
pub enum PlatformTableError {
    /// The header, length or checksum is wrong.
    Frame(FrameError),
    /// The body is not a valid postcard [`PlatformBody`].
    Malformed {
        /// postcard's reason.
        error: postcard::Error,
    },
    /// A field is out of its bounds.
    BadField {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f32,
        /// What it must be.
        expected: &'static str,
    },
    /// The output buffer is too small.
    BufferTooSmall {
        /// Size of the buffer given.
        capacity: usize,
    },
}

impl fmt::Display for PlatformTableError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlatformTableError::Frame(e @ FrameError::BadMagic { .. }) => {
                write!(f, "not a platform table: {e}")
            }
            PlatformTableError::Frame(e) => write!(f, "platform table {e}"),
            PlatformTableError::Malformed { error } => {
                write!(f, "platform table body is malformed: {error}")
            }
            PlatformTableError::BadField {
                field,
                value,
                expected,
            } => write!(f, "platform table {field} is {value}, expected {expected}"),
            PlatformTableError::BufferTooSmall { capacity } => {
                write!(
                    f,
                    "a {capacity}-byte buffer is too small for the platform table"
                )
            }
        }
    }
}

impl core::error::Error for PlatformTableError {}

impl From<FrameError> for PlatformTableError {
    fn from(e: FrameError) -> Self {
        PlatformTableError::Frame(e)
    }
}

impl PlatformBody<'_> {
    /// Checks every field: finite everywhere, positive where a physical size must be, the
    /// modules apart.
    pub fn validate(&self) -> Result<(), PlatformTableError> {
        let p = &self.params;
        let bad = |field, value, expected| {
            Err(PlatformTableError::BadField {
                field,
                value,
                expected,
            })
        };
        let m = p.modules_m;
        for (field, v) in [
            ("modules_m[0][0]", m[0][0]),
            ("modules_m[0][1]", m[0][1]),
            ("modules_m[1][0]", m[1][0]),
            ("modules_m[1][1]", m[1][1]),
            ("drive_force_n_per_a", p.drive_force_n_per_a),
            ("steer_force_n_per_a", p.steer_force_n_per_a),
            ("rolling_coefficient", p.rolling_coefficient),
            ("viscous_n_s_per_m", p.viscous_n_s_per_m),
        ] {
            if !v.is_finite() {
                return bad(field, v, "finite");
            }
        }
        for (field, v) in [
            ("wheel_radius_m", p.wheel_radius_m),
            ("drive_gear_ratio", p.drive_gear_ratio),
            ("yaw_gyration_m2", p.yaw_gyration_m2),
            ("velocity_filter_hz", p.velocity_filter_hz),
            ("output_filter_hz", p.output_filter_hz),
            ("sample_rate_hz", p.sample_rate_hz),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, v, "finite and > 0");
            }
        }
        let apart = (m[0][0] - m[1][0]).abs() + (m[0][1] - m[1][1]).abs();
        if apart <= 1e-3 {
            return bad("modules_m", apart, "two distinct module positions");
        }
        for (field, hz) in [
            ("velocity_filter_hz", p.velocity_filter_hz),
            ("output_filter_hz", p.output_filter_hz),
        ] {
            if hz >= p.sample_rate_hz / 2.0 {
                return bad(field, hz, "below half the sample rate");
            }
        }
        Ok(())
    }
}

/// Decodes and validates a table, borrowing its strings from `bytes`.
pub fn decode(bytes: &[u8]) -> Result<PlatformTable<'_>, PlatformTableError> {
    let framed = FRAME.decode(bytes)?;
    let body: PlatformBody<'_> = postcard::from_bytes(framed.body)
        .map_err(|error| PlatformTableError::Malformed { error })?;
    body.validate()?;
    Ok(PlatformTable {
        body,
        checksum: framed.checksum,
    })
}

/// Validates `body` and writes the table at the start of `out`; returns its length.
pub fn encode(body: &PlatformBody<'_>, out: &mut [u8]) -> Result<usize, PlatformTableError> {
    body.validate()?;
    let capacity = out.len();
    FRAME
        .encode(out, |space| {
            postcard::to_slice(body, space).ok().map(|b| b.len())
        })
        .ok_or(PlatformTableError::BufferTooSmall { capacity })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn body() -> PlatformBody<'static> {
        PlatformBody {
            params: PlatformParams {
                modules_m: [[0.3, 0.2], [-0.3, -0.2]],
                wheel_radius_m: 0.075,
                drive_gear_ratio: 5.0,
                drive_force_n_per_a: 11.0,
                steer_force_n_per_a: -40.0,
                rolling_coefficient: 0.02,
                viscous_n_s_per_m: 1.0,
                yaw_gyration_m2: 0.09,
                velocity_filter_hz: 20.0,
                output_filter_hz: 20.0,
                sample_rate_hz: 1000.0,
            },
            identification: PlatformIdentification {
                dataset_id: "quiet",
                rows: 10,
                residual_rms_n: 3.0,
            },
        }
    }

    #[test]
    fn round_trips_and_refuses_bad_fields_by_name() {
        let mut buf = [0u8; 256];
        let n = encode(&body(), &mut buf).unwrap();
        assert_eq!(decode(&buf[..n]).unwrap().body, body());
        let mut b = body();
        b.params.wheel_radius_m = 0.0;
        let e = encode(&b, &mut buf).unwrap_err();
        assert_eq!(
            e.to_string(),
            "platform table wheel_radius_m is 0, expected finite and > 0"
        );
        let mut b = body();
        b.params.modules_m[1] = b.params.modules_m[0];
        assert!(encode(&b, &mut buf).is_err());
        let mut b = body();
        b.params.output_filter_hz = 600.0;
        assert!(
            encode(&b, &mut buf)
                .unwrap_err()
                .to_string()
                .contains("half the sample rate")
        );
        buf[..6].copy_from_slice(b"GIF89a");
        assert!(
            decode(&buf[..n])
                .unwrap_err()
                .to_string()
                .starts_with("not a platform table")
        );
    }
}
