//! The NEON kernels (aarch64): `smlal` matrix-vector product, `smull` requantisation with
//! rounding shifts and saturating narrows, and the cell update; the same integers as the
//! portable kernels.

use super::{CHUNK_BYTES, RowScales, portable};
use crate::fixed::ROW_BLOCK;

/// Proof that the running CPU supports NEON (Advanced SIMD).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Neon(());

// The kernel reads the table's little-endian blobs with plain vector loads.
const _: () = assert!(
    cfg!(target_endian = "little"),
    "the NEON kernel needs little-endian"
);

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

/// Rows per accumulator group in the NEON kernel: 32 rows = 16 int32x4 accumulators (of the
/// 32 vector registers), each holding 2 rows' two partial sums.
const NEON_GROUP: usize = 32;

/// # Safety
/// NEON must be available; `weights.len() == 2·acc.len()·v.len()`, `acc.len()` a multiple of
/// `ROW_BLOCK` and `v.len()` even.
// Never inlined, like `requantise`.
#[target_feature(enable = "neon")]
#[inline(never)]
pub(super) unsafe fn matvec(weights: &[u8], v: &[i16], acc: &mut [i32]) {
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

/// # Safety
/// NEON must be available; sizes as asserted in [`super::Kernel::requantise`].
// Never inlined: a symbol of its own whose disassembly `scripts/check-neon.sh` checks (one
// call per layer and step).
#[target_feature(enable = "neon")]
#[inline(never)]
pub(super) unsafe fn requantise(acc: &[i32], scales: RowScales<'_>, out: &mut [i16]) {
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
    portable::requantise(&acc[full..], tail, &mut out[full..]);
}

/// 4 lanes of an interpolated table look-up (the NEON twin of `activation::interpolate`):
/// `x` holds Q3.12 values sign-extended to i32.
///
/// # Safety
/// NEON must be available; `table` has `2^segment_bits + 1` entries; every lane of `x` is in
/// the int16 range.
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
/// NEON must be available; sizes as asserted in [`super::Kernel::cell_update`].
#[target_feature(enable = "neon")]
pub(super) unsafe fn cell_update(pre: &[i16], h: &mut [i16], c: &mut [i32]) {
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
        portable::cell_update(&gates, &mut h[u..u + 1], &mut c[u..u + 1]);
    }
}
