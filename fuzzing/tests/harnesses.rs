//! Every fuzz harness over its seeds and deterministic mutations of them (bit flips, byte
//! swaps, cuts, splices, and in text the numbers replaced by NaN, infinities, huge or negative
//! values): the same code libFuzzer runs in `fuzz/`, here bounded so `cargo test` stays quick.
//! `PUSHSENSE_FUZZ_MUTATIONS` (default 2000) sets the mutations per harness.

use std::path::Path;

use pushsense_fuzzing::{HARNESSES, seeds};
use pushsense_shared::rng::SplitMix64;

const TEXT_VALUES: [&str; 10] = [
    "nan",
    "inf",
    "-inf",
    "1e309",
    "-1",
    "0",
    "1e30",
    "18446744073709551616",
    "\"x\"",
    "[]",
];

/// One mutation of `input` (with `other`, another seed, for splices).
fn mutate(input: &[u8], other: &[u8], rng: &mut SplitMix64) -> Vec<u8> {
    let mut v = input.to_vec();
    for _ in 0..1 + rng.below(4) {
        let n = v.len().max(1);
        match rng.below(8) {
            0 if !v.is_empty() => {
                let i = rng.below(n);
                v[i] ^= 1 << rng.below(8);
            }
            1 if !v.is_empty() => {
                let i = rng.below(n);
                v[i] = rng.next_u64() as u8;
            }
            2 => v.truncate(rng.below(n + 1)),
            3 if !v.is_empty() => {
                let (a, b) = (rng.below(n), rng.below(n));
                let (a, b) = (a.min(b), a.max(b));
                v.drain(a..b);
            }
            4 => {
                let at = rng.below(v.len() + 1);
                let from = rng.below(other.len() + 1);
                let to = (from + rng.below(64)).min(other.len());
                v.splice(at..at, other[from..to].iter().copied());
            }
            5 => {
                // Replace a run of digits (a number in text) by an extreme value.
                let digits: Vec<usize> = (0..v.len()).filter(|&i| v[i].is_ascii_digit()).collect();
                if let Some(&start) = digits.get(rng.below(digits.len().max(1))) {
                    let end = (start..v.len())
                        .find(|&i| !(v[i].is_ascii_digit() || v[i] == b'.'))
                        .unwrap_or(v.len());
                    let value = TEXT_VALUES[rng.below(TEXT_VALUES.len())];
                    v.splice(start..end, value.bytes());
                }
            }
            6 if v.len() >= 4 => {
                // An aligned 32-bit field set to an extreme value (binary tables).
                let i = rng.below(v.len() / 4) * 4;
                let x = [0u32, u32::MAX, 0x7fc0_0000, 0x7f80_0000, 0x8000_0000][rng.below(5)];
                v[i..i + 4].copy_from_slice(&x.to_le_bytes());
            }
            _ => {
                let at = rng.below(v.len() + 1);
                v.insert(at, rng.next_u64() as u8);
            }
        }
    }
    v
}

#[test]
fn every_harness_survives_its_seeds_and_their_mutations() {
    let mutations: usize = std::env::var("PUSHSENSE_FUZZ_MUTATIONS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2000);
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for (name, harness) in HARNESSES {
        let seeds = seeds(name, &root);
        assert!(!seeds.is_empty(), "{name} has seeds");
        for s in &seeds {
            harness(s);
        }
        let mut rng = SplitMix64::new(0x5eed ^ name.len() as u64);
        for k in 0..mutations {
            let input = &seeds[k % seeds.len()];
            let other = &seeds[rng.below(seeds.len())];
            let m = mutate(input, other, &mut rng);
            let outcome = std::panic::catch_unwind(|| harness(&m));
            assert!(
                outcome.is_ok(),
                "{name}: mutation {k} panicked; input (hex): {}",
                m.iter().map(|b| format!("{b:02x}")).collect::<String>()
            );
        }
    }
}

#[test]
fn harnesses_accept_the_empty_input_and_garbage() {
    let mut rng = SplitMix64::new(7);
    for (_, harness) in HARNESSES {
        harness(&[]);
        let garbage: Vec<u8> = (0..512).map(|_| rng.next_u64() as u8).collect();
        harness(&garbage);
    }
}

/// Every input a fuzzer once crashed on (`regressions/<target>-<hash>.bin`, see README "Found
/// and fixed") runs clean through its harness.
#[test]
fn every_saved_crash_input_is_handled() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("regressions");
    let mut ran = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let target = name.split('-').next().unwrap();
        let (_, harness) = HARNESSES
            .iter()
            .find(|(n, _)| *n == target)
            .unwrap_or_else(|| panic!("{name}: no harness '{target}'"));
        harness(&std::fs::read(&path).unwrap());
        ran += 1;
    }
    assert!(ran >= 1, "the saved inputs are there");
}
