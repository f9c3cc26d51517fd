//! Golden vectors: the same table and inputs give the same integers on every target. CI runs
//! this test on x86-64 and under qemu on aarch64 (`.ci/run`), each time with the portable
//! kernel and the target's SIMD kernel, against the same committed expectations.
//!
//! * `outputs_match_the_golden_checksum`: a crafted integer-only table (2 × 24) fed quantised
//!   inputs; outputs and hidden states reduced to a CRC.
//! * `default_model_reproduces_the_committed_outputs`: the shipped default model
//!   (`models/default.pstable`) on the committed input stream `tests/golden/default-inputs.csv`
//!   (drive-channel values of MotorSamples, f32) must give exactly the committed
//!   `tests/golden/default-outputs.csv` (flags, raw Q15.16 output, force in N), sample by
//!   sample.
//!
//! The fixtures are regenerated only for an intended change of the arithmetic or of the
//! default model, with `cargo xtask golden`; the outputs fixture names the checksum of the
//! model it was recorded with, and a different shipped model fails here until it is
//! regenerated.

mod common;

use std::path::{Path, PathBuf};

use common::*;
use pushsense_core::DEFAULT_MODEL;
use pushsense_core::{Estimate, Estimator, Kernel, MAX_INPUTS, Model, inputs_from_sample};
use pushsense_shared::weight_table::crc32;
use pushsense_shared::{MotorChannel, MotorSample};

/// The portable reference and, when the target has one, the SIMD kernel (CI machines have
/// AVX2 on x86-64; every aarch64 CPU has NEON).
fn kernels() -> Vec<Kernel> {
    let detected = Kernel::detect();
    if cfg!(any(target_arch = "x86_64", target_arch = "aarch64")) {
        assert_ne!(
            detected,
            Kernel::Portable,
            "no SIMD kernel detected: it cannot be checked against the golden vectors"
        );
    }
    let mut kernels = vec![Kernel::Portable];
    if detected != Kernel::Portable {
        kernels.push(detected);
    }
    kernels
}

#[test]
fn outputs_match_the_golden_checksum() {
    let bytes = crafted_table(2, 24, 2, 2, 0x5EED);
    let m = Model::from_bytes(&bytes).unwrap();
    for kernel in kernels() {
        let mut e = Estimator::new(m, kernel);
        let mut rng = Rng(42);
        let mut trace = Vec::new();
        for _ in 0..500 {
            // Moderate inputs (|x| < 4096) so the outputs are not all saturated.
            let x = [
                (rng.next_u64() % 8192) as i16 - 4096,
                (rng.next_u64() % 8192) as i16 - 4096,
            ];
            for r in &e.step_quantised(&x)[..2] {
                trace.extend(r.to_le_bytes());
            }
            for h in e.hidden_state(1) {
                trace.extend(h.to_le_bytes());
            }
        }
        let distinct = trace
            .chunks(4)
            .collect::<std::collections::HashSet<_>>()
            .len();
        assert!(
            distinct > 100,
            "the trace must not be degenerate ({distinct} distinct values)"
        );
        assert_eq!(
            (m.checksum(), crc32(&trace)),
            (GOLDEN_TABLE_CRC, GOLDEN_TRACE_CRC),
            "{}: table or arithmetic changed: update the golden values only for an intended change",
            kernel.name()
        );
    }
}

/// Recorded on x86-64 (portable kernel) when the formats were fixed; the table's CRC again
/// for table format 3 (the trace did not change).
const GOLDEN_TABLE_CRC: u32 = 280512087;
const GOLDEN_TRACE_CRC: u32 = 2986210064;

const INPUTS_HEADER: &str = "seq,dc_current_a,dc_voltage_v,speed_rpm,motor_current_a";
const OUTPUTS_HEADER: &str = "seq,flags,raw_q15_16,force_n";

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(name)
}

/// The data lines of a fixture (after its `#` comments and its header, which must be
/// `header`), each with its 1-based line number, split at commas.
fn read_csv(name: &str, header: &str) -> Vec<(usize, Vec<String>)> {
    let path = fixture(name);
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.starts_with('#'));
    let (_, first) = lines.next().unwrap_or_else(|| panic!("{name}: empty"));
    assert_eq!(first, header, "{name}: unexpected header");
    lines
        .map(|(i, l)| {
            let fields: Vec<String> = l.split(',').map(str::to_owned).collect();
            assert_eq!(
                fields.len(),
                header.split(',').count(),
                "{name} line {}: wrong field count",
                i + 1
            );
            (i + 1, fields)
        })
        .collect()
}

fn parse<T: std::str::FromStr>(name: &str, line: usize, field: &str, text: &str) -> T {
    text.parse()
        .unwrap_or_else(|_| panic!("{name} line {line}: bad {field} {text:?}"))
}

/// The checksum in the outputs fixture's first line, `# models/default.pstable (checksum
/// 4aef1a66) …`.
fn recorded_model_checksum() -> u32 {
    let path = fixture("default-outputs.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let hex = text
        .lines()
        .next()
        .and_then(|l| l.split("(checksum ").nth(1))
        .and_then(|r| r.split(')').next())
        .unwrap_or_else(|| panic!("{}: no '(checksum …)' in line 1", path.display()));
    u32::from_str_radix(hex, 16).unwrap_or_else(|_| panic!("{}: checksum {hex:?}", path.display()))
}

/// The committed input stream as MotorSamples (timestamps are not model inputs: 1 ms apart).
fn golden_samples() -> Vec<MotorSample> {
    const NAME: &str = "default-inputs.csv";
    read_csv(NAME, INPUTS_HEADER)
        .into_iter()
        .map(|(line, f)| {
            let value = |k: usize, field| parse::<f32>(NAME, line, field, &f[k]);
            let seq: u64 = parse(NAME, line, "seq", &f[0]);
            let channel = MotorChannel {
                dc_current_a: value(1, "dc_current_a"),
                dc_voltage_v: value(2, "dc_voltage_v"),
                speed_rpm: value(3, "speed_rpm"),
                motor_current_a: value(4, "motor_current_a"),
                flags: 0,
                ..MotorChannel::default()
            };
            MotorSample::single(seq, (seq + 1) * 1_000_000, channel)
        })
        .collect()
}

/// The estimates of the default model (in its shipped mode) over `samples`.
fn run_default_model(kernel: Kernel, samples: &[MotorSample]) -> Vec<Estimate> {
    let model = Model::from_bytes(DEFAULT_MODEL).expect("the shipped model loads");
    let mut estimator = Estimator::new(model, kernel);
    let mut x = [0.0; MAX_INPUTS];
    samples
        .iter()
        .map(|s| estimator.push(inputs_from_sample(s, model.input_signals(), &mut x)))
        .collect()
}

#[test]
fn default_model_reproduces_the_committed_outputs() {
    const NAME: &str = "default-outputs.csv";
    let model = Model::from_bytes(DEFAULT_MODEL).expect("the shipped model loads");
    assert_eq!(
        model.checksum(),
        recorded_model_checksum(),
        "models/default.pstable changed: regenerate the golden fixtures (cargo xtask golden)"
    );
    let samples = golden_samples();
    let expected = read_csv(NAME, OUTPUTS_HEADER);
    assert_eq!(expected.len(), samples.len(), "{NAME}: one line per input");
    // Not degenerate: the stream covers pushes, quiet phases and the invalid-input path.
    let forces: Vec<f32> = expected
        .iter()
        .map(|(line, f)| parse(NAME, *line, "force_n", &f[3]))
        .collect();
    assert!(forces.iter().any(|&n| n > 60.0) && forces.iter().any(|&n| n.abs() < 10.0));
    assert!(forces.iter().any(|n| n.is_nan()));
    for kernel in kernels() {
        let estimates = run_default_model(kernel, &samples);
        for ((line, f), (sample, e)) in expected.iter().zip(samples.iter().zip(&estimates)) {
            let seq: u64 = parse(NAME, *line, "seq", &f[0]);
            let flags: u32 = parse(NAME, *line, "flags", &f[1]);
            let raw: i32 = parse(NAME, *line, "raw_q15_16", &f[2]);
            let force: f32 = parse(NAME, *line, "force_n", &f[3]);
            let got = (sample.seq, e.flags, e.raw[0], e.force_n().to_bits());
            assert!(
                got == (seq, flags, raw, force.to_bits())
                    || (got.0, got.1, got.2) == (seq, flags, raw)
                        && force.is_nan()
                        && e.force_n().is_nan(),
                "{} kernel, {NAME} line {line}: got seq {} flags {} raw {} force {}, \
                 expected {seq} {flags} {raw} {force}",
                kernel.name(),
                got.0,
                got.1,
                got.2,
                e.force_n(),
            );
        }
    }
}
