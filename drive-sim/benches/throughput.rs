//! Throughput benchmark (a program, not a test): simulated seconds per CPU second for both
//! fidelities, and the wall time to generate all six reference cases.
//!
//! `cargo bench -p drive-sim --bench throughput` runs everything; add `-- --quick` to skip
//! the six-case generation (about 18,132 simulated seconds), `-- --quick averaged` (or
//! `switching`) to measure one fidelity only (e.g. under a profiler). The FOC drive's rates
//! (`scenarios/foc-vesc-hub.toml`, at its own default steps) are printed beside the six-step
//! drive's, both ways, with their ratio.

use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use drive_sim::dataset::{self, GenerateOptions};
use drive_sim::{Fidelity, Scenario, Simulation};

mod support;
use support::thread_cpu_s;

/// Rounds of [`rates`]: each measures both drives once, so that both see the same machine.
const ROUNDS: usize = 7;

/// CPU seconds on one thread for `runs` runs of `s` (at its fidelity), and a checksum; runs
/// are simulated in interleaved pairs as `generate` does, or one by one (`pairs = false`,
/// as the live publisher does).
fn pass(s: &Scenario, runs: usize, pairs: bool) -> (f64, f64) {
    let mut checksum = 0.0;
    let t0 = thread_cpu_s();
    if pairs {
        for k in (0..runs).step_by(2) {
            let mut a = s.simulation(k).unwrap();
            let mut b = s.simulation(k + 1).unwrap();
            while let (Some(x), Some(y)) = Simulation::next_sample_pair(&mut a, &mut b) {
                checksum += x.dc_current_a + y.dc_current_a;
            }
        }
    } else {
        for k in 0..runs {
            let mut sim = s.simulation(k).unwrap();
            while let Some(x) = sim.next_sample() {
                checksum += x.dc_current_a;
            }
        }
    }
    (thread_cpu_s() - t0, checksum)
}

/// Simulated seconds per CPU second (settling included) and checksums of `runs.0` runs of
/// `a` and `runs.1` of `b`, each the best of [`ROUNDS`] passes taken in turn.
fn rates((a, b): (&Scenario, &Scenario), runs: (usize, usize), pairs: bool) -> [(f64, f64); 2] {
    let mut out = [(0.0, 0.0); 2];
    let mut best = [f64::INFINITY; 2];
    for _ in 0..ROUNDS {
        for (k, (s, n)) in [(a, runs.0), (b, runs.1)].into_iter().enumerate() {
            let (cpu_s, checksum) = pass(s, n, pairs);
            best[k] = best[k].min(cpu_s);
            out[k] = (
                n as f64 * (s.file.duration_s + s.settle_s()) / best[k],
                checksum,
            );
        }
    }
    out
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let only = std::env::args().find_map(|a| match a.as_str() {
        "switching" => Some(Fidelity::Switching),
        "averaged" => Some(Fidelity::Averaged),
        _ => None,
    });
    let six_step = Scenario::case(3).unwrap();
    let foc =
        Scenario::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/foc-vesc-hub.toml"))
            .unwrap();
    for (fidelity, runs) in [(Fidelity::Switching, 40), (Fidelity::Averaged, 200)] {
        if only.is_some_and(|f| f != fidelity) {
            continue;
        }
        let (mut six_step_at, mut foc_at) = (six_step.clone(), foc.clone());
        six_step_at.set_fidelity(fidelity);
        foc_at.set_fidelity(fidelity);
        for pairs in [true, false] {
            let how = if pairs {
                "interleaved pairs"
            } else {
                "one run at a time"
            };
            let [(rate, checksum), (foc_rate, foc_checksum)] =
                rates((&six_step_at, &foc_at), (runs, runs / 2), pairs);
            println!(
                "{:<10} step {:>4.0} µs, {how}: {rate:>8.1} simulated s per CPU s (settling included; checksum {checksum:.3})",
                fidelity.as_str(),
                fidelity.default_step_s() * 1e6,
            );
            println!(
                "{:<10} step {:>4.0} µs, FOC (foc-vesc-hub), {how}: {foc_rate:>8.1} simulated s per CPU s ({:.2}× the six-step drive; checksum {foc_checksum:.3})",
                fidelity.as_str(),
                foc_at.step_s() * 1e6,
                foc_rate / rate
            );
        }
    }
    if quick {
        return;
    }
    let jobs = std::thread::available_parallelism().map_or(1, |n| n.get());
    let root = std::env::temp_dir().join(format!("drive-sim-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let started = Instant::now();
    let mut total_runs = 0;
    for n in 1..=6 {
        let s = Scenario::case(n).unwrap();
        let out = root.join(format!("case{n}"));
        let t0 = Instant::now();
        dataset::generate(
            &GenerateOptions {
                scenario: &s,
                runs: s.file.runs,
                jobs,
                out: Path::new(&out),
            },
            &AtomicBool::new(false),
            &|| {},
        )
        .unwrap();
        total_runs += s.file.runs;
        println!(
            "case {n}: {:>5} runs in {:>6.1} s wall ({jobs} jobs)",
            s.file.runs,
            t0.elapsed().as_secs_f64()
        );
        std::fs::remove_dir_all(&out).unwrap();
    }
    println!(
        "all six cases: {total_runs} runs in {:.1} s wall with {jobs} jobs",
        started.elapsed().as_secs_f64()
    );
    let _ = std::fs::remove_dir_all(&root);
}
