//! The dataset RNG: fixed, documented algorithms so a dataset is reproducible from its seed
//! whatever the crate versions (library RNGs such as rand's `StdRng` may change between
//! releases).
//!
//! * Run seeds: `run_seed(seed, index) = mix64(mix64(seed) ^ (index + 1)·0x9E3779B97F4A7C15)`,
//!   with `mix64` the SplitMix64 finaliser.
//! * Per-run stream: xoshiro256++ (Blackman & Vigna), its 256-bit state filled by SplitMix64
//!   from the run seed.
//! * Uniform `[0, 1)`: the top 53 bits of a draw times 2⁻⁵³.
//! * Gaussian: Box–Muller, one normal per two uniforms (`sqrt(-2 ln u1) · cos(2π u2)` with
//!   `u1` in `(0, 1]`). It uses the platform's `ln`, `cos` and `sqrt`, so bit-identical results
//!   across different libm implementations are not guaranteed; on one machine they are.

const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// The SplitMix64 output function (a bijective 64-bit mixer).
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of run `index` of a family seeded with `seed`.
pub fn run_seed(seed: u64, index: u64) -> u64 {
    mix64(mix64(seed) ^ index.wrapping_add(1).wrapping_mul(GOLDEN))
}

/// xoshiro256++ generator.
#[derive(Debug, Clone)]
pub struct DatasetRng {
    s: [u64; 4],
}

impl DatasetRng {
    /// Seeds the state with four SplitMix64 outputs of `seed`.
    pub fn new(seed: u64) -> Self {
        let mut x = seed;
        let mut next = || {
            x = x.wrapping_add(GOLDEN);
            mix64(x)
        };
        Self {
            s: [next(), next(), next(), next()],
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

    /// Standard normal (Box–Muller, cosine branch).
    pub fn gaussian(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xoshiro_matches_the_reference_sequence() {
        // Reference: xoshiro256plusplus.c with s = {1, 2, 3, 4}.
        let mut r = DatasetRng { s: [1, 2, 3, 4] };
        let expected = [41943041u64, 58720359, 3588806011781223, 3591011842654386];
        for e in expected {
            assert_eq!(r.next_u64(), e);
        }
    }

    #[test]
    fn splitmix_matches_the_reference() {
        // Reference: splitmix64.c seeded with 0: first output.
        assert_eq!(mix64(GOLDEN), 0xE220_A839_7B1D_CDAF);
    }

    #[test]
    fn run_seeds_differ_and_gaussians_are_standard() {
        assert_ne!(run_seed(7, 0), run_seed(7, 1));
        assert_ne!(run_seed(7, 0), run_seed(8, 0));
        let mut r = DatasetRng::new(run_seed(7, 3));
        let n = 200_000;
        let (mut sum, mut sq) = (0.0, 0.0);
        for _ in 0..n {
            let g = r.gaussian();
            sum += g;
            sq += g * g;
        }
        let mean = sum / n as f64;
        let var = sq / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.02, "var {var}");
    }
}
