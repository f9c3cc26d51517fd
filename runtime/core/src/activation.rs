//! sigmoid and tanh by look-up table with linear interpolation.
//!
//! Domain: every Q3.12 input, i.e. [-8, 8) in steps of 2^-12 — the pre-activation format
//! saturates there, so the tables never clamp a representable value. Output: Q0.15.
//!
//! * sigmoid: 512 segments (513 entries, 1 KiB), knots every 1/32 over [-8, 8]; output in
//!   [0, 32767].
//! * tanh: its own table, 1024 segments (1025 entries, 2 KiB), knots every 1/64; output in
//!   [-32767, 32767]. (The CMSIS identity tanh(x) = 2σ(2x) − 1 would need σ over ±16 and
//!   doubles σ's error; a separate table is 2 KiB and more accurate.)
//!
//! Knot values are `round(f(x)·2^15)` (ties away from zero, computed in f64 by `build.rs`).
//! Between knots: `y = T[k] + ((T[k+1] − T[k])·frac + 2^(b−1)) >> b` with `b` fraction bits —
//! rounding half toward +∞. Interpolating monotonic knots this way is monotonic.
//!
//! Maximum error against the exact function of the same Q3.12 input, over all 65,536 inputs
//! (tested in `tests/activation.rs`; measured 1.27 and 1.55): sigmoid ≤ [`SIGMOID_MAX_ERROR_LSB`],
//! tanh ≤ [`TANH_MAX_ERROR_LSB`] Q0.15 LSB. Outside [-8, 8) the pre-activation has already
//! saturated: σ(8) = 1 − 3.4e-4 (11 LSB short of 1), tanh(8) = 1 − 2.3e-7.

include!(concat!(env!("OUT_DIR"), "/activation_tables.rs"));

/// log2 of the number of sigmoid table segments.
pub(crate) const SIGMOID_SEGMENT_BITS: u32 = 9;
/// log2 of the number of tanh table segments.
pub(crate) const TANH_SEGMENT_BITS: u32 = 10;

const _: () = assert!(SIGMOID_TABLE.len() == (1 << SIGMOID_SEGMENT_BITS) + 1);
const _: () = assert!(TANH_TABLE.len() == (1 << TANH_SEGMENT_BITS) + 1);

/// Largest |σ_table(x) − σ(x)| over every Q3.12 input, in Q0.15 LSB (2^-15).
pub const SIGMOID_MAX_ERROR_LSB: f64 = 1.3;
/// Largest |tanh_table(x) − tanh(x)| over every Q3.12 input, in Q0.15 LSB (2^-15).
pub const TANH_MAX_ERROR_LSB: f64 = 1.6;

#[inline(always)]
fn interpolate<const N: usize>(table: &[i16; N], segment_bits: u32, x: i16) -> i16 {
    let frac_bits = 16 - segment_bits;
    // Offset binary: 0 ..= 65535.
    let u = (x as i32 + 32768) as u32;
    let k = (u >> frac_bits) as usize;
    let frac = (u & ((1 << frac_bits) - 1)) as i32;
    let y0 = table[k] as i32;
    let y1 = table[k + 1] as i32;
    // |y1 − y0| < 2^16 and frac < 2^7: no overflow; the result lies between y0 and y1.
    (y0 + (((y1 - y0) * frac + (1 << (frac_bits - 1))) >> frac_bits)) as i16
}

/// σ(x) for a Q3.12 `x`, in Q0.15 (0 ..= 32767).
#[inline]
pub fn sigmoid(x: i16) -> i16 {
    interpolate(&SIGMOID_TABLE, SIGMOID_SEGMENT_BITS, x)
}

/// tanh(x) for a Q3.12 `x`, in Q0.15 (−32767 ..= 32767).
#[inline]
pub fn tanh(x: i16) -> i16 {
    interpolate(&TANH_TABLE, TANH_SEGMENT_BITS, x)
}
