//! pushsense drive simulator: a BLDC motor with Hall-sensor six-step commutation, a
//! freewheeling-diode inverter, a synchronous-buck DC link and a cascade PI speed controller,
//! loaded by pushes, friction and noise; sampled at 1 kHz into datasets or live samples.
//!
//! * [`params`]: the drive's parameters and derived constants.
//! * [`plant`]: the electrical and mechanical plant and its integrator.
//! * [`sim`]: one run (controller, load, sampling).
//! * [`scenario`]: scenario files and the six reference cases.
//! * [`rng`]: the dataset RNG.
//! * [`dataset`]: dataset generation (parallel, reproducible) and the reader.
//! * [`npy`]: `.npy` v1.0 float32 arrays.
//! * [`plot`]: PNG figures of a dataset's runs.
#![deny(missing_docs)]

pub mod dataset;
pub mod npy;
pub mod params;
pub mod plant;
pub mod plot;
pub mod rng;
pub mod scenario;
pub mod sim;

pub use dataset::{Dataset, DatasetError};
pub use params::DriveParams;
pub use scenario::{Scenario, ScenarioError};
pub use sim::{Fidelity, Sample, Sampling, Simulation};
