//! Every SIMD kernel gives exactly the portable kernel's integers.

mod common;

use common::*;
use proptest::prelude::*;
use pushsense_core::fixed::{MAX_ROW_ABS_SUM, ROW_BLOCK};
use pushsense_core::kernel::RowScales;
use pushsense_core::{Estimator, Kernel, Model};

/// The kernels to check against the portable one: AVX2 on x86-64 (CI runs on an AVX2
/// machine), NEON on aarch64 (every aarch64 Linux CPU; CI runs it under qemu). A missing
/// kernel fails the test instead of skipping it silently.
fn simd_kernels() -> Vec<Kernel> {
    let k = Kernel::detect();
    #[cfg(target_arch = "x86_64")]
    let expected = "avx2";
    #[cfg(target_arch = "aarch64")]
    let expected = "neon";
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    let expected = "portable";
    assert_eq!(
        k.name(),
        expected,
        "{expected} not detected: the SIMD kernel cannot be checked"
    );
    if k == Kernel::Portable {
        vec![]
    } else {
        vec![k]
    }
}

#[test]
fn worst_case_rows_accumulate_exactly() {
    // Rows at the bound with −32768 weights against ±32768 inputs: |acc| = 65,000 · 32,768.
    let cols = 4;
    let rows = ROW_BLOCK;
    // Even rows: the most negative weights; odd rows: the most positive.
    let even = [-32768i16, -32232, 0, 0];
    let odd = [32767i16, 32233, 0, 0];
    for row in [even, odd] {
        assert_eq!(
            row.iter().map(|w| w.unsigned_abs() as u32).sum::<u32>(),
            MAX_ROW_ABS_SUM
        );
    }
    let mut weights = vec![];
    for pair in 0..cols / 2 {
        for r in 0..rows {
            let row = if r % 2 == 0 { even } else { odd };
            for k in 0..2 {
                weights.extend(row[2 * pair + k].to_le_bytes());
            }
        }
    }
    let v = [i16::MIN, i16::MIN, 5, -7];
    // Even rows: (−32768 − 32232)·(−32768) = +65,000·32,768; odd rows the negative.
    let expected = MAX_ROW_ABS_SUM as i64 * 32768;
    for kernel in std::iter::once(Kernel::Portable).chain(simd_kernels()) {
        let mut acc = vec![0i32; rows];
        kernel.matvec(&weights, &v, &mut acc);
        for (r, &a) in acc.iter().enumerate() {
            let e = if r % 2 == 0 { expected } else { -expected };
            assert_eq!(a as i64, e, "{} row {r}", kernel.name());
        }
    }
}

const ACC_MAX: i32 = (MAX_ROW_ABS_SUM as i64 * 32768) as i32;

proptest! {
    #![proptest_config(ProptestConfig { cases: 40, ..ProptestConfig::default() })]

    #[test]
    fn simd_cell_update_equals_portable(
        units in proptest::collection::vec((
            proptest::array::uniform4(prop_oneof![Just(i16::MIN), Just(i16::MAX), any::<i16>()]),
            prop_oneof![Just(i32::MAX), Just(-i32::MAX), Just(0), -i32::MAX..=i32::MAX],
        ), 1..40),
    ) {
        let n = units.len();
        let mut pre = vec![0i16; 4 * n];
        for (u, (gates, _)) in units.iter().enumerate() {
            for (g, &p) in gates.iter().enumerate() {
                pre[g * n + u] = p;
            }
        }
        let c0: Vec<i32> = units.iter().map(|u| u.1).collect();
        let (mut h, mut c) = (vec![0i16; n], c0.clone());
        Kernel::Portable.cell_update(&pre, &mut h, &mut c);
        for kernel in simd_kernels() {
            let (mut hs, mut cs) = (vec![0i16; n], c0.clone());
            kernel.cell_update(&pre, &mut hs, &mut cs);
            prop_assert_eq!(&hs, &h, "{} h", kernel.name());
            prop_assert_eq!(&cs, &c, "{} c", kernel.name());
        }
    }

    #[test]
    fn simd_requantisation_equals_portable(
        rows in proptest::collection::vec((
            prop_oneof![Just(ACC_MAX), Just(-ACC_MAX), Just(0), -ACC_MAX..=ACC_MAX],
            prop_oneof![Just(1i32 << 30), Just(i32::MAX), (1i32 << 30)..=i32::MAX],
            prop_oneof![Just(31u8), Just(62u8), 31u8..=62],
            prop_oneof![Just(i32::MIN), Just(i32::MAX), any::<i32>(), -100_000i32..100_000],
        ), 1..90),
    ) {
        let acc: Vec<i32> = rows.iter().map(|r| r.0).collect();
        let multipliers: Vec<u8> = rows.iter().flat_map(|r| r.1.to_le_bytes()).collect();
        let shifts: Vec<u8> = rows.iter().map(|r| r.2).collect();
        let biases: Vec<u8> = rows.iter().flat_map(|r| r.3.to_le_bytes()).collect();
        let scales = RowScales { multipliers: &multipliers, shifts: &shifts, biases: &biases };
        let mut expected = vec![0i16; rows.len()];
        Kernel::Portable.requantise(&acc, scales, &mut expected);
        for kernel in simd_kernels() {
            let mut out = vec![0i16; rows.len()];
            kernel.requantise(&acc, scales, &mut out);
            prop_assert_eq!(&out, &expected, "{}", kernel.name());
        }
    }

    #[test]
    fn simd_equals_portable_bit_for_bit(
        layers in 1usize..=3,
        hidden in 1usize..=160,
        inputs in 1usize..=8,
        outputs in 1usize..=3,
        seed in any::<u64>(),
        crafted in any::<bool>(),
    ) {
        let bytes = if crafted {
            crafted_table(layers, hidden, inputs, outputs, seed)
        } else {
            table(&random_shape_model(layers, hidden, inputs, outputs, seed, 2.0))
        };
        let m = Model::from_bytes(&bytes).unwrap();
        let seq = z_sequence(40, inputs, 7.0, seed);
        for kernel in simd_kernels() {
            let (mut p, mut s) = (Estimator::new(m, Kernel::Portable), Estimator::new(m, kernel));
            for (t, x) in seq.iter().enumerate() {
                prop_assert_eq!(p.push(x), s.push(x), "sample {}", t);
            }
            for l in 0..layers {
                prop_assert_eq!(p.hidden_state(l), s.hidden_state(l));
                prop_assert_eq!(p.cell_state(l), s.cell_state(l));
            }
        }
    }
}
