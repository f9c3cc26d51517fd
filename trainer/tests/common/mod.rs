//! Helpers shared by the trainer's integration tests.

use std::path::Path;

/// A flagged stretch of a run: (run, samples, flags, the value every input takes there).
pub type Flagged = (usize, std::ops::Range<usize>, u32, f32);

/// A copy of dataset `src` at `dst` with a flags array: the `flagged` samples get their
/// flags and inputs (what a faulted drive might report).
pub fn with_flags(src: &Path, dst: &Path, flagged: &[Flagged]) {
    use pushsense_shared::dataset::{
        Array3, ArrayInfo, Dataset, DatasetWriter, FLAGS_CHANNELS, FLAGS_FILE,
    };
    let d = Dataset::open(src).unwrap();
    let (runs, samples) = (d.runs(), d.samples_per_run());
    let mut inputs = d.inputs.clone();
    let mut flags = Array3::zeros([runs, samples, 1]);
    for (run, span, bits, value) in flagged {
        for k in span.clone() {
            flags.data[run * samples + k] = *bits as f32;
            let c = inputs.shape[2];
            inputs.data[(run * samples + k) * c..][..c].fill(*value);
        }
    }
    let mut manifest = d.manifest.clone();
    manifest.arrays.push(ArrayInfo {
        name: "flags".into(),
        file: FLAGS_FILE.into(),
        dtype: "<f4".into(),
        shape: vec![runs, samples, 1],
        channels: FLAGS_CHANNELS.iter().map(|c| c.to_channel()).collect(),
    });
    DatasetWriter::begin(dst)
        .unwrap()
        .finish(&inputs, &d.truth, Some(&flags), &manifest)
        .unwrap();
}
