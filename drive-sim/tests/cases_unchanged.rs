//! The single-motor model stays exactly as it was: the first 40 runs of case 6 at both
//! fidelities hash to the values the simulator produced before the robot model was added
//! (commit 0b2fe91). The whole 4904-run case 6 is checked the same way by hand, with the
//! SHA-256 sums in `drive-sim/BENCHMARKS.md`.

use std::path::Path;
use std::sync::atomic::AtomicBool;

use drive_sim::dataset::{self, GenerateOptions};
use drive_sim::{Fidelity, Scenario};
use pushsense_shared::dataset::{INPUTS_FILE, TRUTH_FILE};

/// FNV-1a, 64 bit: enough to tell changed bytes from unchanged ones without a dependency.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

fn case6_hash(fidelity: Fidelity, dir: &Path) -> [u64; 2] {
    let mut scenario = Scenario::case(6).unwrap();
    scenario.set_fidelity(fidelity);
    let _ = std::fs::remove_dir_all(dir);
    dataset::generate(
        &GenerateOptions {
            scenario: &scenario,
            runs: 40,
            jobs: 2,
            out: dir,
        },
        &AtomicBool::new(false),
        &|| {},
    )
    .unwrap();
    let hash = |file: &str| fnv1a(&std::fs::read(dir.join(file)).unwrap());
    let hashes = [hash(INPUTS_FILE), hash(TRUTH_FILE)];
    std::fs::remove_dir_all(dir).unwrap();
    hashes
}

#[test]
fn case6_is_byte_identical_to_before_the_robot_model() {
    let dir = std::env::temp_dir().join(format!("drive-sim-case6-{}", std::process::id()));
    let switching = case6_hash(Fidelity::Switching, &dir.join("switching"));
    let averaged = case6_hash(Fidelity::Averaged, &dir.join("averaged"));
    assert_eq!(
        [switching[0] ^ switching[1], averaged[0] ^ averaged[1]],
        [SWITCHING, AVERAGED],
        "case 6 changed: inputs/truth hashes {switching:x?} {averaged:x?}"
    );
}
/// Inputs ^ truth hash of the files written by drive-sim at 0b2fe91 (switching).
const SWITCHING: u64 = 0x94046928f613e728;
/// The same, averaged.
const AVERAGED: u64 = 0x8b4e1ea588a36e7;
