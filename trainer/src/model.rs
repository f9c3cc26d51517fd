//! The trained model as the trainer stores it (`MODEL_DIR/model.json`): architecture, flat
//! parameters, normalisation, training history, the split and the data's identity.

use std::fmt;
use std::path::{Path, PathBuf};

use pushsense_core::float::FloatModel;
use pushsense_shared::weight_table::Mode;
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::data::{Normalisation, Split};
use crate::lstm::Shape;

/// `format` of `model.json`.
pub const MODEL_FORMAT: &str = "pushsense-trainer-model";
/// `version` of `model.json` (2: per-output normalisation, input ranges, output kinds; 3: the
/// training data's kinds of drive, `normalisation.drives`).
pub const MODEL_VERSION: u32 = 3;
/// File name of the model in a model directory.
pub const MODEL_FILE: &str = "model.json";
/// The trainer's name and version (provenance).
pub const TRAINER_VERSION: &str = concat!("trainer ", env!("CARGO_PKG_VERSION"));

/// One finished epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Mean training loss over the epoch (normalised MSE).
    pub train_loss: f64,
    /// Validation loss after the epoch (normalised MSE).
    pub val_loss: f64,
    /// Training seconds up to the end of this epoch.
    pub seconds: f64,
}

/// A dataset a model was trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DataRef {
    /// The directory, as given.
    pub dir: PathBuf,
    /// Its identity ([`crate::data::Source::id`]).
    pub id: String,
    /// Its weight in training ([`crate::data::Corpus::set_weights`]; omitted when 1).
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub weight: usize,
}

fn one() -> usize {
    1
}

fn is_one(w: &usize) -> bool {
    *w == 1
}

/// A trained model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainedModel {
    /// [`MODEL_FORMAT`].
    pub format: String,
    /// [`MODEL_VERSION`].
    pub version: u32,
    /// [`TRAINER_VERSION`] of the writer.
    pub trainer: String,
    /// The configuration it was trained with.
    pub config: TrainConfig,
    /// Network sizes.
    pub shape: Shape,
    /// Flat parameters ([`crate::lstm`] layout) of the best validation epoch.
    pub params: Vec<f32>,
    /// Training-split statistics.
    pub normalisation: Normalisation,
    /// Per-epoch losses.
    pub history: Vec<EpochRecord>,
    /// Epoch of `params`.
    pub best_epoch: usize,
    /// Validation loss of `params`.
    pub best_val_loss: f64,
    /// Training wall time, s.
    pub train_seconds: f64,
    /// Training data.
    pub data: Vec<DataRef>,
    /// Samples per second of the data.
    pub sample_rate_hz: f64,
    /// The split by run.
    pub split: Split,
}

/// Why a model file could not be used.
#[derive(Debug)]
pub enum ModelFileError {
    /// Reading or writing failed.
    Io {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        source: std::io::Error,
    },
    /// Not a model of this format and version.
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

impl fmt::Display for ModelFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ModelFileError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            ModelFileError::Format { path, reason } => write!(f, "{}: {reason}", path.display()),
        }
    }
}

impl core::error::Error for ModelFileError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            ModelFileError::Io { source, .. } => Some(source),
            ModelFileError::Format { .. } => None,
        }
    }
}

impl TrainedModel {
    /// The runtime mode.
    pub fn mode(&self) -> Mode {
        self.config.runtime_mode()
    }

    /// The runtime's f32 model, normalisation included.
    pub fn float_model(&self) -> FloatModel {
        let mut m = crate::layout::float_model(
            &self.shape,
            &self.params,
            &self.config.signals(),
            self.mode(),
        );
        m.input_mean = self.normalisation.input_mean.clone();
        m.input_std = self.normalisation.input_std.clone();
        m.input_min = self.normalisation.input_min.clone();
        m.input_max = self.normalisation.input_max.clone();
        m.output_mean = self.normalisation.output_mean.clone();
        m.output_std = self.normalisation.output_std.clone();
        m.output_kinds = self.config.output_kinds();
        m.drives = self.normalisation.drives;
        m
    }

    /// Serialised as JSON.
    pub fn to_json(&self) -> Vec<u8> {
        let mut v = serde_json::to_vec_pretty(self).expect("a model always serialises");
        v.push(b'\n');
        v
    }

    /// Reads `MODEL_DIR/model.json`.
    pub fn load(dir: &Path) -> Result<Self, ModelFileError> {
        let path = dir.join(MODEL_FILE);
        let bytes = std::fs::read(&path).map_err(|source| ModelFileError::Io {
            path: path.clone(),
            source,
        })?;
        let format_error = |e: serde_json::Error| ModelFileError::Format {
            path: path.clone(),
            reason: e.to_string(),
        };
        // The version first, so that an older file is named as such, not as a missing field.
        #[derive(Deserialize)]
        struct Header {
            format: String,
            version: u32,
        }
        let h: Header = serde_json::from_slice(&bytes).map_err(format_error)?;
        if h.format != MODEL_FORMAT || h.version != MODEL_VERSION {
            return Err(ModelFileError::Format {
                path,
                reason: format!(
                    "format '{}' version {}, this trainer reads '{MODEL_FORMAT}' version {MODEL_VERSION}",
                    h.format, h.version
                ),
            });
        }
        let m: TrainedModel = serde_json::from_slice(&bytes).map_err(format_error)?;
        if m.params.len() != m.shape.num_params() {
            return Err(ModelFileError::Format {
                path,
                reason: format!(
                    "{} parameters, the shape needs {}",
                    m.params.len(),
                    m.shape.num_params()
                ),
            });
        }
        Ok(m)
    }
}
