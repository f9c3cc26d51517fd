//! Every way a weight table can be wrong is refused with its own error, naming what differs.

use pushsense_core::fixed::{MAX_ROW_ABS_SUM, ROW_BLOCK};
use pushsense_core::float::FloatModel;
use pushsense_core::quantise::{QuantiseError, quantise};
use pushsense_core::{MAX_HIDDEN, Model, ModelError};
use pushsense_shared::table_frame::FrameError;
use pushsense_shared::weight_table::{
    self, CHECKSUM_LEN, DecodeError, FORMAT_VERSION, HEADER_LEN, InputSignal, Mode, Provenance,
    TableBody, crc32, decode, encode,
};

const PROVENANCE: Provenance<'static> = Provenance {
    dataset_id: "test",
    trainer_version: "table_errors",
    seed: 1,
};

/// A valid 2-layer, hidden-8 table (built once, kept for the whole test binary).
fn valid_table() -> &'static [u8] {
    static TABLE: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let model =
            FloatModel::pytorch_init(&InputSignal::DEFAULT_INPUTS, 2, 8, 1, Mode::Streaming, 3);
        quantise(&model, PROVENANCE).unwrap()
    })
}

fn reencode(body: &TableBody<'_>) -> Vec<u8> {
    let mut out = vec![0u8; 1 << 16];
    let n = encode(body, &mut out).unwrap();
    out.truncate(n);
    out
}

/// Decodes the valid table, lets `edit` change the body, re-encodes (valid checksum) and loads.
fn load_edited<'a>(edit: impl FnOnce(&mut TableBody<'a>)) -> ModelError {
    let mut body: TableBody<'a> = decode(valid_table()).unwrap().body;
    edit(&mut body);
    let edited = reencode(&body);
    Model::from_bytes(&edited).expect_err("edited table must be refused")
}

fn assert_message(e: &ModelError, parts: &[&str]) {
    let msg = e.to_string();
    for p in parts {
        assert!(msg.contains(p), "message {msg:?} lacks {p:?}");
    }
}

#[test]
fn a_valid_table_loads_and_borrows_its_weights() {
    let bytes = valid_table();
    let model = Model::from_bytes(bytes).unwrap();
    assert_eq!(model.architecture().hidden, 8);
    assert_eq!(model.macs_per_step(), 4 * 8 * (2 + 8) + 4 * 8 * (8 + 8) + 8);
    assert_eq!(model.input_signals(), &InputSignal::DEFAULT_INPUTS);
    assert_eq!(model.provenance(), PROVENANCE);
    let stored = u32::from_le_bytes(bytes[bytes.len() - 4..].try_into().unwrap());
    assert_eq!(model.checksum(), stored);
    let body = decode(bytes).unwrap().body;
    assert!(
        bytes
            .as_ptr_range()
            .contains(&body.weights.gate_weights.as_ptr())
    );
}

#[test]
fn truncated() {
    let bytes = valid_table();
    let n = bytes.len();
    let e = Model::from_bytes(&bytes[..n - 1]).unwrap_err();
    assert_eq!(
        e,
        ModelError::Table(DecodeError::Frame(FrameError::Truncated {
            needed: n,
            found: n - 1
        }))
    );
    assert_message(&e, &[&format!("{}", n - 1), &format!("expected {n}")]);
    let e = Model::from_bytes(&bytes[..5]).unwrap_err();
    assert_eq!(
        e,
        ModelError::Table(DecodeError::Frame(FrameError::Truncated {
            needed: HEADER_LEN,
            found: 5
        }))
    );
    let e = Model::from_bytes(&bytes[..11]).unwrap_err();
    assert_eq!(
        e,
        ModelError::Table(DecodeError::Frame(FrameError::Truncated {
            needed: HEADER_LEN,
            found: 11
        }))
    );
}

#[test]
fn bad_magic() {
    let mut bytes = valid_table().to_vec();
    bytes[..8].copy_from_slice(b"GIF89a\0\0");
    let e = Model::from_bytes(&bytes).unwrap_err();
    assert_eq!(
        e,
        ModelError::Table(DecodeError::Frame(FrameError::BadMagic {
            found: *b"GIF89a\0\0",
            expected: weight_table::MAGIC
        }))
    );
    assert_message(&e, &["GIF89a", "PSWTBL"]);
}

#[test]
fn newer_and_older_versions() {
    let mut bytes = valid_table().to_vec();
    bytes[8..10].copy_from_slice(&(FORMAT_VERSION + 1).to_le_bytes());
    let e = Model::from_bytes(&bytes).unwrap_err();
    let found = FORMAT_VERSION + 1;
    assert_eq!(
        e,
        ModelError::Table(DecodeError::Frame(FrameError::UnsupportedVersion {
            found,
            supported: FORMAT_VERSION
        }))
    );
    assert_message(&e, &["version 4", "newer", "supported version 3"]);
    // A version-2 table (before the trained kinds of drive) and a version-1 one (before output
    // kinds and input ranges) are named as older.
    for old in [1u16, 2] {
        bytes[8..10].copy_from_slice(&old.to_le_bytes());
        assert_message(
            &Model::from_bytes(&bytes).unwrap_err(),
            &[&format!("version {old}"), "older"],
        );
    }
}

#[test]
fn trailing_bytes() {
    let mut bytes = valid_table().to_vec();
    let n = bytes.len();
    bytes.push(0);
    let e = Model::from_bytes(&bytes).unwrap_err();
    assert_eq!(
        e,
        ModelError::Table(DecodeError::Frame(FrameError::TrailingBytes {
            expected: n,
            found: n + 1
        }))
    );
}

#[test]
fn checksum_mismatch() {
    let mut bytes = valid_table().to_vec();
    let stored = crc32(&bytes[..bytes.len() - CHECKSUM_LEN]);
    bytes[HEADER_LEN + 40] ^= 0x01;
    let computed = crc32(&bytes[..bytes.len() - CHECKSUM_LEN]);
    let e = Model::from_bytes(&bytes).unwrap_err();
    assert_eq!(
        e,
        ModelError::Table(DecodeError::Frame(FrameError::ChecksumMismatch {
            stored,
            computed
        }))
    );
    assert_message(
        &e,
        &[&format!("{stored:#010x}"), &format!("{computed:#010x}")],
    );
}

/// A table with a given body byte string, correct header and checksum.
fn with_body(body: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(&weight_table::MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(body.len() as u32).to_le_bytes());
    out.extend_from_slice(body);
    let crc = crc32(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

#[test]
fn malformed_body() {
    let e = Model::from_bytes(&with_body(&[0xFF; 12])).unwrap_err();
    assert!(
        matches!(e, ModelError::Table(DecodeError::Malformed { .. })),
        "{e:?}"
    );
    assert_message(&e, &["malformed"]);
}

#[test]
fn body_shorter_than_declared() {
    let bytes = valid_table();
    let mut body = bytes[HEADER_LEN..bytes.len() - CHECKSUM_LEN].to_vec();
    let decoded = body.len();
    body.push(0);
    let e = Model::from_bytes(&with_body(&body)).unwrap_err();
    assert_eq!(
        e,
        ModelError::Table(DecodeError::BodyLengthMismatch {
            declared: decoded + 1,
            decoded
        })
    );
}

#[test]
fn sizes_over_capacity() {
    let e = load_edited(|b| b.architecture.hidden = MAX_HIDDEN as u16 + 1);
    assert_eq!(
        e,
        ModelError::SizeOutOfRange {
            field: "hidden size",
            min: 1,
            max: 160,
            found: 161
        }
    );
    assert_message(&e, &["hidden size is 161", "1..=160"]);
    let e = load_edited(|b| b.architecture.layers = 4);
    assert_eq!(
        e,
        ModelError::SizeOutOfRange {
            field: "layers",
            min: 1,
            max: 3,
            found: 4
        }
    );
    let e = load_edited(|b| b.architecture.layers = 0);
    assert_eq!(
        e,
        ModelError::SizeOutOfRange {
            field: "layers",
            min: 1,
            max: 3,
            found: 0
        }
    );
    let e = load_edited(|b| b.architecture.inputs = 21);
    assert_eq!(
        e,
        ModelError::SizeOutOfRange {
            field: "inputs",
            min: 1,
            max: 20,
            found: 21
        }
    );
    let e = load_edited(|b| b.architecture.outputs = 5);
    assert_eq!(
        e,
        ModelError::SizeOutOfRange {
            field: "outputs",
            min: 1,
            max: 4,
            found: 5
        }
    );
    let e = load_edited(|b| b.architecture.mode = Mode::Window { len: 0 });
    assert_eq!(
        e,
        ModelError::SizeOutOfRange {
            field: "window length",
            min: 1,
            max: 65535,
            found: 0
        }
    );
}

#[test]
fn format_mismatch() {
    let e = load_edited(|b| b.formats.cell_frac_bits = 16);
    assert_eq!(
        e,
        ModelError::FormatMismatch {
            field: "cell_frac_bits",
            expected: 20,
            found: 16
        }
    );
    assert_message(&e, &["cell_frac_bits is 16", "implements 20"]);
    let e = load_edited(|b| b.formats.max_row_abs_sum = 70_000);
    assert_eq!(
        e,
        ModelError::FormatMismatch {
            field: "max_row_abs_sum",
            expected: 65_000,
            found: 70_000
        }
    );
}

#[test]
fn length_mismatch() {
    let bytes = valid_table();
    let body = decode(bytes).unwrap().body;
    let full = body.weights.gate_weights.len();
    let e = load_edited(|b| b.weights.gate_weights = &body.weights.gate_weights[..full - 2]);
    assert_eq!(
        e,
        ModelError::LengthMismatch {
            field: "gate_weights",
            expected: full,
            found: full - 2
        }
    );
    assert_message(
        &e,
        &[
            "gate_weights",
            &format!("{} bytes", full - 2),
            &format!("{full}"),
        ],
    );
    let e = load_edited(|b| b.input_signals = &[0]);
    assert_eq!(
        e,
        ModelError::LengthMismatch {
            field: "input_signals",
            expected: 2,
            found: 1
        }
    );
    let e = load_edited(|b| b.weights.output_shifts = &[]);
    assert_eq!(
        e,
        ModelError::LengthMismatch {
            field: "output_shifts",
            expected: 1,
            found: 0
        }
    );
}

#[test]
fn absurd_scales() {
    let bytes = valid_table();
    let body = decode(bytes).unwrap().body;
    let mut mults = body.weights.gate_multipliers.to_vec();
    mults[4 * 5..4 * 6].copy_from_slice(&5i32.to_le_bytes());
    let shift = body.weights.gate_shifts[5];
    let e = load_edited(|b| b.weights.gate_multipliers = &mults);
    assert_eq!(
        e,
        ModelError::AbsurdScale {
            part: "gate",
            layer: 0,
            row: 5,
            multiplier: 5,
            shift
        }
    );
    assert_message(&e, &["row 5", "multiplier 5", "1073741824"]);
    // Layer 1, row 3: the shift is out of range.
    let mut shifts = body.weights.gate_shifts.to_vec();
    shifts[32 + 3] = 70;
    let multiplier = i32::from_le_bytes(mults[4 * 35..4 * 36].try_into().unwrap());
    let e = load_edited(|b| b.weights.gate_shifts = &shifts);
    assert_eq!(
        e,
        ModelError::AbsurdScale {
            part: "gate",
            layer: 1,
            row: 3,
            multiplier,
            shift: 70
        }
    );
    let out_shifts = [3u8];
    let e = load_edited(|b| b.weights.output_shifts = &out_shifts);
    assert!(
        matches!(
            e,
            ModelError::AbsurdScale {
                part: "output",
                shift: 3,
                ..
            }
        ),
        "{e:?}"
    );
}

#[test]
fn accumulator_bound_violation() {
    let bytes = valid_table();
    let body = decode(bytes).unwrap().body;
    // Layer 0 (2 inputs + 8 hidden = 10 columns): row 7's 10 weights set to 7000 → 70,000.
    let mut w = body.weights.gate_weights.to_vec();
    let cols = 10;
    for pair in 0..cols / 2 {
        for k in 0..2 {
            let i = (pair * ROW_BLOCK + 7) * 2 + k;
            w[2 * i..2 * i + 2].copy_from_slice(&7000i16.to_le_bytes());
        }
    }
    let e = load_edited(|b| b.weights.gate_weights = &w);
    assert_eq!(
        e,
        ModelError::AccumulatorBound {
            part: "gate",
            layer: 0,
            row: 7,
            abs_sum: 70_000,
            max: MAX_ROW_ABS_SUM
        }
    );
    assert_message(&e, &["row 7", "70000", "65000"]);
    // A padding row (rows 32..64 of an 8-unit layer) is checked too: the kernel computes it.
    let mut w = body.weights.gate_weights.to_vec();
    for pair in 0..cols / 2 {
        let i = (pair * ROW_BLOCK + 40) * 2;
        w[2 * i..2 * i + 2].copy_from_slice(&i16::MIN.to_le_bytes());
        w[2 * i + 2..2 * i + 4].copy_from_slice(&i16::MIN.to_le_bytes());
    }
    let e = load_edited(|b| b.weights.gate_weights = &w);
    assert!(
        matches!(e, ModelError::AccumulatorBound { row: 40, .. }),
        "{e:?}"
    );
}

#[test]
fn bad_normalisation() {
    let zero = 0f32.to_le_bytes();
    let e = load_edited(|b| b.normalisation.output_std = &zero);
    assert_eq!(
        e,
        ModelError::BadNormalisation {
            field: "output_std",
            index: 0,
            value: 0.0
        }
    );
    assert_message(&e, &["output_std[0] is 0", "> 0"]);
    let nan = [1f32.to_le_bytes(), f32::NAN.to_le_bytes()].concat();
    let e = load_edited(|b| b.normalisation.input_mean = &nan);
    assert!(matches!(
        e,
        ModelError::BadNormalisation {
            field: "input_mean",
            index: 1,
            ..
        }
    ));
}

#[test]
fn unknown_input_signal() {
    let e = load_edited(|b| b.input_signals = &[0, 9]);
    assert_eq!(e, ModelError::UnknownInputSignal { index: 1, code: 9 });
    assert_message(&e, &["input 1", "code 9"]);
}

#[test]
fn the_quantiser_refuses_bad_float_models() {
    let mut model =
        FloatModel::pytorch_init(&InputSignal::DEFAULT_INPUTS, 1, 4, 1, Mode::Streaming, 1);
    model.layers[0].w_hh[3] = f32::NAN;
    assert_eq!(
        quantise(&model, PROVENANCE),
        Err(QuantiseError::NonFinite {
            field: "layers[0].w_hh".into(),
            index: 3
        })
    );
    model.layers[0].w_hh.pop();
    let e = quantise(&model, PROVENANCE).unwrap_err();
    assert_eq!(
        e,
        QuantiseError::Shape {
            field: "layers[0].w_hh".into(),
            expected: 64,
            found: 63
        }
    );
    assert_eq!(
        e.to_string(),
        "layers[0].w_hh has 63 values, the model sizes need 64"
    );
    let big = FloatModel::pytorch_init(&InputSignal::DEFAULT_INPUTS, 1, 200, 1, Mode::Streaming, 1);
    assert!(matches!(
        quantise(&big, PROVENANCE),
        Err(QuantiseError::Model(ModelError::SizeOutOfRange {
            field: "hidden size",
            ..
        }))
    ));
    let mut huge = FloatModel::pytorch_init(&[InputSignal::DcCurrent], 1, 2, 1, Mode::Streaming, 1);
    huge.output_weight[0] = 1e9;
    assert!(matches!(
        quantise(&huge, PROVENANCE),
        Err(QuantiseError::OutOfRange { index: 0, .. })
    ));
}
