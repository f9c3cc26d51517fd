//! The int16 matrix-vector kernels: `acc[r] = Σ_j W[r][j] · v[j]` in int32, over the blocked,
//! pair-interleaved layout documented on [`pushsense_shared::weight_table::Weights`].
//!
//! Every kernel computes exactly the same integers (int32 addition is associative and
//! [`crate::fixed::MAX_ROW_ABS_SUM`] rules out overflow in any order), so the SIMD kernels are
//! tested bit for bit against [`Kernel::Portable`].
//!
//! Dispatch: a [`Kernel`] value is chosen once, at construction. A SIMD variant holds a token
//! that can only be made when the CPU feature is known to be present: [`Kernel::detect`]
//! (feature `std`, runtime CPU detection), or [`Avx2::from_target_features`] when the crate is
//! compiled with `-C target-feature=+avx2`, or the `unsafe` [`Avx2::new_unchecked`]. An
//! aarch64 NEON kernel (a later issue) slots in as one more variant with the same signature.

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

/// Which matrix-vector implementation an estimator uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// Plain Rust, any target: the reference.
    Portable,
    /// AVX2 `vpmaddwd` kernel (x86-64).
    #[cfg(target_arch = "x86_64")]
    Avx2(Avx2),
}

impl Kernel {
    /// The fastest kernel the running CPU supports.
    #[cfg(feature = "std")]
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if let Some(token) = Avx2::detect() {
            return Kernel::Avx2(token);
        }
        Kernel::Portable
    }

    /// The fastest kernel the compile-time target features allow (no run-time detection).
    pub const fn from_target_features() -> Self {
        #[cfg(target_arch = "x86_64")]
        if let Some(token) = Avx2::from_target_features() {
            return Kernel::Avx2(token);
        }
        Kernel::Portable
    }

    /// A short name for logs and benchmarks.
    pub const fn name(self) -> &'static str {
        match self {
            Kernel::Portable => "portable",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2(_) => "avx2",
        }
    }

    /// `acc[r] = Σ_j W[r][j]·v[j]` for `r < acc.len()`, with `W` the blocked weights of
    /// `acc.len()` rows (a multiple of [`ROW_BLOCK`]) by `v.len()` columns (even).
    /// `weights.len()` must be `2 · acc.len() · v.len()` bytes, and every row's Σ|w| must be at
    /// most [`crate::fixed::MAX_ROW_ABS_SUM`] (the model loader checks both).
    #[inline]
    pub fn matvec(self, weights: &[u8], v: &[i16], acc: &mut [i32]) {
        debug_assert_eq!(acc.len() % ROW_BLOCK, 0);
        debug_assert_eq!(v.len() % 2, 0);
        assert_eq!(weights.len(), 2 * acc.len() * v.len(), "weight blob size");
        match self {
            Kernel::Portable => matvec_portable(weights, v, acc),
            // SAFETY: the token proves AVX2 is available; sizes were asserted above.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2(_) => unsafe { matvec_avx2(weights, v, acc) },
        }
    }
}

/// Bytes of one (row block, column pair) chunk: `ROW_BLOCK` rows × 2 int16.
const CHUNK_BYTES: usize = ROW_BLOCK * 2 * 2;

/// Rows per accumulator group in the portable kernel: 8 int32 sums stay in registers.
const GROUP: usize = 8;

fn matvec_portable(weights: &[u8], v: &[i16], acc: &mut [i32]) {
    let block_bytes = CHUNK_BYTES * (v.len() / 2);
    for (block_acc, block_w) in acc
        .chunks_exact_mut(ROW_BLOCK)
        .zip(weights.chunks_exact(block_bytes))
    {
        // 8 rows at a time over all column pairs: the sums stay in registers and the inner
        // body (32 bytes of weights against one input pair) is the pmaddwd / smlal shape
        // LLVM vectorises.
        for (group, out) in block_acc.chunks_exact_mut(GROUP).enumerate() {
            let mut sums = [0i32; GROUP];
            for (pair, chunk) in v.chunks_exact(2).zip(block_w.chunks_exact(CHUNK_BYTES)) {
                let (v0, v1) = (pair[0] as i32, pair[1] as i32);
                let w: &[u8; 4 * GROUP] = chunk[4 * GROUP * group..4 * GROUP * (group + 1)]
                    .try_into()
                    .expect("a group is 32 bytes");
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
