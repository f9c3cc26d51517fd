//! The fixed-point formats and the two integer operations everything else is built from:
//! a rounding right shift and a saturating requantisation.
//!
//! `Qm.n` means a signed value with `n` fractional bits: the integer `q` stands for `q / 2^n`.
//!
//! | quantity | storage | format | range | resolution |
//! |---|---|---|---|---|
//! | normalised input z / 8, hidden state h, gate outputs i f g o | i16 | Q0.15 | [-1, 1) | 3.05e-5 |
//! | gate pre-activation (after requantisation + bias) | i16 | Q3.12 | [-8, 8) | 2.44e-4 |
//! | cell state c | i32 | Q11.20 | ±2048 | 9.5e-7 |
//! | normalised output y | i32 | Q15.16 | ±32768 | 1.5e-5 |
//! | weights | i16 | per-row scale `s_r` (`w ≈ w_q·s_r`) | | |
//! | dot-product accumulator | i32 | `acc·s_r/2^15` is the real dot product | exact | |

use pushsense_shared::weight_table::Formats;

/// log2 of the z-score range mapped onto the Q0.15 input: z ∈ [-8, 8) → [-1, 1).
pub const INPUT_RANGE_LOG2: u8 = 3;
/// Fractional bits of inputs, h and gate outputs (Q0.15).
pub const ACTIVATION_FRAC_BITS: u8 = 15;
/// Fractional bits of gate pre-activations (Q3.12).
pub const PREACTIVATION_FRAC_BITS: u8 = 12;
/// Fractional bits of the int32 cell state (Q11.20).
pub const CELL_FRAC_BITS: u8 = 20;
/// Fractional bits of the int32 normalised output (Q15.16).
pub const OUTPUT_FRAC_BITS: u8 = 16;
/// Gate rows per kernel block.
pub const ROW_BLOCK: usize = 64;
/// Largest Σ|w_q| allowed in one weight row.
///
/// With int16 activations (|v| ≤ 32768) an int32 accumulator obeys
/// `|acc| ≤ Σ_j |w_q[j]|·|v[j]| ≤ 65,000 · 32,768 = 2,129,920,000 < 2^31 − 1 = 2,147,483,647`,
/// and every partial sum (any subset of the terms, in any order — the portable and SIMD kernels
/// add in different orders) obeys the same bound, so no addition can overflow. It also rules
/// out two weights of −32768 in one row, the only case where one `vpmaddwd` pair
/// (w₀v₀ + w₁v₁ = 2·2^30) would overflow. Enforced by the quantiser, verified on load.
pub const MAX_ROW_ABS_SUM: u32 = 65_000;
/// Valid requantisation multipliers are normalised: in [2^30, 2^31).
pub const MULTIPLIER_MIN: i32 = 1 << 30;
/// Valid requantisation shifts: 31..=62 (the factor `M·2^-shift` is in [2^-32, 1)).
pub const SHIFT_RANGE: core::ops::RangeInclusive<u8> = 31..=62;

/// The formats this runtime implements, as recorded in a table.
pub const FORMATS: Formats = Formats {
    input_range_log2: INPUT_RANGE_LOG2,
    activation_frac_bits: ACTIVATION_FRAC_BITS,
    preactivation_frac_bits: PREACTIVATION_FRAC_BITS,
    cell_frac_bits: CELL_FRAC_BITS,
    output_frac_bits: OUTPUT_FRAC_BITS,
    row_block: ROW_BLOCK as u8,
    max_row_abs_sum: MAX_ROW_ABS_SUM,
};

/// `x / 2^shift` rounded to nearest, ties away from zero, for `1 ≤ shift ≤ 62` and
/// |x| < 2^62 (every caller's operands are within this: see the call sites). Branch-free:
/// the sign of data-dependent values is unpredictable.
#[inline(always)]
pub const fn round_shift(x: i64, shift: u32) -> i64 {
    let half = 1i64 << (shift - 1);
    // sign = 0 or −1; |x| = (x ^ sign) − sign.
    let sign = x >> 63;
    let magnitude = (x ^ sign) - sign;
    (((magnitude + half) >> shift) ^ sign) - sign
}

/// Saturates to the int16 range.
#[inline(always)]
pub const fn saturate_i16(x: i64) -> i16 {
    // `clamp` is not const; this compiles to two conditional moves.
    let x = if x > i16::MAX as i64 {
        i16::MAX as i64
    } else {
        x
    };
    let x = if x < i16::MIN as i64 {
        i16::MIN as i64
    } else {
        x
    };
    x as i16
}

/// Saturates to the symmetric int32 range ±(2^31 − 1).
#[inline(always)]
pub const fn saturate_i32(x: i64) -> i32 {
    let x = if x > i32::MAX as i64 {
        i32::MAX as i64
    } else {
        x
    };
    let x = if x < -(i32::MAX as i64) {
        -(i32::MAX as i64)
    } else {
        x
    };
    x as i32
}

/// Requantises an accumulator: `round_shift(acc · multiplier, shift) + bias`, exact in i64.
///
/// With |acc| < 2^31, 0 < multiplier < 2^31 and shift ≥ 31 the product is below 2^62 and the
/// shifted value below 2^31, so adding an i32 bias cannot overflow i64.
#[inline(always)]
pub const fn requantise(acc: i32, multiplier: i32, shift: u8, bias: i32) -> i64 {
    round_shift(acc as i64 * multiplier as i64, shift as u32) + bias as i64
}

/// Splits a positive real factor into a normalised multiplier `M ∈ [2^30, 2^31)` and a shift
/// with `factor ≈ M · 2^-shift` (relative error ≤ 2^-31); `None` when the shift would leave
/// [`SHIFT_RANGE`] (factor ≥ 1 or < 2^-32) or the factor is not finite and positive.
pub fn factor_to_multiplier(factor: f64) -> Option<(i32, u8)> {
    if !(factor.is_finite() && factor > 0.0) {
        return None;
    }
    // factor = m · 2^e with m ∈ [0.5, 1).
    let mut e = 0i32;
    let mut m = factor;
    while m >= 1.0 {
        m /= 2.0;
        e += 1;
    }
    while m < 0.5 {
        m *= 2.0;
        e -= 1;
    }
    // Positive: adding ½ then truncating rounds half away from zero (no `f64::round` in core).
    let mut multiplier = (m * (1u64 << 31) as f64 + 0.5) as i64;
    if multiplier == 1 << 31 {
        multiplier = 1 << 30;
        e += 1;
    }
    let shift = 31 - e;
    let shift = u8::try_from(shift)
        .ok()
        .filter(|s| SHIFT_RANGE.contains(s))?;
    Some((multiplier as i32, shift))
}

/// Quantises a z-score: `round(z / 8 · 2^15)` ties away from zero, saturated to Q0.15.
/// `z` must be finite (the estimator refuses other inputs before calling this).
#[inline]
pub fn quantise_z(z: f32) -> i16 {
    let scaled = z * (1u32 << (ACTIVATION_FRAC_BITS - INPUT_RANGE_LOG2)) as f32;
    let rounded = if scaled >= 0.0 {
        scaled + 0.5
    } else {
        scaled - 0.5
    };
    // `as` saturates out-of-range floats.
    saturate_i16(rounded as i64)
}

/// Converts a Q15.16 output to f32 (exact for |q| < 2^24, rounded to nearest otherwise).
#[inline]
pub fn output_to_f32(q: i32) -> f32 {
    q as f32 / (1u32 << OUTPUT_FRAC_BITS) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_shift_rounds_ties_away_from_zero() {
        assert_eq!(round_shift(3, 1), 2); // 1.5 → 2
        assert_eq!(round_shift(-3, 1), -2); // -1.5 → -2
        assert_eq!(round_shift(5, 2), 1); // 1.25 → 1
        assert_eq!(round_shift(-5, 2), -1);
        assert_eq!(round_shift(6, 2), 2); // 1.5 → 2
        assert_eq!(round_shift(-6, 2), -2);
        assert_eq!(round_shift((1 << 62) - 1, 62), 1);
        assert_eq!(round_shift(-((1 << 62) - 1), 62), -1);
    }

    #[test]
    fn multipliers_reconstruct_the_factor() {
        for &factor in &[0.999_999, 0.5, 0.3, 1e-3, 7.6e-6, 2.5e-10, 2f64.powi(-32)] {
            let (m, s) = factor_to_multiplier(factor).unwrap();
            assert!(
                m >= MULTIPLIER_MIN,
                "{factor}: multiplier {m} not normalised"
            );
            let back = m as f64 / 2f64.powi(s as i32);
            assert!(((back - factor) / factor).abs() < 1e-9, "{factor} → {back}");
        }
        assert_eq!(factor_to_multiplier(1.0), None);
        assert_eq!(factor_to_multiplier(2f64.powi(-33)), None);
        assert_eq!(factor_to_multiplier(0.0), None);
        assert_eq!(factor_to_multiplier(f64::NAN), None);
    }

    #[test]
    fn requantise_at_the_extremes_stays_in_i64() {
        let acc = -(MAX_ROW_ABS_SUM as i64 * 32768) as i32;
        let v = requantise(acc, i32::MAX, 31, i32::MIN);
        assert_eq!(
            v,
            round_shift(acc as i64 * i32::MAX as i64, 31) + i32::MIN as i64
        );
        assert_eq!(saturate_i16(v), i16::MIN);
    }

    #[test]
    fn inputs_quantise_to_q0_15_with_saturation() {
        assert_eq!(quantise_z(0.0), 0);
        assert_eq!(quantise_z(1.0), 4096);
        assert_eq!(quantise_z(-8.0), -32768);
        assert_eq!(quantise_z(8.0), 32767);
        assert_eq!(quantise_z(1e30), 32767);
        assert_eq!(quantise_z(-1e30), -32768);
        assert_eq!(quantise_z(0.5 / 4096.0), 1); // tie → away from zero
    }
}
