//! The training configuration (TOML, every key optional, unknown keys refused).

use std::fmt;
use std::path::Path;

use pushsense_core::OutputLayout;
use pushsense_eval::metrics::WINDOW_LEN;
use pushsense_shared::weight_table::{InputSignal, Mode, OutputKind};
use serde::{Deserialize, Serialize};

/// Target mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TargetMode {
    /// Windows of [`WINDOW_LEN`] samples from a zero state; label = mean force over the
    /// window.
    Window,
    /// Sequence-to-sequence over whole runs with truncated BPTT, one estimate per sample.
    Streaming,
}

/// Everything that determines a training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// `window` or `streaming`.
    pub mode: TargetMode,
    /// Stacked LSTM layers (1–3).
    pub layers: usize,
    /// Hidden units per layer.
    pub hidden: usize,
    /// Input signals: `dc_current`, `dc_voltage`, `speed`, `motor_current` (the first
    /// channel's), or a robot module's `module{0,1}_{drive_current_x, drive_current_y,
    /// drive_speed_x, drive_speed_y, steer_current_x, steer_current_y, steer_speed}` and the
    /// robot's configured mass `robot_mass_kg`.
    pub inputs: Vec<String>,
    /// Outputs: `label_n` (a single motor's force) or the robot's push `force_x_n`,
    /// `force_y_n` (and optionally `torque_z_nm`).
    pub outputs: Vec<String>,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Sequences per optimiser step.
    pub batch_size: usize,
    /// Most epochs.
    pub max_epochs: usize,
    /// Stop after this many epochs without a better validation loss.
    pub patience: usize,
    /// Seed of the split, the initialisation and the shuffles.
    pub seed: u64,
    /// Start-to-start distance of training windows (window mode).
    pub window_stride: usize,
    /// Truncated-BPTT chunk length in samples (streaming mode).
    pub bptt: usize,
    /// Clip the gradient's global L2 norm to this (0: no clipping).
    pub grad_clip: f64,
    /// Worker threads (0: all cores).
    pub threads: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            mode: TargetMode::Streaming,
            layers: 2,
            hidden: 32,
            inputs: vec!["dc_current".into(), "dc_voltage".into()],
            outputs: vec!["label_n".into()],
            learning_rate: 0.002,
            batch_size: 64,
            max_epochs: 30,
            patience: 5,
            seed: 1,
            window_stride: 100,
            bptt: 100,
            grad_clip: 1.0,
            threads: 0,
        }
    }
}

/// Why a configuration was refused.
#[derive(Debug, Clone, PartialEq)]
pub enum ConfigError {
    /// The file could not be read.
    Read {
        /// The file.
        file: String,
        /// The OS's reason.
        reason: String,
    },
    /// Malformed TOML or an unknown / mistyped key (the parser's message names it).
    Parse {
        /// The file.
        file: String,
        /// The parser's message.
        message: String,
    },
    /// A value is out of range.
    Invalid {
        /// The key.
        key: &'static str,
        /// What is wrong.
        reason: String,
    },
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigError::Read { file, reason } => write!(f, "{file}: cannot read: {reason}"),
            ConfigError::Parse { file, message } => write!(f, "{file}: {}", message.trim_end()),
            ConfigError::Invalid { key, reason } => write!(f, "config key `{key}`: {reason}"),
        }
    }
}

impl core::error::Error for ConfigError {}

/// The signal named `name` in a config.
pub fn parse_signal(name: &str) -> Option<InputSignal> {
    Some(match name {
        "dc_current" => InputSignal::DcCurrent,
        "dc_voltage" => InputSignal::DcVoltage,
        "speed" => InputSignal::Speed,
        "motor_current" => InputSignal::MotorCurrent,
        "speed_change" => InputSignal::SpeedChange,
        // Module signals, the IMU's and the mass by their own names (the single-channel ones
        // only by the short names).
        other => {
            return InputSignal::by_name(other).filter(|s| {
                matches!(
                    s,
                    InputSignal::Module { .. }
                        | InputSignal::RobotMass
                        | InputSignal::ImuAccelX
                        | InputSignal::ImuAccelY
                        | InputSignal::ImuYawRate
                )
            });
        }
    })
}

impl TrainConfig {
    /// Reads and validates a config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
            file: file.clone(),
            reason: e.to_string(),
        })?;
        Self::parse(&text, &file)
    }

    /// Parses and validates config text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, ConfigError> {
        let cfg: TrainConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.into(),
            message: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every value.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |key, reason: &str| {
            Err(ConfigError::Invalid {
                key,
                reason: reason.into(),
            })
        };
        if !(1..=pushsense_core::MAX_LAYERS).contains(&self.layers) {
            return bad("layers", "must be 1 to 3");
        }
        if !(1..=pushsense_core::MAX_HIDDEN).contains(&self.hidden) {
            return bad("hidden", "must be 1 to 160 (the runtime's limit)");
        }
        if self.inputs.is_empty() || self.inputs.len() > pushsense_core::MAX_INPUTS {
            return bad("inputs", "must name 1 to 8 signals");
        }
        for s in &self.inputs {
            if parse_signal(s).is_none() {
                return Err(ConfigError::Invalid {
                    key: "inputs",
                    reason: format!(
                        "unknown signal '{s}' (dc_current, dc_voltage, speed, motor_current, \
                         module0_drive_current_x, …, module1_steer_speed, robot_mass_kg)"
                    ),
                });
            }
        }
        if self.outputs.is_empty() {
            return bad("outputs", "must name at least one output");
        }
        let kinds: Vec<OutputKind> = self
            .outputs
            .iter()
            .map(|o| {
                OutputKind::by_name(o).ok_or_else(|| ConfigError::Invalid {
                    key: "outputs",
                    reason: format!(
                        "unknown output '{o}' (label_n, force_x_n, force_y_n, torque_z_nm)"
                    ),
                })
            })
            .collect::<Result<_, _>>()?;
        if kinds.contains(&OutputKind::ForceX) && self.mode == TargetMode::Window {
            return bad(
                "outputs",
                "a push vector is estimated per sample: it needs mode = \"streaming\"",
            );
        }
        if OutputLayout::of(kinds).is_none() {
            return bad(
                "outputs",
                "must be label_n alone or force_x_n and force_y_n (optionally torque_z_nm), \
                 each once",
            );
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return bad("learning_rate", "must be a positive number");
        }
        if self.batch_size == 0 {
            return bad("batch_size", "must be at least 1");
        }
        if self.max_epochs == 0 {
            return bad("max_epochs", "must be at least 1");
        }
        if self.window_stride == 0 {
            return bad("window_stride", "must be at least 1");
        }
        if self.bptt == 0 {
            return bad("bptt", "must be at least 1");
        }
        if !(self.grad_clip.is_finite() && self.grad_clip >= 0.0) {
            return bad("grad_clip", "must be ≥ 0");
        }
        Ok(())
    }

    /// The input signals.
    pub fn signals(&self) -> Vec<InputSignal> {
        self.inputs.iter().filter_map(|s| parse_signal(s)).collect()
    }

    /// The outputs (valid after [`Self::load`]; unknown names are skipped).
    pub fn output_kinds(&self) -> Vec<OutputKind> {
        self.outputs
            .iter()
            .filter_map(|o| OutputKind::by_name(o))
            .collect()
    }

    /// The runtime mode of the trained model.
    pub fn runtime_mode(&self) -> Mode {
        match self.mode {
            TargetMode::Streaming => Mode::Streaming,
            TargetMode::Window => Mode::Window {
                len: WINDOW_LEN as u16,
            },
        }
    }

    /// Worker threads in use.
    pub fn worker_threads(&self) -> usize {
        if self.threads > 0 {
            self.threads
        } else {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_key_is_named() {
        let err = TrainConfig::parse("hidden = 16\nhiden = 3\n", "x.toml").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("hiden"), "{msg}");
        assert!(msg.starts_with("x.toml"), "{msg}");
    }

    #[test]
    fn values_are_checked_and_defaults_fill_in() {
        let cfg = TrainConfig::parse("mode = \"window\"\nhidden = 16\n", "x").unwrap();
        assert_eq!(cfg.mode, TargetMode::Window);
        assert_eq!(cfg.layers, 2);
        assert_eq!(cfg.runtime_mode(), Mode::Window { len: 100 });
        let err = TrainConfig::parse("layers = 4", "x").unwrap_err();
        assert!(matches!(err, ConfigError::Invalid { key: "layers", .. }));
        let err = TrainConfig::parse("inputs = [\"torque\"]", "x").unwrap_err();
        assert!(err.to_string().contains("torque"));
        assert!(TrainConfig::parse("mode = \"sliding\"", "x").is_err());
    }
}
