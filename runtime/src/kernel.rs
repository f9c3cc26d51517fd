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

use crate::fixed::ROW_BLOCK;

/// Proof that the running CPU supports AVX2.
#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Avx2(());

#[cfg(target_arch = "x86_64")]
impl Avx2 {
    /// Detects AVX2 at run time.
    #[cfg(feature = "std")]
    pub fn detect() -> Option<Self> {
        std::is_x86_feature_detected!("avx2").then_some(Avx2(()))
    }

    /// `Some` when the crate was compiled with AVX2 enabled (`-C target-feature=+avx2`).
    pub const fn from_target_features() -> Option<Self> {
        if cfg!(target_feature = "avx2") {
            Some(Avx2(()))
        } else {
            None
        }
    }

    /// A token without checking.
    ///
    /// # Safety
    /// The CPU running the program must support AVX2.
    pub const unsafe fn new_unchecked() -> Self {
        Avx2(())
    }
}

/// Proof that the running CPU supports NEON (Advanced SIMD).
#[cfg(target_arch = "aarch64")]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Neon(());

// The kernel reads the table's little-endian blobs with plain vector loads.
#[cfg(target_arch = "aarch64")]
const _: () = assert!(
    cfg!(target_endian = "little"),
    "the NEON kernel needs little-endian"
);

#[cfg(target_arch = "aarch64")]
impl Neon {
    /// Detects NEON at run time.
    #[cfg(feature = "std")]
    pub fn detect() -> Option<Self> {
        std::arch::is_aarch64_feature_detected!("neon").then_some(Neon(()))
    }

    /// `Some` when the crate was compiled with NEON enabled (the default on aarch64 Linux).
    pub const fn from_target_features() -> Option<Self> {
        if cfg!(target_feature = "neon") {
            Some(Neon(()))
        } else {
            None
        }
    }

    /// A token without checking.
    ///
    /// # Safety
    /// The CPU running the program must support NEON.
    pub const unsafe fn new_unchecked() -> Self {
        Neon(())
    }
}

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
            Kernel::Portable => matvec_portable(weights, v, acc),
            // SAFETY: the token proves AVX2 is available; sizes were asserted above.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2(_) => unsafe { matvec_avx2(weights, v, acc) },
            // SAFETY: the token proves NEON is available; sizes were asserted above.
            #[cfg(target_arch = "aarch64")]
            Kernel::Neon(_) => unsafe { matvec_neon(weights, v, acc) },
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
            Kernel::Portable => requantise_portable(acc, scales, out),
            // SAFETY: the token proves AVX2; sizes were asserted above.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2(_) => unsafe { requantise_avx2(acc, scales, out) },
            // SAFETY: the token proves NEON; sizes were asserted above.
            #[cfg(target_arch = "aarch64")]
            Kernel::Neon(_) => unsafe { requantise_neon(acc, scales, out) },
        }
    }
}

fn requantise_portable(acc: &[i32], scales: RowScales<'_>, out: &mut [i16]) {
    let rows = acc
        .iter()
        .zip(scales.multipliers.chunks_exact(4))
        .zip(scales.shifts)
        .zip(scales.biases.chunks_exact(4));
    for (pre, (((&a, m), &shift), b)) in out.iter_mut().zip(rows) {
        let m = i32::from_le_bytes([m[0], m[1], m[2], m[3]]);
        let b = i32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        *pre = crate::fixed::saturate_i16(crate::fixed::requantise(a, m, shift, b));
    }
}

/// # Safety
/// AVX2 must be available; sizes as asserted in [`Kernel::requantise`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn requantise_avx2(acc: &[i32], scales: RowScales<'_>, out: &mut [i16]) {
    use core::arch::x86_64::*;
    let n = out.len();
    let full = n / 8 * 8;
    let (zero, one) = (_mm256_setzero_si256(), _mm256_set1_epi64x(1));
    let (hi, lo) = (
        _mm256_set1_epi64x(i16::MAX as i64),
        _mm256_set1_epi64x(i16::MIN as i64),
    );
    // Even 32-bit lanes (the low halves of the i64 lanes) to the bottom 128 bits.
    let evens = _mm256_setr_epi32(0, 2, 4, 6, 0, 2, 4, 6);
    // Four rows starting at `r` as i64 lanes, clamped to the int16 range, low halves packed.
    let four = |r: usize| -> __m128i {
        // SAFETY (whole closure): r + 4 ≤ n, and every blob holds n rows; loads are
        // unaligned; LE byte order is the native order on x86.
        unsafe {
            let a = _mm256_cvtepi32_epi64(_mm_loadu_si128(acc.as_ptr().add(r).cast()));
            let m = _mm256_cvtepi32_epi64(_mm_loadu_si128(
                scales.multipliers.as_ptr().add(4 * r).cast(),
            ));
            let s = _mm256_cvtepu8_epi64(_mm_cvtsi32_si128(
                scales.shifts.as_ptr().add(r).cast::<i32>().read_unaligned(),
            ));
            let b =
                _mm256_cvtepi32_epi64(_mm_loadu_si128(scales.biases.as_ptr().add(4 * r).cast()));
            // Exact signed 32 × 32 → 64 product (|·| < 2^62).
            let p = _mm256_mul_epi32(a, m);
            // round_shift, branch-free and sign-symmetric like the scalar version.
            let sign = _mm256_cmpgt_epi64(zero, p);
            let magnitude = _mm256_sub_epi64(_mm256_xor_si256(p, sign), sign);
            let half = _mm256_sllv_epi64(one, _mm256_sub_epi64(s, one));
            let q = _mm256_srlv_epi64(_mm256_add_epi64(magnitude, half), s);
            let q = _mm256_sub_epi64(_mm256_xor_si256(q, sign), sign);
            let x = _mm256_add_epi64(q, b);
            let x = _mm256_blendv_epi8(x, hi, _mm256_cmpgt_epi64(x, hi));
            let x = _mm256_blendv_epi8(x, lo, _mm256_cmpgt_epi64(lo, x));
            _mm256_castsi256_si128(_mm256_permutevar8x32_epi32(x, evens))
        }
    };
    for r in (0..full).step_by(8) {
        // Both halves already lie in the int16 range: the saturating pack is exact.
        let packed = _mm_packs_epi32(four(r), four(r + 4));
        // SAFETY: r + 8 ≤ n = out.len(); unaligned store.
        unsafe { _mm_storeu_si128(out.as_mut_ptr().add(r).cast(), packed) };
    }
    let tail = RowScales {
        multipliers: &scales.multipliers[4 * full..],
        shifts: &scales.shifts[full..],
        biases: &scales.biases[4 * full..],
    };
    requantise_portable(&acc[full..], tail, &mut out[full..]);
}

/// # Safety
/// NEON must be available; sizes as asserted in [`Kernel::requantise`].
// Never inlined: a symbol of its own whose disassembly `scripts/check-neon.sh` checks (one
// call per layer and step).
#[cfg(target_arch = "aarch64")]
#[target_feature(enable = "neon")]
#[inline(never)]
unsafe fn requantise_neon(acc: &[i32], scales: RowScales<'_>, out: &mut [i16]) {
    use core::arch::aarch64::*;
    let n = out.len();
    let full = n / 4 * 4;
    // Two rows (i64 lanes): round_shift(a·m, s) + b, saturated to int16 by two saturating
    // narrows (i64 → i32 → i16 clamps exactly like `saturate_i16`).
    let two = |a: int32x2_t, m: int32x2_t, s: uint64x2_t, b: int32x2_t| -> int32x2_t {
        // Exact signed 32 × 32 → 64 product (|·| < 2^62).
        let p = vmull_s32(a, m);
        // Sign-symmetric rounding like the scalar version: round |p|, restore the sign.
        // `urshl` by −s adds 2^(s−1) before shifting right: (|p| + half) >> s.
        let sign = vshrq_n_s64::<63>(p);
        let magnitude = vreinterpretq_u64_s64(vabsq_s64(p));
        let q = vrshlq_u64(magnitude, vnegq_s64(vreinterpretq_s64_u64(s)));
        let q = vsubq_s64(veorq_s64(vreinterpretq_s64_u64(q), sign), sign);
        vqmovn_s64(vaddq_s64(q, vmovl_s32(b)))
    };
    for r in (0..full).step_by(4) {
        // SAFETY: r + 4 ≤ n, and every blob holds n rows; loads are unaligned-tolerant;
        // the blobs are little-endian like the target (asserted at compile time).
        let (a, m, b, s) = unsafe {
            (
                vld1q_s32(acc.as_ptr().add(r)),
                vld1q_s32(scales.multipliers.as_ptr().add(4 * r).cast()),
                vld1q_s32(scales.biases.as_ptr().add(4 * r).cast()),
                scales.shifts.as_ptr().add(r).cast::<u32>().read_unaligned(),
            )
        };
        // Four shift bytes widened to two u64x2.
        let s = vmovl_u16(vget_low_u16(vmovl_u8(vcreate_u8(s as u64))));
        let (s_lo, s_hi) = (vmovl_u32(vget_low_u32(s)), vmovl_high_u32(s));
        let lo = two(vget_low_s32(a), vget_low_s32(m), s_lo, vget_low_s32(b));
        let hi = two(vget_high_s32(a), vget_high_s32(m), s_hi, vget_high_s32(b));
        let packed = vqmovn_s32(vcombine_s32(lo, hi));
        // SAFETY: r + 4 ≤ n = out.len().
        unsafe { vst1_s16(out.as_mut_ptr().add(r), packed) };
    }
    let tail = RowScales {
        multipliers: &scales.multipliers[4 * full..],
        shifts: &scales.shifts[full..],
        biases: &scales.biases[4 * full..],
    };
    requantise_portable(&acc[full..], tail, &mut out[full..]);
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
            Kernel::Portable => cell_portable(pre, h, c),
            // SAFETY: the token proves AVX2; sizes were asserted above.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2(_) => unsafe { cell_avx2(pre, h, c) },
            // SAFETY: the token proves NEON; sizes were asserted above.
            #[cfg(target_arch = "aarch64")]
            Kernel::Neon(_) => unsafe { cell_neon(pre, h, c) },
        }
    }
}

fn cell_portable(pre: &[i16], h: &mut [i16], c: &mut [i32]) {
    use crate::activation::{sigmoid, tanh};
    use crate::fixed::{
        CELL_FRAC_BITS, PREACTIVATION_FRAC_BITS, round_shift, saturate_i16, saturate_i32,
    };
    let n = h.len();
    let (pre_i, rest) = pre.split_at(n);
    let (pre_f, rest) = rest.split_at(n);
    let (pre_g, pre_o) = rest.split_at(n);
    let units = h
        .iter_mut()
        .zip(c.iter_mut())
        .zip(pre_i)
        .zip(pre_f)
        .zip(pre_g)
        .zip(pre_o);
    for (((((h, c), &pi), &pf), &pg), &po) in units {
        let i = sigmoid(pi) as i64;
        let f = sigmoid(pf) as i64;
        let g = tanh(pg) as i64;
        let o = sigmoid(po) as i64;
        let fc = round_shift(f * *c as i64, 15);
        let ig = round_shift(i * g, 30 - CELL_FRAC_BITS as u32);
        *c = saturate_i32(fc + ig);
        let c_pre = saturate_i16(round_shift(
            *c as i64,
            (CELL_FRAC_BITS - PREACTIVATION_FRAC_BITS) as u32,
        ));
        *h = round_shift(o * tanh(c_pre) as i64, 15) as i16;
    }
}

/// 8 lanes of an interpolated table look-up (the AVX2 twin of `activation::interpolate`):
/// `x` holds Q3.12 values sign-extended to i32; one gather fetches both knots T[k], T[k+1].
///
/// # Safety
/// AVX2 must be available; `table` has `2^segment_bits + 1` entries.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn lut_avx2<const N: usize>(
    table: &[i16; N],
    segment_bits: u32,
    x: core::arch::x86_64::__m256i,
) -> core::arch::x86_64::__m256i {
    use core::arch::x86_64::*;
    let frac_bits = 16 - segment_bits;
    let count = _mm_cvtsi32_si128(frac_bits as i32);
    let u = _mm256_add_epi32(x, _mm256_set1_epi32(32768));
    let k = _mm256_srl_epi32(u, count);
    let frac = _mm256_and_si256(u, _mm256_set1_epi32((1 << frac_bits) - 1));
    // SAFETY: k ≤ 2^segment_bits − 1, so the 4 bytes at 2k are T[k], T[k+1], inside `table`.
    let knots = unsafe { _mm256_i32gather_epi32::<2>(table.as_ptr().cast(), k) };
    let y0 = _mm256_srai_epi32::<16>(_mm256_slli_epi32::<16>(knots));
    let y1 = _mm256_srai_epi32::<16>(knots);
    let d = _mm256_mullo_epi32(_mm256_sub_epi32(y1, y0), frac);
    let d = _mm256_add_epi32(d, _mm256_set1_epi32(1 << (frac_bits - 1)));
    _mm256_add_epi32(y0, _mm256_sra_epi32(d, count))
}

/// `round_shift` on 8 i32 lanes whose magnitude plus the half fits in u32.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn round_shift_epi32<const SHIFT: i32>(
    x: core::arch::x86_64::__m256i,
) -> core::arch::x86_64::__m256i {
    use core::arch::x86_64::*;
    let sign = _mm256_srai_epi32::<31>(x);
    let magnitude = _mm256_sub_epi32(_mm256_xor_si256(x, sign), sign);
    let q = _mm256_srli_epi32::<SHIFT>(_mm256_add_epi32(
        magnitude,
        _mm256_set1_epi32(1 << (SHIFT - 1)),
    ));
    _mm256_sub_epi32(_mm256_xor_si256(q, sign), sign)
}

/// `round_shift` on 4 i64 lanes (|x| < 2^62).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn round_shift_epi64<const SHIFT: i32>(
    x: core::arch::x86_64::__m256i,
) -> core::arch::x86_64::__m256i {
    use core::arch::x86_64::*;
    let sign = _mm256_cmpgt_epi64(_mm256_setzero_si256(), x);
    let magnitude = _mm256_sub_epi64(_mm256_xor_si256(x, sign), sign);
    let q = _mm256_srli_epi64::<SHIFT>(_mm256_add_epi64(
        magnitude,
        _mm256_set1_epi64x(1 << (SHIFT - 1)),
    ));
    _mm256_sub_epi64(_mm256_xor_si256(q, sign), sign)
}

/// # Safety
/// AVX2 must be available; sizes as asserted in [`Kernel::cell_update`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn cell_avx2(pre: &[i16], h: &mut [i16], c: &mut [i32]) {
    use crate::activation::{SIGMOID_SEGMENT_BITS, SIGMOID_TABLE, TANH_SEGMENT_BITS, TANH_TABLE};
    use core::arch::x86_64::*;
    let n = h.len();
    let full = n / 8 * 8;
    let ones = _mm256_set1_epi64x(1);
    let (c_hi, c_lo) = (
        _mm256_set1_epi64x(i32::MAX as i64),
        _mm256_set1_epi64x(-(i32::MAX as i64)),
    );
    for u in (0..full).step_by(8) {
        // SAFETY (loads and stores below): u + 8 ≤ n, pre has 4n entries, c and h n;
        // all unaligned.
        let load = |gate: usize| unsafe {
            _mm256_cvtepi16_epi32(_mm_loadu_si128(pre.as_ptr().add(gate * n + u).cast()))
        };
        // SAFETY: the tables have 2^bits + 1 entries.
        let (i, f, g, o) = unsafe {
            (
                lut_avx2(&SIGMOID_TABLE, SIGMOID_SEGMENT_BITS, load(0)),
                lut_avx2(&SIGMOID_TABLE, SIGMOID_SEGMENT_BITS, load(1)),
                lut_avx2(&TANH_TABLE, TANH_SEGMENT_BITS, load(2)),
                lut_avx2(&SIGMOID_TABLE, SIGMOID_SEGMENT_BITS, load(3)),
            )
        };
        let cv = unsafe { _mm256_loadu_si256(c.as_ptr().add(u).cast()) };
        // f·c in i64: even lanes, then odd lanes moved down.
        let fc_even = round_shift_epi64::<15>(_mm256_mul_epi32(f, cv));
        let fc_odd = round_shift_epi64::<15>(_mm256_mul_epi32(
            _mm256_srli_epi64::<32>(f),
            _mm256_srli_epi64::<32>(cv),
        ));
        // i·g < 2^30 in i32, then sign-extended per half (× 1 with the signed 32 → 64 multiply).
        let ig = round_shift_epi32::<10>(_mm256_mullo_epi32(i, g));
        let ig_even = _mm256_mul_epi32(ig, ones);
        let ig_odd = _mm256_mul_epi32(_mm256_srli_epi64::<32>(ig), ones);
        let sat = |x: __m256i| {
            let x = _mm256_blendv_epi8(x, c_hi, _mm256_cmpgt_epi64(x, c_hi));
            _mm256_blendv_epi8(x, c_lo, _mm256_cmpgt_epi64(c_lo, x))
        };
        let even = sat(_mm256_add_epi64(fc_even, ig_even));
        let odd = sat(_mm256_add_epi64(fc_odd, ig_odd));
        let c_new = _mm256_blend_epi32::<0b1010_1010>(even, _mm256_slli_epi64::<32>(odd));
        unsafe { _mm256_storeu_si256(c.as_mut_ptr().add(u).cast(), c_new) };
        // tanh(c): Q11.20 → Q3.12 (|c| + 2^7 < 2^32), saturated to int16.
        let c_pre = round_shift_epi32::<8>(c_new);
        let c_pre = _mm256_max_epi32(
            _mm256_min_epi32(c_pre, _mm256_set1_epi32(32767)),
            _mm256_set1_epi32(-32768),
        );
        // SAFETY: the table has 2^bits + 1 entries.
        let t = unsafe { lut_avx2(&TANH_TABLE, TANH_SEGMENT_BITS, c_pre) };
        let hv = round_shift_epi32::<15>(_mm256_mullo_epi32(o, t));
        // In int16 range already: the saturating pack is exact; gather the two halves.
        let packed = _mm256_permute4x64_epi64::<0b1000>(_mm256_packs_epi32(hv, hv));
        unsafe { _mm_storeu_si128(h.as_mut_ptr().add(u).cast(), _mm256_castsi256_si128(packed)) };
    }
    // The tail (hidden not a multiple of 8) on the portable path: gather its gate slices.
    for u in full..n {
        let gates = [pre[u], pre[n + u], pre[2 * n + u], pre[3 * n + u]];
        cell_portable(&gates, &mut h[u..u + 1], &mut c[u..u + 1]);
    }
}

/// 4 lanes of an interpolated table look-up (the NEON twin of `activation::interpolate`):
/// `x` holds Q3.12 values sign-extended to i32.
///
/// # Safety
/// NEON must be available; `table` has `2^segment_bits + 1` entries; every lane of `x` is in
/// the int16 range.
#[cfg(target_arch = "aarch64")]
#[target_feature(enable = "neon")]
#[inline]
unsafe fn lut_neon<const N: usize>(
    table: &[i16; N],
    segment_bits: u32,
    x: core::arch::aarch64::int32x4_t,
) -> core::arch::aarch64::int32x4_t {
    use core::arch::aarch64::*;
    let frac_bits = 16 - segment_bits as i32;
    let u = vreinterpretq_u32_s32(vaddq_s32(x, vdupq_n_s32(32768)));
    let k = vshlq_u32(u, vdupq_n_s32(-frac_bits));
    let frac = vreinterpretq_s32_u32(vandq_u32(u, vdupq_n_u32((1 << frac_bits) - 1)));
    // No gather: one 4-byte load per lane fetches both knots T[k] (low half) and T[k+1].
    let mut index = [0u32; 4];
    // SAFETY: `index` holds 4 lanes.
    unsafe { vst1q_u32(index.as_mut_ptr(), k) };
    // SAFETY: k ≤ 2^segment_bits − 1, so the 4 bytes at 2k are T[k], T[k+1], inside `table`;
    // the table is little-endian like the target.
    let knots = index.map(|k| unsafe {
        table
            .as_ptr()
            .add(k as usize)
            .cast::<i32>()
            .read_unaligned()
    });
    // SAFETY: `knots` holds 4 lanes.
    let knots = unsafe { vld1q_s32(knots.as_ptr()) };
    let y0 = vshrq_n_s32::<16>(vshlq_n_s32::<16>(knots));
    let y1 = vshrq_n_s32::<16>(knots);
    // |y1 − y0| < 2^16 and frac < 2^7: no overflow; arithmetic shift (floor) as in the scalar.
    let d = vmlaq_s32(vdupq_n_s32(1 << (frac_bits - 1)), vsubq_s32(y1, y0), frac);
    vaddq_s32(y0, vshlq_s32(d, vdupq_n_s32(-frac_bits)))
}

/// `round_shift` on 4 i32 lanes (any i32: the magnitude is taken as u32 and `urshr` rounds
/// without overflow).
#[cfg(target_arch = "aarch64")]
#[target_feature(enable = "neon")]
#[inline]
fn round_shift_s32<const SHIFT: i32>(
    x: core::arch::aarch64::int32x4_t,
) -> core::arch::aarch64::int32x4_t {
    use core::arch::aarch64::*;
    let sign = vshrq_n_s32::<31>(x);
    let magnitude = vreinterpretq_u32_s32(vabsq_s32(x));
    let q = vreinterpretq_s32_u32(vrshrq_n_u32::<SHIFT>(magnitude));
    vsubq_s32(veorq_s32(q, sign), sign)
}

/// `round_shift` on 2 i64 lanes (|x| < 2^62).
#[cfg(target_arch = "aarch64")]
#[target_feature(enable = "neon")]
#[inline]
fn round_shift_s64<const SHIFT: i32>(
    x: core::arch::aarch64::int64x2_t,
) -> core::arch::aarch64::int64x2_t {
    use core::arch::aarch64::*;
    let sign = vshrq_n_s64::<63>(x);
    let magnitude = vreinterpretq_u64_s64(vabsq_s64(x));
    let q = vreinterpretq_s64_u64(vrshrq_n_u64::<SHIFT>(magnitude));
    vsubq_s64(veorq_s64(q, sign), sign)
}

/// # Safety
/// NEON must be available; sizes as asserted in [`Kernel::cell_update`].
#[cfg(target_arch = "aarch64")]
#[target_feature(enable = "neon")]
unsafe fn cell_neon(pre: &[i16], h: &mut [i16], c: &mut [i32]) {
    use crate::activation::{SIGMOID_SEGMENT_BITS, SIGMOID_TABLE, TANH_SEGMENT_BITS, TANH_TABLE};
    use crate::fixed::{CELL_FRAC_BITS, PREACTIVATION_FRAC_BITS};
    use core::arch::aarch64::*;
    // The shifts below are the formats' (see `Kernel::cell_update`).
    const _: () =
        assert!(30 - CELL_FRAC_BITS == 10 && CELL_FRAC_BITS - PREACTIVATION_FRAC_BITS == 8);
    let n = h.len();
    let full = n / 4 * 4;
    for u in (0..full).step_by(4) {
        // SAFETY (loads and stores below): u + 4 ≤ n, pre has 4n entries, c and h n.
        let load = |gate: usize| unsafe { vmovl_s16(vld1_s16(pre.as_ptr().add(gate * n + u))) };
        // SAFETY: the tables have 2^bits + 1 entries; the pre-activations are int16.
        let (i, f, g, o) = unsafe {
            (
                lut_neon(&SIGMOID_TABLE, SIGMOID_SEGMENT_BITS, load(0)),
                lut_neon(&SIGMOID_TABLE, SIGMOID_SEGMENT_BITS, load(1)),
                lut_neon(&TANH_TABLE, TANH_SEGMENT_BITS, load(2)),
                lut_neon(&SIGMOID_TABLE, SIGMOID_SEGMENT_BITS, load(3)),
            )
        };
        let cv = unsafe { vld1q_s32(c.as_ptr().add(u)) };
        // f·c in i64 (|·| < 2^46), i·g in i32 (|·| < 2^30).
        let fc_lo = round_shift_s64::<15>(vmull_s32(vget_low_s32(f), vget_low_s32(cv)));
        let fc_hi = round_shift_s64::<15>(vmull_high_s32(f, cv));
        let ig = round_shift_s32::<10>(vmulq_s32(i, g));
        let lo = vaddw_s32(fc_lo, vget_low_s32(ig));
        let hi = vaddw_high_s32(fc_hi, ig);
        // sat32 (symmetric): saturating narrows clamp to [−2^31, 2^31 − 1], then −2^31 is
        // raised to −(2^31 − 1).
        let c_new = vmaxq_s32(
            vcombine_s32(vqmovn_s64(lo), vqmovn_s64(hi)),
            vdupq_n_s32(-i32::MAX),
        );
        unsafe { vst1q_s32(c.as_mut_ptr().add(u), c_new) };
        // tanh(c): Q11.20 → Q3.12, saturated to int16.
        let c_pre = vmovl_s16(vqmovn_s32(round_shift_s32::<8>(c_new)));
        // SAFETY: the table has 2^bits + 1 entries; c_pre is int16.
        let t = unsafe { lut_neon(&TANH_TABLE, TANH_SEGMENT_BITS, c_pre) };
        // |o·t| < 2^30, so h is in the int16 range: the narrow is exact.
        let hv = round_shift_s32::<15>(vmulq_s32(o, t));
        unsafe { vst1_s16(h.as_mut_ptr().add(u), vmovn_s32(hv)) };
    }
    // The tail (hidden not a multiple of 4) on the portable path: gather its gate slices.
    for u in full..n {
        let gates = [pre[u], pre[n + u], pre[2 * n + u], pre[3 * n + u]];
        cell_portable(&gates, &mut h[u..u + 1], &mut c[u..u + 1]);
    }
}

/// Bytes of one (row block, column pair) chunk: `ROW_BLOCK` rows × 2 int16.
const CHUNK_BYTES: usize = ROW_BLOCK * 2 * 2;

/// Rows per accumulator group in the portable kernel: 32 int32 sums fill 8 SSE2/NEON
/// registers (measured on x86-64: 8 rows let LLVM vectorise the wrong loop, 64 spill).
const GROUP: usize = 32;

fn matvec_portable(weights: &[u8], v: &[i16], acc: &mut [i32]) {
    let block_bytes = CHUNK_BYTES * (v.len() / 2);
    for (block_acc, block_w) in acc
        .chunks_exact_mut(ROW_BLOCK)
        .zip(weights.chunks_exact(block_bytes))
    {
        // GROUP rows at a time over all column pairs: the sums stay in registers and the
        // inner body (GROUP rows' weight pairs against one input pair) is the pmaddwd / smlal
        // shape LLVM vectorises.
        for (group, out) in block_acc.chunks_exact_mut(GROUP).enumerate() {
            let mut sums = [0i32; GROUP];
            for (pair, chunk) in v.chunks_exact(2).zip(block_w.chunks_exact(CHUNK_BYTES)) {
                let (v0, v1) = (pair[0] as i32, pair[1] as i32);
                let w: &[u8; 4 * GROUP] = chunk[4 * GROUP * group..4 * GROUP * (group + 1)]
                    .try_into()
                    .expect("a group is 4·GROUP bytes");
                for (r, sum) in sums.iter_mut().enumerate() {
                    let w0 = i16::from_le_bytes([w[4 * r], w[4 * r + 1]]) as i32;
                    let w1 = i16::from_le_bytes([w[4 * r + 2], w[4 * r + 3]]) as i32;
                    // Bounded by MAX_ROW_ABS_SUM · 32768 < 2^31 (see there).
                    *sum += w0 * v0 + w1 * v1;
                }
            }
            out.copy_from_slice(&sums);
        }
    }
}

/// # Safety
/// AVX2 must be available; `weights.len() == 2·acc.len()·v.len()`, `acc.len()` a multiple of
/// `ROW_BLOCK` and `v.len()` even.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn matvec_avx2(weights: &[u8], v: &[i16], acc: &mut [i32]) {
    use core::arch::x86_64::*;
    const VECS: usize = ROW_BLOCK / 8;
    let pairs = v.len() / 2;
    let block_bytes = CHUNK_BYTES * pairs;
    for (block, block_acc) in acc.chunks_exact_mut(ROW_BLOCK).enumerate() {
        let mut sums = [_mm256_setzero_si256(); VECS];
        // SAFETY: the block lies inside `weights` (size precondition).
        let mut chunk = unsafe { weights.as_ptr().add(block * block_bytes) };
        for pair in v.chunks_exact(2) {
            // (v[2p], v[2p+1]) in every 32-bit lane: one vpbroadcastd.
            let bits = (pair[0] as u16 as u32) | ((pair[1] as u16 as u32) << 16);
            let x = _mm256_set1_epi32(bits as i32);
            for (k, sum) in sums.iter_mut().enumerate() {
                // SAFETY: chunk + 32k .. +32 lies inside this (block, pair) chunk; unaligned
                // load.
                let w = unsafe { _mm256_loadu_si256(chunk.add(32 * k).cast()) };
                // 8 lanes = 8 rows: w0·v0 + w1·v1 each, no horizontal sums.
                *sum = _mm256_add_epi32(*sum, _mm256_madd_epi16(w, x));
            }
            // SAFETY: stays within (or one past) the block.
            chunk = unsafe { chunk.add(CHUNK_BYTES) };
        }
        for (k, sum) in sums.iter().enumerate() {
            // SAFETY: block_acc has ROW_BLOCK = 8·VECS entries; unaligned store.
            unsafe { _mm256_storeu_si256(block_acc.as_mut_ptr().add(8 * k).cast(), *sum) };
        }
    }
}

/// Rows per accumulator group in the NEON kernel: 32 rows = 16 int32x4 accumulators (of the
/// 32 vector registers), each holding 2 rows' two partial sums.
#[cfg(target_arch = "aarch64")]
const NEON_GROUP: usize = 32;

/// # Safety
/// NEON must be available; `weights.len() == 2·acc.len()·v.len()`, `acc.len()` a multiple of
/// `ROW_BLOCK` and `v.len()` even.
// Never inlined, like `requantise_neon`.
#[cfg(target_arch = "aarch64")]
#[target_feature(enable = "neon")]
#[inline(never)]
unsafe fn matvec_neon(weights: &[u8], v: &[i16], acc: &mut [i32]) {
    use core::arch::aarch64::*;
    const SUMS: usize = NEON_GROUP / 2;
    const _: () = assert!(ROW_BLOCK.is_multiple_of(NEON_GROUP));
    let block_bytes = CHUNK_BYTES * (v.len() / 2);
    for (block, block_acc) in acc.chunks_exact_mut(ROW_BLOCK).enumerate() {
        for (group, out) in block_acc.chunks_exact_mut(NEON_GROUP).enumerate() {
            // sums[j] = [Σ w0·v0, Σ w1·v1] of row 2j, then of row 2j+1, over the pairs: added
            // pairwise at the end. Each partial sum is a subset of the row's terms, so it
            // obeys the MAX_ROW_ABS_SUM bound.
            let mut sums = [vdupq_n_s32(0); SUMS];
            // SAFETY: the group lies inside the block, the block inside `weights`.
            let mut chunk = unsafe {
                weights
                    .as_ptr()
                    .add(block * block_bytes + group * 4 * NEON_GROUP)
            };
            for pair in v.chunks_exact(2) {
                // (v[2p], v[2p+1]) twice: one `ld1r`.
                let bits = (pair[0] as u16 as u32) | ((pair[1] as u16 as u32) << 16);
                let x = vreinterpret_s16_u32(vdup_n_u32(bits));
                for (j, sum) in sums.iter_mut().enumerate() {
                    // SAFETY: 8 bytes (2 rows × 2 int16) at 8j inside this group's part of the
                    // (block, pair) chunk. 64-bit loads (paired into `ldp d, d`) feed `smlal`
                    // directly (with 128-bit loads and `smlal2`, LLVM narrowed the broadcast to
                    // 64 bits and split every load with an `ext`).
                    let w = unsafe { vld1_s16(chunk.add(8 * j).cast()) };
                    *sum = vmlal_s16(*sum, w, x);
                }
                // SAFETY: stays within (or one past) the weights.
                chunk = unsafe { chunk.add(CHUNK_BYTES) };
            }
            for (k, pairs) in sums.chunks_exact(2).enumerate() {
                // [r0 w0v0, r0 w1v1, r1 …] + [r2 …, r3 …] pairwise → rows 4k..4k+4.
                let rows = vpaddq_s32(pairs[0], pairs[1]);
                // SAFETY: out has NEON_GROUP = 2·SUMS entries.
                unsafe { vst1q_s32(out.as_mut_ptr().add(4 * k), rows) };
            }
        }
    }
}
