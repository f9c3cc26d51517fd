//! The portable kernels: plain Rust for any target, the reference every SIMD kernel is
//! tested against bit for bit.

use super::{CHUNK_BYTES, RowScales};
use crate::fixed::ROW_BLOCK;

/// Rows per accumulator group in the portable kernel: 32 int32 sums fill 8 SSE2/NEON
/// registers (measured on x86-64: 8 rows let LLVM vectorise the wrong loop, 64 spill).
const GROUP: usize = 32;

/// `acc = W·v` (see [`super::Kernel::matvec`]).
pub(super) fn matvec(weights: &[u8], v: &[i16], acc: &mut [i32]) {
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
                // A chunk holds ROW_BLOCK / GROUP whole groups.
                let w: &[u8; 4 * GROUP] = &chunk.as_chunks().0[group];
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

/// The requantisation (see [`super::Kernel::requantise`]).
pub(super) fn requantise(acc: &[i32], scales: RowScales<'_>, out: &mut [i16]) {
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

/// The cell update (see [`super::Kernel::cell_update`]).
pub(super) fn cell_update(pre: &[i16], h: &mut [i16], c: &mut [i32]) {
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
