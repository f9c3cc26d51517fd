//! pushsense tools: the one-command demo, `pushsense score` and `pushsense closed-loop`
//! (`pushsense`), and the latency harness (`pushsense-latency`). The library holds what they
//! share with the cross-process tests: child processes ([`proc`]), the force/truth consumer
//! ([`collector`]), the run summary ([`summary`]), the in-process closed loop
//! ([`closed_loop`]) and the live chain under SIGKILLs ([`soak`]).
#![deny(missing_docs)]

pub mod closed_loop;
pub mod collector;
pub mod proc;
pub mod soak;
pub mod summary;
