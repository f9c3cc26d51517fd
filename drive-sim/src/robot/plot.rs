//! `drive-sim plot` of a robot run: the top-down trajectory of the robot origin with the
//! pushes as arrows (world frame, 1 m per 200 N, every 50 ms while a push acts), beside the
//! drive and steer motors' currents and speeds and the steer angles over time (PNG); and the
//! same top view of a closed-loop run ([`plot_closed_loop`]) beside its push, estimate and
//! speeds.

use plotters::prelude::*;
use pushsense_shared::PlatformTruth;
use pushsense_shared::dataset::RobotDataset;

use crate::plot::{PlotError, text_available, time_panel, write_png};

/// The estimate's colour.
const ORANGE: RGBColor = RGBColor(255, 150, 0);

/// Metres of arrow per newton of push.
const ARROW_M_PER_N: f64 = 1.0 / 200.0;

/// Plots run `run` of the robot dataset into the PNG `out` (temporary file, then renamed).
pub fn plot_robot_run(
    dataset: &RobotDataset,
    run: usize,
    out: &std::path::Path,
) -> Result<(), PlotError> {
    write_png(out, |root| draw(dataset, run, root))
}

/// A closed-loop run sample by sample, as [`plot_closed_loop`] draws it.
#[derive(Debug, Clone, Default)]
pub struct LoopTrace {
    /// Samples per second.
    pub rate_hz: f64,
    /// The figure's title.
    pub title: String,
    /// The simulator's truth per sample.
    pub truth: Vec<PlatformTruth>,
    /// The estimated push per sample (robot frame, N; NaN where none came).
    pub estimate: Vec<[f32; 2]>,
    /// The commanded velocity in force at each sample (robot frame, m/s).
    pub command: Vec<[f32; 2]>,
}

/// Plots `trace` into the PNG `out` (temporary file, then renamed): the top view with the
/// true (red) and estimated (orange) pushes, beside the push's magnitude true and estimated
/// and the speed true and commanded over time.
pub fn plot_closed_loop(trace: &LoopTrace, out: &std::path::Path) -> Result<(), PlotError> {
    write_png(out, |root| draw_loop(trace, root))
}

fn draw_loop<DB: DrawingBackend>(
    trace: &LoopTrace,
    root: DrawingArea<DB, plotters::coord::Shift>,
) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError::Draw(e.to_string());
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let root = if text_available() {
        root.titled(&trace.title, ("sans-serif", 22))
            .map_err(|e| err(&e))?
    } else {
        root
    };
    let (left, right) = root.split_horizontally(600);
    let t = &trace.truth;
    let path: Vec<(f64, f64)> = t
        .iter()
        .map(|p| (f64::from(p.pose_x_m), f64::from(p.pose_y_m)))
        .collect();
    let every = ((trace.rate_hz * 0.1).round() as usize).max(1);
    let yaw = |k: usize| f64::from(t[k].yaw_rad);
    let truth = push_arrows(&path, every, |k| {
        (f64::from(t[k].force_x_n), f64::from(t[k].force_y_n), yaw(k))
    });
    let estimate = push_arrows(&path, every, |k| {
        let [fx, fy] = trace.estimate.get(k).copied().unwrap_or([f32::NAN; 2]);
        (f64::from(fx), f64::from(fy), yaw(k))
    });
    top_view(
        &left,
        "top view (world, m); red: push, orange: estimate, 1 m per 200 N",
        &path,
        &[(truth, RED), (estimate, ORANGE)],
    )?;
    let time = |k: usize| k as f64 / trace.rate_hz;
    let line = |f: &dyn Fn(usize) -> f64| -> Vec<(f64, f64)> {
        (0..t.len())
            .filter(|&k| f(k).is_finite())
            .map(|k| (time(k), f(k)))
            .collect()
    };
    let norm = |v: [f32; 2]| f64::from(v[0]).hypot(f64::from(v[1]));
    let duration = time(t.len().max(1));
    let panels = right.split_evenly((2, 1));
    time_panel(
        &panels[0],
        "push (N); red: true, orange: estimated",
        duration,
        vec![
            (
                line(&|k| norm([t[k].force_x_n, t[k].force_y_n])),
                RED.stroke_width(1),
            ),
            (
                line(&|k| trace.estimate.get(k).map_or(f64::NAN, |&e| norm(e))),
                ORANGE.stroke_width(1),
            ),
        ],
    )?;
    time_panel(
        &panels[1],
        "speed (m/s); blue: true, black: commanded",
        duration,
        vec![
            (
                line(&|k| norm([t[k].vel_x_m_s, t[k].vel_y_m_s])),
                BLUE.stroke_width(2),
            ),
            (
                line(&|k| trace.command.get(k).map_or(f64::NAN, |&c| norm(c))),
                BLACK.stroke_width(1),
            ),
        ],
    )?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Arrows (world frame, [`ARROW_M_PER_N`]) at every `every`-th point of `path` where the push
/// `push(k)` = (fx, fy in the robot frame, N; heading, rad) is at least 1 N.
fn push_arrows(
    path: &[(f64, f64)],
    every: usize,
    push: impl Fn(usize) -> (f64, f64, f64),
) -> Vec<Arrow> {
    let mut arrows = Vec::new();
    for k in (0..path.len()).step_by(every.max(1)) {
        let (fx, fy, yaw) = push(k);
        let magnitude = fx.hypot(fy);
        if magnitude.is_nan() || magnitude < 1.0 {
            continue; // none estimated, or no push
        }
        let (s, c) = yaw.sin_cos();
        let (wx, wy) = (c * fx - s * fy, s * fx + c * fy);
        let (x, y) = path[k];
        arrows.push(((x, y), (x + wx * ARROW_M_PER_N, y + wy * ARROW_M_PER_N)));
    }
    arrows
}

/// From a point of the path to the tip of its push arrow, world m.
type Arrow = ((f64, f64), (f64, f64));

/// The top view: sets of arrows in their colours under `path` (blue, its start green), on
/// equal axes fitted to all of them.
fn top_view<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    path: &[(f64, f64)],
    arrows: &[(Vec<Arrow>, RGBColor)],
) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError::Draw(e.to_string());
    let text = text_available();
    let (mut lo, mut hi) = (
        (f64::INFINITY, f64::INFINITY),
        (f64::NEG_INFINITY, f64::NEG_INFINITY),
    );
    let tips = arrows
        .iter()
        .flat_map(|(set, _)| set.iter().map(|(_, tip)| tip));
    for &(x, y) in path.iter().chain(tips) {
        lo = (lo.0.min(x), lo.1.min(y));
        hi = (hi.0.max(x), hi.1.max(y));
    }
    let half = ((hi.0 - lo.0).max(hi.1 - lo.1) / 2.0 + 0.2).max(0.5);
    let centre = ((lo.0 + hi.0) / 2.0, (lo.1 + hi.1) / 2.0);
    let mut builder = ChartBuilder::on(area);
    builder.margin(12);
    if text {
        builder
            .caption(caption, ("sans-serif", 16))
            .x_label_area_size(30)
            .y_label_area_size(40);
    }
    let mut chart = builder
        .build_cartesian_2d(
            (centre.0 - half)..(centre.0 + half),
            (centre.1 - half)..(centre.1 + half),
        )
        .map_err(|e| err(&e))?;
    if text {
        chart.configure_mesh().draw().map_err(|e| err(&e))?;
    }
    for (set, colour) in arrows {
        chart
            .draw_series(
                set.iter()
                    .map(|&(from, to)| PathElement::new(vec![from, to], colour.stroke_width(2))),
            )
            .map_err(|e| err(&e))?;
    }
    chart
        .draw_series(LineSeries::new(path.to_vec(), BLUE.stroke_width(2)))
        .map_err(|e| err(&e))?;
    chart
        .draw_series(path.first().map(|&p| Circle::new(p, 5, GREEN.filled())))
        .map_err(|e| err(&e))?;
    Ok(())
}

fn draw<DB: DrawingBackend>(
    dataset: &RobotDataset,
    run: usize,
    root: DrawingArea<DB, plotters::coord::Shift>,
) -> Result<(), PlotError> {
    let m = &dataset.manifest;
    if run >= m.runs {
        return Err(PlotError::NoSuchRun { run, runs: m.runs });
    }
    let err = |e: &dyn std::fmt::Display| PlotError::Draw(e.to_string());
    let fs = m.sample_rate_hz;
    let n = m.samples_per_run;
    let input_names = &m
        .arrays
        .iter()
        .find(|a| a.name == "inputs")
        .map(|a| a.channels.clone());
    let column =
        |name: &str| -> Option<usize> { input_names.as_ref()?.iter().position(|c| c.name == name) };
    let series = |c: usize| -> Vec<(f64, f64)> {
        (0..n)
            .map(|k| {
                (
                    (k as f64 + 0.5) / fs,
                    f64::from(dataset.inputs.get(run, k, c)),
                )
            })
            .collect()
    };
    let truth = |c: usize, k: usize| f64::from(dataset.truth.get(run, k, c));
    let text = text_available();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let root = if text {
        let title = match dataset.robot().runs.get(run) {
            Some(p) => format!(
                "robot run {run}: {:.0} kg, start ({:.2}, {:.2}) m/s {:.2} rad/s, {} push(es)",
                p.mass_kg,
                p.initial.vel_x_m_s,
                p.initial.vel_y_m_s,
                p.initial.yaw_rate_rad_s,
                p.pushes.iter().filter(|p| p.peak_n > 0.0).count()
            ),
            None => format!("robot run {run} (recorded): {:.0} kg", dataset.mass_kg(run)),
        };
        root.titled(&title, ("sans-serif", 22))
            .map_err(|e| err(&e))?
    } else {
        root
    };
    let (left, right) = root.split_horizontally(500);

    // Trajectory and push arrows.
    let path: Vec<(f64, f64)> = (0..n).map(|k| (truth(6, k), truth(7, k))).collect();
    let every = ((fs * 0.05).round() as usize).max(1);
    let arrows = push_arrows(&path, every, |k| (truth(0, k), truth(1, k), truth(8, k)));
    top_view(
        &left,
        "top view (world, m); red: push, 1 m per 200 N",
        &path,
        &[(arrows, RED)],
    )?;

    // Motor traces: one panel per quantity, one line per module.
    let modules = dataset.robot().modules;
    let panels = [
        ("drive motor current (A)", "drive", "motor_current_a"),
        ("drive motor speed (rpm)", "drive", "speed_rpm"),
        ("steer motor current (A)", "steer", "motor_current_a"),
        ("steer motor speed (rpm)", "steer", "speed_rpm"),
        ("steer angle (rad)", "steer", "angle_rad"),
    ];
    let colours = [BLUE, RED];
    let duration = n as f64 / fs;
    for (area, (title, role, quantity)) in right.split_evenly((panels.len(), 1)).iter().zip(panels)
    {
        let lines: Vec<Vec<(f64, f64)>> = (0..modules)
            .filter_map(|module| column(&format!("{role}{module}_{quantity}")).map(series))
            .collect();
        let styled = lines
            .into_iter()
            .zip(colours.iter().cycle())
            .map(|(line, colour)| (line, colour.stroke_width(1)))
            .collect();
        let title = format!("{title}; blue: module 0, red: module 1");
        time_panel(area, &title, duration, styled)?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
