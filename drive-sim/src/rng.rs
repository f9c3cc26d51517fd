//! The dataset RNG: fixed, documented algorithms so a dataset is reproducible from its seed
//! whatever the crate versions (library RNGs such as rand's `StdRng` may change between
//! releases).
//!
//! * Run seeds: `run_seed(seed, index) = mix64(mix64(seed) ^ (index + 1)·0x9E3779B97F4A7C15)`,
//!   with `mix64` the SplitMix64 finaliser.
//! * Per-run stream: xoshiro256++ (Blackman & Vigna), its 256-bit state filled by SplitMix64
//!   from the run seed.
//! * Uniform `[0, 1)`: the top 53 bits of a draw times 2⁻⁵³.
//! * Gaussian: the Ziggurat method of Marsaglia & Tsang (2000), 128 layers, `RNOR` with a
//!   signed 32-bit draw (the high 32 bits of a xoshiro output) and its tail/wedge fix-ups; the
//!   fix-up uniforms are further draws. Tables and fix-ups use the platform's `exp` and `ln`,
//!   so bit-identical results across different libm implementations are not guaranteed; on
//!   one machine (and build) they are.

use pushsense_shared::rng::{GOLDEN_GAMMA, SplitMix64, mix64};

/// The seed of run `index` of a family seeded with `seed`.
pub fn run_seed(seed: u64, index: u64) -> u64 {
    mix64(mix64(seed) ^ index.wrapping_add(1).wrapping_mul(GOLDEN_GAMMA))
}

/// xoshiro256++ generator.
#[derive(Debug, Clone)]
pub struct DatasetRng {
    s: [u64; 4],
    zig: &'static Ziggurat,
}

/// Marsaglia–Tsang normal Ziggurat tables (128 layers).
#[derive(Debug)]
struct Ziggurat {
    k: [u32; 128],
    w: [f64; 128],
    f: [f64; 128],
}

/// The rightmost layer's x of the 128-layer normal Ziggurat.
const ZIG_R: f64 = 3.442_619_855_899;

impl Ziggurat {
    fn get() -> &'static Self {
        static TABLES: std::sync::OnceLock<Ziggurat> = std::sync::OnceLock::new();
        TABLES.get_or_init(|| {
            // Marsaglia & Tsang (2000), `zigset` for RNOR.
            let m1 = 2_147_483_648.0;
            let v = 9.912_563_035_262_17e-3;
            let mut d: f64 = ZIG_R;
            let mut t = d;
            let q = v / (-0.5 * d * d).exp();
            let mut z = Ziggurat {
                k: [0; 128],
                w: [0.0; 128],
                f: [0.0; 128],
            };
            z.k[0] = ((d / q) * m1) as u32;
            z.k[1] = 0;
            z.w[0] = q / m1;
            z.w[127] = d / m1;
            z.f[0] = 1.0;
            z.f[127] = (-0.5 * d * d).exp();
            for i in (1..=126).rev() {
                d = (-2.0 * (v / d + (-0.5 * d * d).exp()).ln()).sqrt();
                z.k[i + 1] = ((d / t) * m1) as u32;
                t = d;
                z.f[i] = (-0.5 * d * d).exp();
                z.w[i] = d / m1;
            }
            z
        })
    }
}

impl DatasetRng {
    /// Seeds the state with four SplitMix64 outputs of `seed`.
    pub fn new(seed: u64) -> Self {
        let mut split = SplitMix64::new(seed);
        Self {
            s: core::array::from_fn(|_| split.next_u64()),
            zig: Ziggurat::get(),
        }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Ziggurat, Marsaglia & Tsang's `RNOR`).
    pub fn gaussian(&mut self) -> f64 {
        let z = self.zig;
        loop {
            let hz = (self.next_u64() >> 32) as u32 as i32;
            let iz = (hz & 127) as usize;
            let x = f64::from(hz) * z.w[iz];
            if hz.unsigned_abs() < z.k[iz] {
                return x; // inside the layer's rectangle: the fast path (~99 %)
            }
            if iz == 0 {
                // The tail beyond R.
                loop {
                    let x = -(1.0 - self.uniform()).ln() / ZIG_R;
                    let y = -(1.0 - self.uniform()).ln();
                    if y + y >= x * x {
                        return if hz > 0 { ZIG_R + x } else { -ZIG_R - x };
                    }
                }
            }
            // The wedge: accept under the density, else draw again.
            if z.f[iz] + self.uniform() * (z.f[iz - 1] - z.f[iz]) < (-0.5 * x * x).exp() {
                return x;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xoshiro_matches_the_reference_sequence() {
        // Reference: xoshiro256plusplus.c with s = {1, 2, 3, 4}.
        let mut r = DatasetRng {
            s: [1, 2, 3, 4],
            zig: Ziggurat::get(),
        };
        let expected = [41943041u64, 58720359, 3588806011781223, 3591011842654386];
        for e in expected {
            assert_eq!(r.next_u64(), e);
        }
    }

    #[test]
    fn run_seeds_differ_and_gaussians_are_standard() {
        assert_ne!(run_seed(7, 0), run_seed(7, 1));
        assert_ne!(run_seed(7, 0), run_seed(8, 0));
        let mut r = DatasetRng::new(run_seed(7, 3));
        let n = 1_000_000;
        let (mut sum, mut sq, mut quad, mut beyond3, mut beyond1) = (0.0, 0.0, 0.0, 0, 0);
        for _ in 0..n {
            let g = r.gaussian();
            sum += g;
            sq += g * g;
            quad += g * g * g * g;
            beyond3 += usize::from(g.abs() > 3.0);
            beyond1 += usize::from(g.abs() > 1.0);
        }
        let n = n as f64;
        let mean = sum / n;
        let var = sq / n - mean * mean;
        let kurtosis = quad / n / (var * var);
        assert!(mean.abs() < 0.005, "mean {mean}");
        assert!((var - 1.0).abs() < 0.01, "var {var}");
        assert!((kurtosis - 3.0).abs() < 0.05, "kurtosis {kurtosis}");
        // P(|g| > 1) = 0.3173, P(|g| > 3) = 0.0027 for a standard normal.
        assert!((beyond1 as f64 / n - 0.3173).abs() < 0.002, "{beyond1}");
        assert!((beyond3 as f64 / n - 0.0027).abs() < 0.0003, "{beyond3}");
    }
}
