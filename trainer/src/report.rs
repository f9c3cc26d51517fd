//! `trainer report`: PNG plots (plotters) and a Markdown summary of an exported model.
//!
//! * `loss.png`: training and validation loss per epoch (log scale).
//! * `estimates.png`: true force, label, float and fixed-point estimates over several test runs.
//! * `error_histogram.png`: fixed-point window errors (N).
//! * `direction.png` (push-vector model): polar plot of the fixed point's p95 direction error
//!   per push angle, one curve per scored set.
//! * `summary.md`: architecture, training, float-vs-fixed metrics table.
//!
//! Text needs a TrueType font (registered by [`drive_sim::plot::text_available`]); without one
//! the plots are drawn without text.

use std::fmt;
use std::path::{Path, PathBuf};

use plotters::prelude::*;
use pushsense_eval::metrics::WINDOW_LEN;
use pushsense_eval::vector::{AngleSector, DIRECTION_MIN_N};

use crate::data::{Corpus, RunRef};
use crate::export::{Comparison, markdown};
use crate::model::TrainedModel;

/// Plot size in pixels.
const SIZE: (u32, u32) = (1200, 800);

/// Why a report could not be written.
#[derive(Debug)]
pub enum ReportError {
    /// Drawing or encoding failed (plotters' message).
    Draw(String),
    /// A file could not be written.
    Io {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        source: std::io::Error,
    },
}

impl fmt::Display for ReportError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ReportError::Draw(why) => write!(f, "drawing failed: {why}"),
            ReportError::Io { path, source } => write!(f, "{}: {source}", path.display()),
        }
    }
}

impl core::error::Error for ReportError {}

fn draw_err<E: std::fmt::Debug>(e: E) -> ReportError {
    ReportError::Draw(format!("{e:?}"))
}

/// Draws the series' labels (a framed box in the upper right).
fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> Result<(), ReportError> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(draw_err)
}

/// Float and fixed estimates of the runs shown.
pub struct RunTraces<'a> {
    /// The run.
    pub run: RunRef,
    /// Float estimate per sample (streaming) or per window (window mode), N.
    pub float: &'a [f32],
    /// Fixed-point estimate, same shape.
    pub fixed: &'a [f32],
}

/// Loss curves into `path`.
pub fn loss_plot(model: &TrainedModel, path: &Path) -> Result<(), ReportError> {
    let text = drive_sim::plot::text_available();
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let h = &model.history;
    let (lo, hi) = h
        .iter()
        .flat_map(|r| [r.train_loss, r.val_loss])
        .fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
    let mut chart = ChartBuilder::on(&root);
    chart.margin(20).x_label_area_size(50).y_label_area_size(80);
    if text {
        chart.caption("loss per epoch (normalised MSE)", ("sans-serif", 28));
    }
    let mut chart = chart
        .build_cartesian_2d(
            1f64..(h.len().max(2)) as f64,
            (lo * 0.8..hi * 1.25).log_scale(),
        )
        .map_err(draw_err)?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("epoch").y_desc("loss");
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(draw_err)?;
    for (name, color, get) in [
        (
            "train",
            BLUE,
            (|r: &crate::model::EpochRecord| r.train_loss) as fn(_) -> f64,
        ),
        ("validation", RED, |r| r.val_loss),
    ] {
        let s = chart
            .draw_series(LineSeries::new(
                h.iter().map(|r| (r.epoch as f64 + 1.0, get(r))),
                color.stroke_width(2),
            ))
            .map_err(draw_err)?;
        if text {
            s.label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
    }
    if text {
        legend(&mut chart)?;
    }
    root.present().map_err(draw_err)
}

/// Estimates against the truth over the given runs into `path`, one panel per run.
pub fn estimates_plot(
    corpus: &Corpus,
    traces: &[RunTraces<'_>],
    streaming: bool,
    path: &Path,
) -> Result<(), ReportError> {
    let text = drive_sim::plot::text_available();
    let root =
        BitMapBackend::new(path, (SIZE.0, 300 * traces.len().max(1) as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let fs = corpus.sample_rate_hz;
    let panels = root.split_evenly((traces.len().max(1), 1));
    for (panel, t) in panels.iter().zip(traces) {
        let force = corpus.force(t.run);
        let label = corpus.label(t.run);
        let series = |v: &[f32]| -> Vec<(f64, f64)> {
            if streaming {
                v.iter()
                    .enumerate()
                    .map(|(k, &y)| (k as f64 / fs, y as f64))
                    .collect()
            } else {
                // A window estimate holds from its window's last sample on.
                v.iter()
                    .enumerate()
                    .flat_map(|(w, &y)| {
                        let a = ((w + 1) * WINDOW_LEN - 1) as f64 / fs;
                        [(a, y as f64), (a + WINDOW_LEN as f64 / fs, y as f64)]
                    })
                    .collect()
            }
        };
        let (lo, hi) = label
            .iter()
            .chain(force)
            .chain(t.float)
            .chain(t.fixed)
            .fold((f32::MAX, f32::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        let mut chart = ChartBuilder::on(panel);
        chart.margin(10).x_label_area_size(35).y_label_area_size(60);
        if text {
            chart.caption(
                format!(
                    "dataset {} run {}: force (black), label (grey), float (blue), fixed (red)",
                    t.run.source, t.run.run
                ),
                ("sans-serif", 18),
            );
        }
        let mut chart = chart
            .build_cartesian_2d(
                0f64..force.len() as f64 / fs,
                (lo as f64 - 5.0)..(hi as f64 + 5.0),
            )
            .map_err(draw_err)?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.x_desc("time (s)").y_desc("force (N)");
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw().map_err(draw_err)?;
        let whole = |v: &[f32]| -> Vec<(f64, f64)> {
            v.iter()
                .enumerate()
                .map(|(k, &y)| (k as f64 / fs, y as f64))
                .collect()
        };
        chart
            .draw_series(LineSeries::new(whole(label), RGBColor(170, 170, 170)))
            .map_err(draw_err)?;
        chart
            .draw_series(LineSeries::new(whole(force), BLACK.stroke_width(2)))
            .map_err(draw_err)?;
        chart
            .draw_series(LineSeries::new(series(t.float), BLUE))
            .map_err(draw_err)?;
        chart
            .draw_series(LineSeries::new(series(t.fixed), RED))
            .map_err(draw_err)?;
    }
    root.present().map_err(draw_err)
}

/// Histogram of window errors (N) into `path`.
pub fn error_histogram(errors: &[f64], path: &Path) -> Result<(), ReportError> {
    let text = drive_sim::plot::text_available();
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let max = errors.iter().fold(1.0f64, |m, e| m.max(e.abs()));
    let bins = 60usize;
    let width = 2.0 * max / bins as f64;
    let mut counts = vec![0u32; bins];
    for e in errors {
        let b = (((e + max) / width) as usize).min(bins - 1);
        counts[b] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(1);
    let mut chart = ChartBuilder::on(&root);
    chart.margin(20).x_label_area_size(50).y_label_area_size(80);
    if text {
        chart.caption(
            format!("fixed-point window errors, {} windows", errors.len()),
            ("sans-serif", 28),
        );
    }
    let mut chart = chart
        .build_cartesian_2d(-max..max, 0u32..top + top / 10 + 1)
        .map_err(draw_err)?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("estimate − truth (N)").y_desc("windows");
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(draw_err)?;
    chart
        .draw_series(counts.iter().enumerate().map(|(b, &c)| {
            let x0 = -max + b as f64 * width;
            Rectangle::new([(x0, 0), (x0 + width, c)], BLUE.mix(0.6).filled())
        }))
        .map_err(draw_err)?;
    root.present().map_err(draw_err)
}

/// R2's bound on the direction error, degrees (the red ring of [`direction_plot`]).
const R2_DEG: f64 = 10.0;

/// Polar plot into `path`: per named set, the p95 direction error (°, the radius) at each
/// sector's centre angle (the true push's direction); sectors without windows are skipped.
pub fn direction_plot(sets: &[(&str, &[AngleSector])], path: &Path) -> Result<(), ReportError> {
    let text = drive_sim::plot::text_available();
    let root = BitMapBackend::new(path, (900, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let largest = sets
        .iter()
        .flat_map(|(_, s)| s.iter().filter_map(|x| x.p95_deg))
        .fold(2.0 * R2_DEG, f64::max);
    let r = (largest / 10.0).ceil() * 10.0 * 1.1;
    let mut chart = ChartBuilder::on(&root);
    chart.margin(20);
    if text {
        chart.caption(
            format!("p95 direction error (°) by push direction, pushes ≥ {DIRECTION_MIN_N} N; red: R2 ({R2_DEG}°)"),
            ("sans-serif", 22),
        );
    }
    let mut chart = chart.build_cartesian_2d(-r..r, -r..r).map_err(draw_err)?;
    let ring = |radius: f64| -> Vec<(f64, f64)> {
        (0..=72)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 72.0;
                (radius * a.cos(), radius * a.sin())
            })
            .collect()
    };
    let step = (r / 4.0 / 10.0).ceil().max(1.0) * 10.0;
    let mut radius = step;
    while radius < r {
        chart
            .draw_series(LineSeries::new(ring(radius), BLACK.mix(0.2)))
            .map_err(draw_err)?;
        if text {
            chart
                .draw_series([Text::new(
                    format!("{radius:.0}°"),
                    (radius * 0.71, radius * 0.71),
                    ("sans-serif", 16),
                )])
                .map_err(draw_err)?;
        }
        radius += step;
    }
    chart
        .draw_series(LineSeries::new(ring(R2_DEG), RED.stroke_width(2)))
        .map_err(draw_err)?;
    for k in 0..8 {
        let a = k as f64 * std::f64::consts::FRAC_PI_4;
        chart
            .draw_series(LineSeries::new(
                [(0.0, 0.0), (r * a.cos(), r * a.sin())],
                BLACK.mix(0.2),
            ))
            .map_err(draw_err)?;
    }
    for (i, (name, sectors)) in sets.iter().enumerate() {
        let colour = Palette99::pick(i).to_rgba();
        let mut points: Vec<(f64, f64)> = sectors
            .iter()
            .filter_map(|s| {
                let a = s.centre_deg.to_radians();
                s.p95_deg.map(|e| (e * a.cos(), e * a.sin()))
            })
            .collect();
        if let Some(&first) = points.first() {
            points.push(first);
        }
        let series = chart
            .draw_series(LineSeries::new(points.clone(), colour.stroke_width(3)))
            .map_err(draw_err)?;
        if text {
            series
                .label(*name)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour));
        }
        chart
            .draw_series(points.iter().map(|&p| Circle::new(p, 4, colour.filled())))
            .map_err(draw_err)?;
    }
    if text {
        legend(&mut chart)?;
    }
    root.present().map_err(draw_err)
}

/// The fixed point's direction errors per push angle of every set that has them (a
/// push-vector model), named by the set.
pub fn directions<'a>(
    sets: impl IntoIterator<Item = &'a Comparison>,
) -> Vec<(&'a str, &'a [AngleSector])> {
    sets.into_iter()
        .filter_map(|c| {
            Some((
                c.data.as_str(),
                c.fixed.extra.direction_by_angle.as_deref()?,
            ))
        })
        .collect()
}

/// Markdown table of [`directions`]: p50 / p95 / p99 (°) and the window count per sector.
fn direction_table(sets: &[(&str, &[AngleSector])]) -> String {
    let Some((_, first)) = sets.first() else {
        return String::new();
    };
    let mut s = format!(
        "## Direction error by push angle (fixed point, pushes ≥ {DIRECTION_MIN_N} N)

         p50 / p95 / p99 (°) and windows per 45° sector of the true push's direction          (0° = +x forward, 90° = +y left); `direction.png` plots the p95.

| sector |"
    );
    for (name, _) in sets {
        s.push_str(&format!(" {name} |"));
    }
    s.push_str(
        "
|---|",
    );
    s.push_str(&"---|".repeat(sets.len()));
    s.push('\n');
    let deg = |v: Option<f64>| v.map_or("–".into(), |v| format!("{v:.1}"));
    for (k, sector) in first.iter().enumerate() {
        s.push_str(&format!("| {:.0}° |", sector.centre_deg));
        for (_, sectors) in sets {
            let x = &sectors[k];
            s.push_str(&format!(
                " {} / {} / {} ({}) |",
                deg(x.p50_deg),
                deg(x.p95_deg),
                deg(x.p99_deg),
                x.windows
            ));
        }
        s.push('\n');
    }
    s.push('\n');
    s
}

/// The Markdown summary.
pub fn summary(model: &TrainedModel, test: &Comparison, extra: &[Comparison]) -> String {
    let c = &model.config;
    let mut s = format!(
        "# Model report\n\n\
         * architecture: {} LSTM layer(s) × {} hidden, inputs {:?}, {:?} mode, {} parameters, {} MACs/step\n\
         * training: {} epochs run, best validation loss {:.4e} at epoch {}, {:.1} s; \
         lr {}, batch {}, seed {}\n\
         * data: {}\n\
         * split by run: {} train, {} validation, {} test\n\n\
         ## Test split\n\n{}\n",
        c.layers,
        c.hidden,
        c.inputs,
        c.mode,
        model.shape.num_params(),
        model.shape.macs_per_step(),
        model.history.len(),
        model.best_val_loss,
        model.best_epoch + 1,
        model.train_seconds,
        c.learning_rate,
        c.batch_size,
        c.seed,
        model
            .data
            .iter()
            .map(|d| format!("`{}`", d.id))
            .collect::<Vec<_>>()
            .join(", "),
        model.split.train.len(),
        model.split.validation.len(),
        model.split.test.len(),
        markdown(test),
    );
    for e in extra {
        s.push_str(&format!("## {}\n\n{}\n", e.data, markdown(e)));
    }
    s.push_str(&direction_table(&directions(
        std::iter::once(test).chain(extra),
    )));
    s.push_str("## Loss per epoch\n\n| epoch | train | validation | s |\n|---:|---:|---:|---:|\n");
    for r in &model.history {
        s.push_str(&format!(
            "| {} | {:.4e} | {:.4e} | {:.1} |\n",
            r.epoch + 1,
            r.train_loss,
            r.val_loss,
            r.seconds
        ));
    }
    s.push_str(
        "\nPlots: `loss.png`, `estimates.png` (test runs), `error_histogram.png` (fixed point, test split)",
    );
    if test.fixed.extra.direction_by_angle.is_some() {
        s.push_str(", `direction.png` (p95 direction error by push angle)");
    }
    s.push_str(".\n");
    s
}

/// Signed window errors (estimate − mean label, N) of per-run estimates, windows as in
/// [`pushsense_eval::metrics`] (streaming: over a window's answered samples, a window without
/// one left out).
pub fn window_errors(
    corpus: &Corpus,
    runs: &[RunRef],
    estimates: &[Vec<f32>],
    streaming: bool,
) -> Vec<f64> {
    let mut out = Vec::new();
    for (&r, est) in runs.iter().zip(estimates) {
        let label = corpus.label(r);
        for w in 0..label.len() / WINDOW_LEN {
            let span = w * WINDOW_LEN..(w + 1) * WINDOW_LEN;
            let pairs: Vec<(f64, f64)> = if streaming {
                est[span.clone()]
                    .iter()
                    .zip(&label[span])
                    .filter(|(e, _)| !e.is_nan())
                    .map(|(&e, &y)| (e as f64, y as f64))
                    .collect()
            } else {
                let mean = label[span].iter().map(|&y| y as f64).sum::<f64>() / WINDOW_LEN as f64;
                vec![(est[w] as f64, mean)]
            };
            if !pairs.is_empty() {
                let n = pairs.len() as f64;
                out.push(pairs.iter().map(|(e, y)| e - y).sum::<f64>() / n);
            }
        }
    }
    out
}
