//! pushsense tools: the one-command demo and `pushsense score` (`pushsense`), and the latency
//! harness (`pushsense-latency`). The library holds what they share with the cross-process
//! tests: child processes ([`proc`]), the force/truth consumer ([`collector`]) and the run
//! summary ([`summary`]).
#![deny(missing_docs)]

pub mod collector;
pub mod proc;
pub mod summary;
