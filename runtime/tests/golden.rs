//! Golden vectors: the same table and inputs give the same integers on every target (run this
//! test on x86-64 and under qemu on aarch64). Everything here is integer-only: the table is
//! built from integers and the inputs are fed already quantised.

mod common;

use common::*;
use pushsense_runtime::{Estimator, Kernel, Model};
use pushsense_shared::weight_table::crc32;

#[test]
fn outputs_match_the_golden_checksum() {
    let bytes = crafted_table(2, 24, 2, 2, 0x5EED);
    let m = Model::from_bytes(&bytes).unwrap();
    let mut e = Estimator::new(m, Kernel::Portable);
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
        "table or arithmetic changed: update the golden values only for an intended change"
    );
}

/// Recorded on x86-64 (portable kernel) when the formats were fixed.
const GOLDEN_TABLE_CRC: u32 = 2576954494;
const GOLDEN_TRACE_CRC: u32 = 2986210064;
