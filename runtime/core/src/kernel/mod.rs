//! The int16 matrix-vector kernels: `acc[r] = Σ_j W[r][j] · v[j]` in int32, over the blocked,
//! pair-interleaved layout documented on [`pushsense_shared::weight_table::Weights`].
//!
//! Every kernel computes exactly the same integers (int32 addition is associative and
//! [`crate::fixed::MAX_ROW_ABS_SUM`] rules out overflow in any order), so the SIMD kernels are
//! tested bit for bit against [`Kernel::Portable`].
//!
//! Dispatch: a [`Kernel`] value is chosen once, at construction. A SIMD variant holds a token
//! that can only be made when the CPU feature is known to be present: [`Kernel::detect`]
//! (feature `std`, runtime CPU detection), or `from_target_features` when the crate is
//! compiled with the feature enabled (`-C target-feature=+avx2` on x86-64; NEON is part of
//! every aarch64 Linux target), or the `unsafe` `new_unchecked`.
//!
//! On aarch64 (Cortex-A78AE on the Jetson Orin) `Kernel::Neon` runs the matrix-vector
//! product (`smlal` int16 × int16 → int32 multiply-accumulate, the hot loop) and the
//! requantisation (`smull`, rounding shifts, saturating narrows) and the cell update with
//! `core::arch::aarch64` (NEON has no gather: the activation-table knots are fetched with four
//! scalar loads per vector, the interpolation and the cell arithmetic are vectorised).
//! `scripts/check-neon.sh` checks the disassembly of the matrix-vector and requantisation
//! functions in the built binary.
//!
//! One file per instruction set: `portable` (the reference), `avx2` (x86-64) and `neon`
//! (aarch64); this module holds the dispatch.

use crate::fixed::ROW_BLOCK;

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "aarch64")]
mod neon;
mod portable;

#[cfg(target_arch = "x86_64")]
pub use avx2::Avx2;
#[cfg(target_arch = "aarch64")]
pub use neon::Neon;

/// Which matrix-vector implementation an estimator uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// Plain Rust, any target: the reference.
    Portable,
    /// AVX2 `vpmaddwd` kernel (x86-64).
    #[cfg(target_arch = "x86_64")]
    Avx2(Avx2),
    /// NEON `smlal` kernel (aarch64).
    #[cfg(target_arch = "aarch64")]
    Neon(Neon),
}

impl Kernel {
    /// The fastest kernel the running CPU supports.
    #[cfg(feature = "std")]
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if let Some(token) = Avx2::detect() {
            return Kernel::Avx2(token);
        }
        #[cfg(target_arch = "aarch64")]
        if let Some(token) = Neon::detect() {
            return Kernel::Neon(token);
        }
        Kernel::Portable
    }

    /// The fastest kernel the compile-time target features allow (no run-time detection).
    pub const fn from_target_features() -> Self {
        #[cfg(target_arch = "x86_64")]
        if let Some(token) = Avx2::from_target_features() {
            return Kernel::Avx2(token);
        }
        #[cfg(target_arch = "aarch64")]
        if let Some(token) = Neon::from_target_features() {
            return Kernel::Neon(token);
        }
        Kernel::Portable
    }

    /// A short name for logs and benchmarks.
    pub const fn name(self) -> &'static str {
        match self {
            Kernel::Portable => "portable",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2(_) => "avx2",
            #[cfg(target_arch = "aarch64")]
            Kernel::Neon(_) => "neon",
        }
    }

    /// `acc[r] = Σ_j W[r][j]·v[j]` for `r < acc.len()`, with `W` the blocked weights of
    /// `acc.len()` rows (a multiple of [`ROW_BLOCK`]) by `v.len()` columns (even).
    /// `weights.len()` must be `2 · acc.len() · v.len()` bytes, and every row's Σ|w| must be at
    /// most [`crate::fixed::MAX_ROW_ABS_SUM`] (the model loader checks both). Panics on a
    /// shape mismatch.
    #[inline]
    pub fn matvec(self, weights: &[u8], v: &[i16], acc: &mut [i32]) {
        assert!(
            acc.len().is_multiple_of(ROW_BLOCK) && v.len().is_multiple_of(2),
            "matvec shape"
        );
        assert_eq!(weights.len(), 2 * acc.len() * v.len(), "weight blob size");
        match self {
            Kernel::Portable => portable::matvec(weights, v, acc),
            // SAFETY: the token proves AVX2 is available; sizes were asserted above.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2(_) => unsafe { avx2::matvec(weights, v, acc) },
            // SAFETY: the token proves NEON is available; sizes were asserted above.
            #[cfg(target_arch = "aarch64")]
            Kernel::Neon(_) => unsafe { neon::matvec(weights, v, acc) },
        }
    }
}

/// The per-row requantisation parameters of a layer, borrowed from a table.
#[derive(Debug, Clone, Copy)]
pub struct RowScales<'a> {
    /// int32 LE multipliers, one per row.
    pub multipliers: &'a [u8],
    /// Right shifts (31..=62), one per row.
    pub shifts: &'a [u8],
    /// int32 LE biases, one per row.
    pub biases: &'a [u8],
}

impl Kernel {
    /// `out[r] = sat16(round_shift(acc[r]·M_r, shift_r) + bias_r)` for every `r < out.len()`
    /// ([`crate::fixed::requantise`] then [`crate::fixed::saturate_i16`]). Needs
    /// `acc.len() ≥ out.len()`, `scales` with `out.len()` rows, multipliers in [2^30, 2^31),
    /// shifts in 31..=62 and |acc| < 2^31 (the loader and the accumulator bound ensure all).
    #[inline]
    pub fn requantise(self, acc: &[i32], scales: RowScales<'_>, out: &mut [i16]) {
        let n = out.len();
        assert!(
            acc.len() >= n
                && scales.shifts.len() == n
                && scales.multipliers.len() == 4 * n
                && scales.biases.len() == 4 * n,
            "requantisation sizes"
        );
        match self {
            Kernel::Portable => portable::requantise(acc, scales, out),
            // SAFETY: the token proves AVX2; sizes were asserted above.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2(_) => unsafe { avx2::requantise(acc, scales, out) },
            // SAFETY: the token proves NEON; sizes were asserted above.
            #[cfg(target_arch = "aarch64")]
            Kernel::Neon(_) => unsafe { neon::requantise(acc, scales, out) },
        }
    }
}

impl Kernel {
    /// The LSTM cell update of one layer from its gate pre-activations `pre` (Q3.12, rows in
    /// gate order i, f, g, o: `4·h.len()` values), in place on `h` (Q0.15) and `c` (Q11.20):
    ///
    /// ```text
    /// i, f, o = σ(pre)   g = tanh(pre)                      (look-up tables, Q0.15)
    /// c = sat32(round(f·c / 2^15) + round(i·g / 2^10))      (Q0.15·Q11.20, Q0.30 → Q11.20)
    /// h = round(o · tanh(sat16(round(c / 2^8))) / 2^15)     (Q11.20 → Q3.12; Q0.30 → Q0.15)
    /// ```
    ///
    /// Every rounding is [`crate::fixed::round_shift`] (nearest, ties away from zero); `sat32`
    /// is the symmetric ±(2^31 − 1). Bounds: |f·c| < 2^46, |i·g| and |o·tanh| < 2^30.
    #[inline]
    pub fn cell_update(self, pre: &[i16], h: &mut [i16], c: &mut [i32]) {
        assert!(
            c.len() == h.len() && pre.len() == 4 * h.len(),
            "cell update sizes"
        );
        match self {
            Kernel::Portable => portable::cell_update(pre, h, c),
            // SAFETY: the token proves AVX2; sizes were asserted above.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2(_) => unsafe { avx2::cell_update(pre, h, c) },
            // SAFETY: the token proves NEON; sizes were asserted above.
            #[cfg(target_arch = "aarch64")]
            Kernel::Neon(_) => unsafe { neon::cell_update(pre, h, c) },
        }
    }
}

/// Bytes of one (row block, column pair) chunk: `ROW_BLOCK` rows × 2 int16.
const CHUNK_BYTES: usize = ROW_BLOCK * 2 * 2;
