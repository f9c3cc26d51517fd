//! End to end: drive-sim datasets → train (both modes) → export → the runtime loads the table
//! → finite metrics; interrupt + resume equals an uninterrupted run; bad input is refused by
//! the CLI with a clear message and nothing written.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};

use drive_sim::Scenario;
use drive_sim::dataset::{GenerateOptions, generate};
use pushsense_shared::weight_table::{InputSignal, OutputKind};
use trainer::config::{TargetMode, TrainConfig};
use trainer::data::Corpus;
use trainer::export::{compare, table};
use trainer::model::EpochRecord;
use trainer::train::{Problem, Progress, Quiet, TrainError};

mod common;
use common::with_flags;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("trainer-e2e-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn dataset(dir: &Path, case: u32, runs: usize) -> PathBuf {
    let scenario = Scenario::case(case).unwrap();
    let out = dir.join(format!("case{case}"));
    generate(
        &GenerateOptions {
            scenario: &scenario,
            runs,
            jobs: 2,
            out: &out,
        },
        &AtomicBool::new(false),
        &|| {},
    )
    .unwrap();
    out
}

/// The corpus of one dataset for `cfg`.
fn corpus_of(dir: &Path, cfg: &TrainConfig) -> Corpus {
    Corpus::load(&[dir.to_owned()], &cfg.signals(), &cfg.output_kinds()).unwrap()
}

/// `cfg` trained on `corpus` from scratch, quietly (checkpoints at `checkpoint`).
fn trained(cfg: &TrainConfig, corpus: &Corpus, checkpoint: &Path) -> trainer::model::TrainedModel {
    Problem::new(cfg, corpus)
        .unwrap()
        .train(None, checkpoint, &AtomicBool::new(false), &mut Quiet)
        .unwrap()
}

/// `problem` trained from the warm start `start` (checkpoints at `checkpoint`).
fn fine_tune(
    problem: &Problem,
    start: trainer::train::Checkpoint,
    checkpoint: &Path,
) -> trainer::model::TrainedModel {
    problem
        .train(Some(start), checkpoint, &AtomicBool::new(false), &mut Quiet)
        .unwrap()
}

/// The model a warm start `start` of `problem` from `init` is, before any training.
fn warm_model(
    problem: &Problem,
    start: &trainer::train::Checkpoint,
    init: &trainer::model::TrainedModel,
) -> trainer::model::TrainedModel {
    trainer::model::TrainedModel {
        params: start.params.clone(),
        normalisation: problem.norm.clone(),
        shape: problem.shape(),
        config: problem.config.clone(),
        ..init.clone()
    }
}

/// The largest |a − b| over two models' per-sample outputs.
fn largest_difference(a: &[Vec<f32>], b: &[Vec<f32>]) -> f32 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).abs()))
        .fold(0.0f32, f32::max)
}

fn tiny(mode: TargetMode) -> TrainConfig {
    TrainConfig {
        mode,
        hidden: 8,
        layers: 2,
        max_epochs: 2,
        batch_size: 4,
        learning_rate: 0.01,
        ..TrainConfig::default()
    }
}

#[test]
fn train_export_evaluate_both_modes() {
    let dir = scratch("pipeline");
    let data = dataset(&dir, 6, 12);
    for mode in [TargetMode::Streaming, TargetMode::Window] {
        let cfg = tiny(mode);
        let corpus = corpus_of(&data, &cfg);
        let problem = Problem::new(&cfg, &corpus).unwrap();
        let initial = problem.validation_loss(&problem.shape().init(cfg.seed));
        let model = problem
            .train(
                None,
                &dir.join("ck.json"),
                &AtomicBool::new(false),
                &mut Quiet,
            )
            .unwrap();
        assert_eq!(model.history.len(), 2);
        assert!(
            model.best_val_loss < initial,
            "{mode:?}: validation loss {} not below the initial {initial}",
            model.best_val_loss
        );
        let bytes = table(&model).unwrap();
        let rt = pushsense_core::Model::from_bytes(&bytes).unwrap();
        assert_eq!(rt.architecture().hidden, 8);
        assert_eq!(rt.architecture().mode, cfg.runtime_mode());
        let c = compare(&model, &bytes, &corpus, &model.split.test, "test".into(), 2).unwrap();
        for m in [&c.float, &c.fixed] {
            assert_eq!(m.runs, model.split.test.len());
            assert_eq!(m.windows, 10 * m.runs);
            assert!(m.window_rmse_n.is_finite() && m.window_rmse_n > 0.0);
            assert!(m.normalised_window_mse.is_some_and(f64::is_finite));
            assert!((0.0..=1.0).contains(&m.windows_within_20n));
            assert_eq!(m.pushes, m.runs, "one push per run in case 6");
        }
        // Fixed point follows the float model closely even for an untrained-ish model.
        assert!(
            (c.fixed.window_rmse_n - c.float.window_rmse_n).abs() < 1.0,
            "{mode:?}: float {} vs fixed {}",
            c.float.window_rmse_n,
            c.fixed.window_rmse_n
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Sets the stop flag after `after` batches.
struct StopAfter<'a> {
    stop: &'a AtomicBool,
    after: usize,
    seen: usize,
}

impl Progress for StopAfter<'_> {
    fn epoch_start(&mut self, _: usize, _: usize, _: usize) {}
    fn batch(&mut self, _: f64) {
        self.seen += 1;
        if self.seen == self.after {
            self.stop.store(true, Ordering::Relaxed);
        }
    }
    fn epoch_end(&mut self, _: &EpochRecord) {}
}

#[test]
fn interrupted_and_resumed_training_equals_an_uninterrupted_one() {
    let dir = scratch("resume");
    let data = dataset(&dir, 5, 12);
    let cfg = tiny(TargetMode::Window);
    let corpus = Corpus::load(&[data], &cfg.signals(), &cfg.output_kinds()).unwrap();
    let problem = Problem::new(&cfg, &corpus).unwrap();
    let ck = dir.join("ck.json");
    let whole = problem
        .train(None, &ck, &AtomicBool::new(false), &mut Quiet)
        .unwrap();
    std::fs::remove_file(&ck).unwrap();
    // Stop in the middle of the second epoch.
    let per_epoch = (problem.split.train.len() * 10).div_ceil(cfg.batch_size);
    let stop = AtomicBool::new(false);
    let err = problem
        .train(
            None,
            &ck,
            &stop,
            &mut StopAfter {
                stop: &stop,
                after: per_epoch + 4,
                seen: 0,
            },
        )
        .unwrap_err();
    assert!(matches!(err, TrainError::Interrupted { .. }), "{err}");
    let resumed = trainer::train::Checkpoint::load(&ck, &cfg, &corpus.id()).unwrap();
    assert_eq!((resumed.epoch, resumed.next_batch), (1, 4));
    let other = TrainConfig {
        hidden: 9,
        ..cfg.clone()
    };
    assert!(trainer::train::Checkpoint::load(&ck, &other, &corpus.id()).is_err());
    let done = problem
        .train(Some(resumed), &ck, &AtomicBool::new(false), &mut Quiet)
        .unwrap();
    assert_eq!(done.params, whole.params);
    assert_eq!(done.best_val_loss, whole.best_val_loss);
    let _ = std::fs::remove_dir_all(&dir);
}

fn trainer_cli<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_input_is_refused_and_nothing_is_written() {
    let dir = scratch("bad");
    let good = dataset(&dir, 6, 12);
    let out = dir.join("model");
    let train = |data: &Path, extra: &[&Path]| {
        let mut args = vec![
            "train".as_ref(),
            "--data".as_ref(),
            data.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ];
        if let Some(cfg) = extra.first() {
            args.push("--config".as_ref());
            args.push(cfg.as_os_str());
        }
        trainer_cli::<&std::ffi::OsStr>(&args)
    };

    // Missing dataset.
    let (ok, err) = train(&dir.join("nope"), &[]);
    assert!(!ok && err.contains("nope"), "{err}");

    // Corrupt manifest.
    let corrupt = dir.join("corrupt");
    std::fs::create_dir(&corrupt).unwrap();
    for f in ["inputs.npy", "truth.npy"] {
        std::fs::copy(good.join(f), corrupt.join(f)).unwrap();
    }
    std::fs::write(corrupt.join("manifest.json"), "{ not json").unwrap();
    let (ok, err) = train(&corrupt, &[]);
    assert!(!ok && err.contains("manifest.json"), "{err}");

    // NaN in the inputs: the last sample of the last run, channel 0.
    let nan = dir.join("nan");
    std::fs::create_dir(&nan).unwrap();
    for f in ["inputs.npy", "truth.npy", "manifest.json"] {
        std::fs::copy(good.join(f), nan.join(f)).unwrap();
    }
    let mut bytes = std::fs::read(nan.join("inputs.npy")).unwrap();
    let at = bytes.len() - 16;
    bytes[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(nan.join("inputs.npy"), bytes).unwrap();
    let (ok, err) = train(&nan, &[]);
    assert!(
        !ok && err.contains("run 11, sample 999, channel dc_current_a"),
        "{err}"
    );

    // Unknown config key.
    let cfg = dir.join("cfg.toml");
    std::fs::write(&cfg, "hidden = 8\nlearning_rat = 0.1\n").unwrap();
    let (ok, err) = train(&good, &[&cfg]);
    assert!(!ok && err.contains("learning_rat"), "{err}");

    // Empty split: 3 runs cannot fill train, validation and test.
    let few = dataset(&scratch("few"), 6, 3);
    let (ok, err) = train(&few, &[]);
    assert!(!ok && err.contains("split is empty"), "{err}");

    // Mismatched datasets: another generator version.
    let other = dir.join("other");
    std::fs::create_dir(&other).unwrap();
    for f in ["inputs.npy", "truth.npy"] {
        std::fs::copy(good.join(f), other.join(f)).unwrap();
    }
    let manifest = std::fs::read_to_string(good.join("manifest.json")).unwrap();
    let changed = manifest.replacen("\"drive-sim ", "\"drive-sim 9.9-", 1);
    assert_ne!(changed, manifest);
    std::fs::write(other.join("manifest.json"), &changed).unwrap();
    let (ok, err) = trainer_cli(&[
        "train".as_ref(),
        "--data".as_ref(),
        good.as_os_str(),
        other.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert!(!ok && err.contains("generator"), "{err}");
    // A recorded dataset (a real drive's log, imported) mixes with simulated ones: only its
    // sample rate and run length must agree.
    let recorded = dir.join("recorded");
    std::fs::create_dir(&recorded).unwrap();
    for f in ["inputs.npy", "truth.npy"] {
        std::fs::copy(good.join(f), recorded.join(f)).unwrap();
    }
    let as_recorded = changed
        .replacen("\"sampling\": \"mean\"", "\"sampling\": \"recorded\"", 1)
        .replacen(
            "\"fidelity\": \"switching\"",
            "\"fidelity\": \"recorded\"",
            1,
        );
    assert!(as_recorded.contains("\"sampling\": \"recorded\""));
    std::fs::write(recorded.join("manifest.json"), as_recorded).unwrap();
    let signals = [InputSignal::DcCurrent, InputSignal::DcVoltage];
    let both = Corpus::load(
        &[good.clone(), recorded.clone()],
        &signals,
        &[OutputKind::Force],
    );
    assert!(both.is_ok(), "{:?}", both.err());

    // An identification's table into a directory that does not exist: refused before the
    // fit, naming the directory.
    for command in ["identify", "identify-platform"] {
        let table = dir.join("no-such-dir").join("t.table");
        let (ok, err) = trainer_cli(&[
            command.as_ref(),
            "--data".as_ref(),
            good.as_os_str(),
            "--out".as_ref(),
            table.as_os_str(),
        ]);
        assert!(
            !ok && err.contains("no-such-dir") && err.contains("does not exist"),
            "{command}: {err}"
        );
    }

    assert!(!out.exists(), "a failed training wrote {}", out.display());
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("model"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");

    // Export of a missing model directory.
    let (ok, err) = trainer_cli(&["export".as_ref(), out.as_os_str()]);
    assert!(!ok && err.contains("model.json"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cli_train_export_eval_report() {
    let dir = scratch("cli");
    let data = dataset(&dir, 6, 12);
    let cfg = dir.join("tiny.toml");
    std::fs::write(
        &cfg,
        "hidden = 8\nlayers = 1\nmax_epochs = 2\nbatch_size = 4\n",
    )
    .unwrap();
    // The output's parent does not exist yet.
    let model = dir.join("nested/model");
    let (ok, err) = trainer_cli(&[
        "train".as_ref(),
        "--data".as_ref(),
        data.as_os_str(),
        "--config".as_ref(),
        cfg.as_os_str(),
        "--out".as_ref(),
        model.as_os_str(),
    ]);
    assert!(ok, "{err}");
    assert!(model.join("model.json").exists());
    assert!(!dir.join("nested/model.checkpoint.json").exists());
    let (ok, err) = trainer_cli(&["export".as_ref(), model.as_os_str()]);
    assert!(ok, "{err}");
    let table = std::fs::read(model.join("model.pstable")).unwrap();
    pushsense_core::Model::from_bytes(&table).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(["eval".as_ref(), model.as_os_str(), "--json".as_ref()])
        .args(["--data".as_ref(), data.as_os_str()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let c: trainer::export::Comparison = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(c.fixed.runs, 12);
    assert!(c.fixed.window_rmse_n.is_finite());
    let report = dir.join("report");
    let (ok, err) = trainer_cli(&[
        "report".as_ref(),
        model.as_os_str(),
        "--out".as_ref(),
        report.as_os_str(),
    ]);
    assert!(ok, "{err}");
    for f in [
        "loss.png",
        "estimates.png",
        "error_histogram.png",
        "summary.md",
    ] {
        assert!(report.join(f).exists(), "{f}");
    }
    // One array-job share of the search (trial 0 only) on a one-epoch budget, then --collect.
    let search = dir.join("search");
    let (ok, err) = trainer_cli(&[
        "search".as_ref(),
        "--data".as_ref(),
        data.as_os_str(),
        "--config".as_ref(),
        cfg.as_os_str(),
        "--grid=small".as_ref(),
        "--trial=0/36".as_ref(),
        "--max-epochs=1".as_ref(),
        "--out".as_ref(),
        search.as_os_str(),
    ]);
    assert!(ok, "{err}");
    let trial: trainer::search::TrialResult =
        serde_json::from_slice(&std::fs::read(search.join("trial-000.json")).unwrap()).unwrap();
    assert_eq!((trial.trial.hidden, trial.epochs), (16, 1));
    assert_eq!(
        std::fs::read_dir(&search).unwrap().count(),
        1,
        "no checkpoint left"
    );
    let (ok, err) = trainer_cli(&[
        "search".as_ref(),
        "--collect".as_ref(),
        "--out".as_ref(),
        search.as_os_str(),
    ]);
    assert!(ok, "{err}");
    assert!(search.join("summary.md").exists());
    let (ok, err) = trainer_cli(&[
        "search".as_ref(),
        "--data".as_ref(),
        data.as_os_str(),
        "--max-epochs=0".as_ref(),
        "--out".as_ref(),
        search.as_os_str(),
    ]);
    assert!(!ok && err.contains("--max-epochs"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn fine_tuning_starts_from_the_init_models_function_under_the_new_datas_normalisation() {
    let dir = scratch("init");
    let (d1, d2) = (dataset(&dir, 1, 8), dataset(&dir, 5, 8));
    let cfg = tiny(TargetMode::Streaming);
    let (c1, c2) = (corpus_of(&d1, &cfg), corpus_of(&d2, &cfg));
    let first = trained(&cfg, &c1, &dir.join("ck1.json"));
    let second = Problem::new(&cfg, &c2).unwrap();
    assert_ne!(
        second.norm, first.normalisation,
        "another data set, other statistics"
    );
    let start = second.start_from(&first).unwrap();
    assert_eq!(start.epoch, 0);
    // The warm start under the new normalisation computes what the init model computes.
    let warm = warm_model(&second, &start, &first);
    let run = trainer::data::RunRef { source: 0, run: 0 };
    let n = cfg.signals().len();
    let raw: Vec<Vec<f32>> = c2.inputs(run).chunks_exact(n).map(|x| x.to_vec()).collect();
    let reference = first.float_model().run(&raw);
    let worst = |m: &trainer::model::TrainedModel| {
        largest_difference(&reference, &m.float_model().run(&raw))
    };
    assert!(
        worst(&warm) < 1e-2,
        "outputs differ by up to {} N",
        worst(&warm)
    );
    // Reusing the parameters as they are under the new statistics would not.
    let naive = trainer::model::TrainedModel {
        normalisation: second.norm.clone(),
        ..first.clone()
    };
    assert!(worst(&naive) > 1.0, "{} N", worst(&naive));
    // Fine-tuning from it trains on (one epoch).
    let tuned = fine_tune(&second, start, &dir.join("ck2.json"));
    assert!(tuned.history[0].val_loss.is_finite());
    // Another architecture is refused, naming what differs.
    let wider = TrainConfig {
        hidden: 16,
        ..cfg.clone()
    };
    let other = Problem::new(&wider, &c2).unwrap();
    let err = other.start_from(&first).unwrap_err().to_string();
    assert!(err.contains("--init model: its shape"), "{err}");
    // An input the init model does not read joins with zero weights (in any position): the
    // widened model still computes the init model's function.
    let more = TrainConfig {
        inputs: vec![
            "motor_current".into(),
            "dc_current".into(),
            "dc_voltage".into(),
        ],
        ..cfg.clone()
    };
    let c2_more = corpus_of(&d2, &more);
    let widened = Problem::new(&more, &c2_more).unwrap();
    let start = widened.start_from(&first).unwrap();
    let warm = warm_model(&widened, &start, &first);
    let raw_more: Vec<Vec<f32>> = c2_more
        .inputs(run)
        .chunks_exact(3)
        .map(|x| x.to_vec())
        .collect();
    assert_eq!((raw_more[7][1], raw_more[7][2]), (raw[7][0], raw[7][1]));
    let widened_worst = largest_difference(&reference, &warm.float_model().run(&raw_more));
    assert!(
        widened_worst < 1e-2,
        "outputs differ by up to {widened_worst} N"
    );
    // It has learnt from the new input after a fine-tuning epoch.
    let tuned = fine_tune(&widened, start, &dir.join("ck3.json"));
    assert!(tuned.params[..4 * 8].iter().any(|&w| w != 0.0));
    // A training that lacks one of the init model's inputs is refused, naming it.
    let fewer = TrainConfig {
        inputs: vec!["dc_current".into()],
        ..cfg.clone()
    };
    let c2_fewer = corpus_of(&d2, &fewer);
    let err = Problem::new(&fewer, &c2_fewer)
        .unwrap()
        .start_from(&first)
        .unwrap_err()
        .to_string();
    assert!(err.contains("DcVoltage"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn masked_samples_are_held_and_scored_nowhere_whatever_they_hold() {
    use pushsense_shared::motor_flags::{DRIVE_FAULT, STALE};
    let dir = scratch("masks");
    let src = dataset(&dir, 2, 8);
    // Whatever a faulted drive reports; a stale stretch (its signals NaN, the bridge's
    // convention); an unflagged infinity (the recorder flags it STALE, a hand-made file may
    // not) — in two versions that differ only in what the masked samples hold.
    let (a, b) = (dir.join("a"), dir.join("b"));
    for (out, fault, inf) in [(&a, 1.0e6, f32::INFINITY), (&b, -3.0e5, f32::NEG_INFINITY)] {
        let flagged = [
            (0, 100..150, DRIVE_FAULT, fault),
            (3, 2000..2010, STALE, f32::NAN),
            (5, 77..78, 0, inf),
        ];
        with_flags(&src, out, &flagged);
    }
    let cfg = tiny(TargetMode::Streaming);
    let (ca, cb) = (corpus_of(&a, &cfg), corpus_of(&b, &cfg));
    assert_eq!((ca.sources[0].masked, cb.sources[0].masked), (61, 61));
    let (ma, mb) = (
        trained(&cfg, &ca, &dir.join("ck-a.json")),
        trained(&cfg, &cb, &dir.join("ck-b.json")),
    );
    // What the masked samples held changes nothing: statistics, training, scores.
    assert_eq!(ma.normalisation, mb.normalisation);
    assert_eq!(ma.params, mb.params);
    assert!(
        ma.history
            .iter()
            .all(|e| e.train_loss.is_finite() && e.val_loss.is_finite())
    );
    let all = ca.all_runs();
    let (est, _) = trainer::evaluate::float_estimates(&ma, &ca, &all, 2).unwrap();
    let masked_run = all.iter().position(|r| r.run == 0).unwrap();
    assert!(est[masked_run][100..150].iter().all(|e| e.is_nan()));
    assert!(est[masked_run][..100].iter().all(|e| e.is_finite()));
    let table = table(&ma).unwrap();
    let c = compare(&ma, &table, &ca, &all, "masked".into(), 2).unwrap();
    let cb_scores = compare(&mb, &table, &cb, &all, "masked".into(), 2).unwrap();
    assert!(c.fixed.window_rmse_n.is_finite() && c.float.window_rmse_n.is_finite());
    assert_eq!(
        c.fixed.windows,
        8 * (ca.samples / 100),
        "every window has an answer"
    );
    assert_eq!(
        (c.float.window_rmse_n, c.fixed.window_rmse_n),
        (cb_scores.float.window_rmse_n, cb_scores.fixed.window_rmse_n)
    );
    // An unflagged NaN is a signal the data lack: refused, naming run and sample.
    let missing = dir.join("missing");
    with_flags(&src, &missing, &[(2, 5..6, 0, f32::NAN)]);
    let err = Corpus::load(&[missing], &cfg.signals(), &cfg.output_kinds()).unwrap_err();
    assert!(
        err.to_string().contains("run 2") && err.to_string().contains("sample 5"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The speed-change input (the shaft's acceleration, rpm per sample) is computed alike where
/// the trainer reads a dataset and where the runtime reads samples: a model reading it, on a
/// dataset with masked stretches, gives bit-identical estimates through the trainer's
/// fixed-point scoring (the corpus's inputs) and through `pushsense-eval`'s session path (the
/// estimator's own previous speed), NaN at the same samples; and the input is what it says.
#[test]
fn the_speed_change_input_is_the_same_on_the_trainers_and_the_runtimes_path() {
    use pushsense_shared::motor_flags::{DRIVE_FAULT, STALE};
    let dir = scratch("speed-change");
    let src = dataset(&dir, 3, 10);
    let data = dir.join("flagged");
    with_flags(
        &src,
        &data,
        &[
            (1, 300..340, DRIVE_FAULT, 5.0e4),
            (2, 900..905, STALE, f32::NAN),
        ],
    );
    let cfg = TrainConfig {
        inputs: vec!["dc_current".into(), "speed".into(), "speed_change".into()],
        max_epochs: 1,
        ..tiny(TargetMode::Streaming)
    };
    let corpus = corpus_of(&data, &cfg);
    let run = trainer::data::RunRef { source: 0, run: 2 };
    let x: Vec<&[f32]> = corpus.inputs(run).chunks_exact(3).collect();
    assert_eq!(x[0][2], 0.0, "no previous sample");
    assert_eq!(x[10][2], x[10][1] - x[9][1]);
    assert!(x[902][2].is_nan(), "masked");
    assert_eq!(
        x[905][2],
        x[905][1] - x[899][1],
        "from the last unmasked sample"
    );
    let model = trained(&cfg, &corpus, &dir.join("ck.json"));
    let bytes = table(&model).unwrap();
    let (trainer_path, _, _) = trainer::evaluate::fixed_estimates(
        &bytes,
        model.normalisation.scoring_std(),
        &corpus,
        &corpus.all_runs(),
        2,
    )
    .unwrap();
    let dataset = pushsense_shared::dataset::Dataset::open(&data).unwrap();
    let session = pushsense_eval::evaluate_model(
        pushsense_core::Model::from_bytes(&bytes).unwrap(),
        &dataset,
    )
    .unwrap();
    let bits = |runs: &[Vec<f32>]| -> Vec<Vec<u32>> {
        runs.iter()
            .map(|r| r.iter().map(|v| v.to_bits()).collect())
            .collect()
    };
    assert_eq!(bits(&trainer_path), bits(&session.estimates));
    assert!(trainer_path[1][300..340].iter().all(|e| e.is_nan()));
    assert!(trainer_path[1][340..].iter().all(|e| e.is_finite()));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `trainer train --init models/default --config trainer/configs/finetune.toml`: the shipped
/// model, widened by the drive's signed Iq and the speed's change (zero weights), computes its
/// own function on new data under the new normalisation, and trains on.
#[test]
fn fine_tuning_starts_from_the_shipped_default_with_the_drives_iq_and_acceleration_added() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let shipped = trainer::model::TrainedModel::load(&root.join("models/default")).unwrap();
    let cfg = TrainConfig {
        max_epochs: 1,
        ..TrainConfig::load(&root.join("trainer/configs/finetune.toml")).unwrap()
    };
    assert_eq!(cfg.inputs[3..], ["motor_current", "speed_change"]);
    let dir = scratch("shipped-init");
    let data = dataset(&dir, 4, 10);
    let corpus = corpus_of(&data, &cfg);
    let problem = Problem::new(&cfg, &corpus).unwrap();
    let start = problem.start_from(&shipped).unwrap();
    let warm = warm_model(&problem, &start, &shipped);
    let run = trainer::data::RunRef { source: 0, run: 0 };
    let raw: Vec<Vec<f32>> = corpus
        .inputs(run)
        .chunks_exact(5)
        .map(|x| x.to_vec())
        .collect();
    let without_new: Vec<Vec<f32>> = raw.iter().map(|x| x[..3].to_vec()).collect();
    let worst = largest_difference(
        &shipped.float_model().run(&without_new),
        &warm.float_model().run(&raw),
    );
    assert!(
        worst < 1e-2,
        "the widened default differs by up to {worst} N"
    );
    let tuned = fine_tune(&problem, start, &dir.join("ck.json"));
    assert!(tuned.history[0].val_loss.is_finite());
    assert!(table(&tuned).is_ok(), "it exports");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A recorded robot (what `pushsense record` writes of one: no run parameters, the robot's
/// mass, one flags channel per motor) trains like a simulated one: the trainer masks its
/// flagged samples, reads the recorded mass as the model's mass input, and fine-tunes the
/// shipped robot model (`models/robot-imu`) from the very function it computes.
#[test]
fn a_recorded_robot_fine_tunes_the_shipped_robot_model_with_its_mass_and_masks() {
    use drive_sim::dataset::generate_robot;
    use drive_sim::robot::RobotScenario;
    use pushsense_shared::dataset::{DatasetWriter, RobotDataset};
    use pushsense_shared::motor_flags::STALE;
    use pushsense_shared::recording::{Recording, RunCutter, recorded_robot_manifest};
    use pushsense_shared::robot::{INPUTS_PER_MODULE, platform_truth_of_row};

    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = scratch("recorded-robot");
    let mut s = RobotScenario::load(&root.join("drive-sim/scenarios/robot-mixed.toml")).unwrap();
    s.file.duration_s = 1.0;
    let sim = dir.join("sim");
    generate_robot(&s, 8, 2, &sim, &AtomicBool::new(false), &|| {}).unwrap();
    let sim = RobotDataset::open(&sim).unwrap();
    let (runs, samples) = (sim.manifest.runs, sim.manifest.samples_per_run);
    let modules = sim.robot().modules;
    // The simulated runs as one recording: each run a life of consecutive samples, a gap
    // between; run 1's drive 0 stale (NaN) for 50 samples.
    let mut cut = RunCutter::for_robot(samples, modules);
    for run in 0..runs {
        for k in 0..samples {
            let mut sample = sim.sample(run, k);
            sample.seq = (run * (samples + 1) + k) as u64;
            if run == 1 && (100..150).contains(&k) {
                sample.channels[0].flags |= STALE;
                sample.channels[0].dc_current_a = f32::NAN;
                sample.channels[0].motor_current_a = f32::NAN;
            }
            let command = &sim.inputs.row(run, k)[modules * INPUTS_PER_MODULE..][..3];
            let truth = platform_truth_of_row(sim.truth.row(run, k));
            cut.push_robot(&sample, command.try_into().unwrap(), Some(&truth));
        }
    }
    let (inputs, truth, flags, report) = cut.finish();
    assert_eq!(
        (report.runs, report.samples_flagged),
        (runs, 50),
        "{report:?}"
    );
    let mass_kg = 93.0;
    let recording = Recording {
        generator: "test".into(),
        sample_rate_hz: sim.manifest.sample_rate_hz,
        runs,
        per_run: samples,
        scenario_toml: s.text.clone(),
    };
    let manifest = recorded_robot_manifest(
        recording,
        modules,
        sim.manifest.drive.clone(),
        sim.robot().parameters.clone(),
        mass_kg,
    );
    let recorded = dir.join("recorded");
    DatasetWriter::begin(&recorded)
        .unwrap()
        .finish(&inputs, &truth, Some(&flags), &manifest)
        .unwrap();

    let shipped = trainer::model::TrainedModel::load(&root.join("models/robot-imu")).unwrap();
    let cfg = TrainConfig {
        max_epochs: 1,
        ..TrainConfig::load(&root.join("trainer/configs/robot-imu.toml")).unwrap()
    };
    let corpus = corpus_of(&recorded, &cfg);
    assert_eq!(corpus.sources[0].masked, 50);
    let n = cfg.signals().len();
    let mass_at = cfg
        .signals()
        .iter()
        .position(|s| *s == InputSignal::RobotMass);
    let run = trainer::data::RunRef { source: 0, run: 0 };
    let raw: Vec<Vec<f32>> = corpus
        .inputs(run)
        .chunks_exact(n)
        .map(|x| x.to_vec())
        .collect();
    assert!(raw.iter().all(|x| x[mass_at.unwrap()] == mass_kg as f32));
    // One robot, one mass: refused from scratch (nothing to z-score it with), kept at the
    // shipped model's statistics when fine-tuning it.
    let Err(err) = Problem::new(&cfg, &corpus) else {
        panic!("a constant mass is z-scored from scratch");
    };
    assert!(
        err.to_string().contains("robot_mass_kg is constant"),
        "{err}"
    );
    let problem = Problem::with_init(&cfg, &corpus, Some(&shipped)).unwrap();
    let at = mass_at.unwrap();
    let (shipped_norm, norm) = (&shipped.normalisation, &problem.norm);
    assert_eq!(
        (norm.input_mean[at], norm.input_std[at]),
        (shipped_norm.input_mean[at], shipped_norm.input_std[at])
    );
    assert_eq!(
        (norm.input_min[at], norm.input_max[at]),
        (shipped_norm.input_min[at], shipped_norm.input_max[at]),
        "93 kg lies inside the shipped range"
    );
    assert_ne!(
        norm.input_mean[0], shipped_norm.input_mean[0],
        "the rest is the data's"
    );
    let start = problem.start_from(&shipped).unwrap();
    let warm = warm_model(&problem, &start, &shipped);
    let worst = largest_difference(
        &shipped.float_model().run(&raw),
        &warm.float_model().run(&raw),
    );
    assert!(worst < 1e-2, "the warm start differs by up to {worst} N");
    let tuned = fine_tune(&problem, start, &dir.join("ck.json"));
    assert!(tuned.history[0].val_loss.is_finite());
    assert!(table(&tuned).is_ok(), "it exports");
    std::fs::remove_dir_all(&dir).unwrap();
}
