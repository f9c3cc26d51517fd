//! Training throughput: one epoch of window-mode training (batch 64, sequence 100, hidden 80,
//! 2 layers, Adam), samples per second; then the same on PyTorch CPU when `python3` has
//! torch (`scripts/pytorch_reference.py bench`, same data, same number of windows).
//!
//! `cargo bench -p trainer --bench train_throughput`; environment: `TRAINER_BENCH_DATA=DIR`
//! uses an existing dataset (default: case 6, `TRAINER_BENCH_RUNS` runs, default 300,
//! generated into a temporary directory), `TRAINER_BENCH_HIDDEN`, `TRAINER_BENCH_THREADS`.

use std::path::PathBuf;
use std::process::Command;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use trainer::config::{TargetMode, TrainConfig};
use trainer::data::Corpus;
use trainer::model::EpochRecord;
use trainer::train::{Problem, Progress};

/// Times the training batches of the epoch (validation excluded).
struct Timer {
    start: Option<Instant>,
    last: Option<Instant>,
    batches: usize,
}

impl Progress for Timer {
    fn epoch_start(&mut self, _: usize, _: usize, _: usize) {
        self.start = Some(Instant::now());
    }
    fn batch(&mut self, _: f64) {
        self.batches += 1;
        self.last = Some(Instant::now());
    }
    fn epoch_end(&mut self, _: &EpochRecord) {}
}

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() {
    let hidden = env("TRAINER_BENCH_HIDDEN", 80);
    let threads = env("TRAINER_BENCH_THREADS", 2);
    let tmp = std::env::temp_dir().join(format!("trainer-bench-{}", std::process::id()));
    let data: PathBuf = match std::env::var_os("TRAINER_BENCH_DATA") {
        Some(d) => d.into(),
        None => {
            let runs = env("TRAINER_BENCH_RUNS", 300);
            let scenario = drive_sim::Scenario::case(6).expect("case 6");
            let out = tmp.join("case6");
            drive_sim::dataset::generate(
                &drive_sim::dataset::GenerateOptions {
                    scenario: &scenario,
                    runs,
                    jobs: threads,
                    out: &out,
                },
                &AtomicBool::new(false),
                &|| {},
            )
            .expect("generating the benchmark dataset");
            out
        }
    };
    let cfg = TrainConfig {
        mode: TargetMode::Window,
        hidden,
        layers: 2,
        batch_size: 64,
        max_epochs: 1,
        threads,
        ..TrainConfig::default()
    };
    let corpus = Corpus::load(
        std::slice::from_ref(&data),
        &cfg.signals(),
        &cfg.output_kinds(),
    )
    .expect("dataset");
    let problem = Problem::new(&cfg, &corpus).expect("split");
    let windows = problem.split.train.len() * (corpus.samples / 100);
    let mut timer = Timer {
        start: None,
        last: None,
        batches: 0,
    };
    let ck = tmp.join("bench.checkpoint.json");
    std::fs::create_dir_all(&tmp).expect("temp dir");
    let model = problem
        .train(None, &ck, &AtomicBool::new(false), &mut timer)
        .expect("training");
    let seconds = (timer.last.unwrap() - timer.start.unwrap()).as_secs_f64();
    println!(
        "trainer (matrixmultiply, {threads} threads): hidden {hidden}, 2 layers, batch 64, sequence 100: \
         {} steps, {windows} windows in {seconds:.2} s = {:.1} ms/step, {:.0} samples/s (loss {:.3e})",
        timer.batches,
        1000.0 * seconds / timer.batches as f64,
        (windows * 100) as f64 / seconds,
        model.history[0].train_loss
    );
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/pytorch_reference.py");
    let has_torch = Command::new("python3")
        .args(["-c", "import torch"])
        .output()
        .is_ok_and(|o| o.status.success());
    if has_torch {
        let out = Command::new("python3")
            .arg(script)
            .args(["bench", "--data"])
            .arg(&data)
            .args([
                "--hidden",
                &hidden.to_string(),
                "--threads",
                &threads.to_string(),
                "--max-windows",
                &windows.to_string(),
            ])
            .output()
            .expect("running python3");
        println!(
            "pytorch: {}{}",
            String::from_utf8_lossy(&out.stdout).trim(),
            String::from_utf8_lossy(&out.stderr).trim()
        );
    } else {
        println!("pytorch: python3 has no torch; skipped");
    }
    let _ = std::fs::remove_dir_all(&tmp);
}
