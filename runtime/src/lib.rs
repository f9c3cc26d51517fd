//! pushsense runtime core: a `no_std`, allocation-free, fixed-point LSTM force estimator.
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(missing_docs)]

pub mod activation;
pub mod estimator;
pub mod fixed;
#[cfg(feature = "std")]
pub mod float;
pub mod kernel;
pub mod model;
#[cfg(feature = "std")]
pub mod quantise;

pub use estimator::{Estimate, Estimator, MAX_INPUT_Z, inputs_from_sample};
pub use kernel::Kernel;
pub use model::{Model, ModelError};

/// Most stacked LSTM layers a table may have.
pub const MAX_LAYERS: usize = 3;
/// Most hidden units per layer.
pub const MAX_HIDDEN: usize = 160;
/// Most input signals.
pub const MAX_INPUTS: usize = 8;
/// Most outputs of the linear layer.
pub const MAX_OUTPUTS: usize = 3;

const _: () = {
    assert!(MAX_LAYERS >= 1 && MAX_HIDDEN >= 1 && MAX_INPUTS >= 1 && MAX_OUTPUTS >= 1);
    // Sizes are stored as u8 (layers, inputs, outputs) and u16 (hidden) in the table.
    assert!(MAX_LAYERS <= u8::MAX as usize);
    assert!(MAX_INPUTS <= u8::MAX as usize);
    assert!(MAX_OUTPUTS <= u8::MAX as usize);
    assert!(MAX_HIDDEN <= u16::MAX as usize);
    // The accumulator buffer holds the padded rows of the widest layer.
    assert!(model::padded_rows(MAX_HIDDEN) >= 4 * MAX_HIDDEN);
};
