//! The AVX2 kernels (x86-64): `vpmaddwd` matrix-vector product, 64-bit requantisation and a
//! gathered activation look-up; the same integers as the portable kernels.

use super::{CHUNK_BYTES, RowScales, portable};
use crate::fixed::ROW_BLOCK;

/// Proof that the running CPU supports AVX2.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Avx2(());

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

/// # Safety
/// AVX2 must be available; `weights.len() == 2·acc.len()·v.len()`, `acc.len()` a multiple of
/// `ROW_BLOCK` and `v.len()` even.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn matvec(weights: &[u8], v: &[i16], acc: &mut [i32]) {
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

/// # Safety
/// AVX2 must be available; sizes as asserted in [`super::Kernel::requantise`].
#[target_feature(enable = "avx2")]
pub(super) unsafe fn requantise(acc: &[i32], scales: RowScales<'_>, out: &mut [i16]) {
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
    portable::requantise(&acc[full..], tail, &mut out[full..]);
}

/// 8 lanes of an interpolated table look-up (the AVX2 twin of `activation::interpolate`):
/// `x` holds Q3.12 values sign-extended to i32; one gather fetches both knots T[k], T[k+1].
///
/// # Safety
/// AVX2 must be available; `table` has `2^segment_bits + 1` entries.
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
/// AVX2 must be available; sizes as asserted in [`super::Kernel::cell_update`].
#[target_feature(enable = "avx2")]
pub(super) unsafe fn cell_update(pre: &[i16], h: &mut [i16], c: &mut [i32]) {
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
        portable::cell_update(&gates, &mut h[u..u + 1], &mut c[u..u + 1]);
    }
}
