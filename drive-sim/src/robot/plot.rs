//! `drive-sim plot` of a robot run: the top-down trajectory of the robot origin with the
//! pushes as arrows (world frame, 1 m per 200 N, every 50 ms while a push acts), beside the
//! drive and steer motors' currents and speeds and the steer angles over time (PNG).

use plotters::prelude::*;
use pushsense_shared::dataset::RobotDataset;

use crate::plot::{PlotError, text_available, time_panel, write_png};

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
        let p = &dataset.robot().runs[run];
        let title = format!(
            "robot run {run}: {:.0} kg, start ({:.2}, {:.2}) m/s {:.2} rad/s, {} push(es)",
            p.mass_kg,
            p.initial.vel_x_m_s,
            p.initial.vel_y_m_s,
            p.initial.yaw_rate_rad_s,
            p.pushes.iter().filter(|p| p.peak_n > 0.0).count()
        );
        root.titled(&title, ("sans-serif", 22))
            .map_err(|e| err(&e))?
    } else {
        root
    };
    let (left, right) = root.split_horizontally(500);

    // Trajectory and push arrows.
    let path: Vec<(f64, f64)> = (0..n).map(|k| (truth(6, k), truth(7, k))).collect();
    let mut arrows = Vec::new();
    let every = ((fs * 0.05).round() as usize).max(1);
    for k in (0..n).step_by(every) {
        let (fx, fy, yaw) = (truth(0, k), truth(1, k), truth(8, k));
        if fx.hypot(fy) < 1.0 {
            continue;
        }
        let (s, c) = yaw.sin_cos();
        let (wx, wy) = (c * fx - s * fy, s * fx + c * fy);
        let (x, y) = path[k];
        arrows.push(((x, y), (x + wx * ARROW_M_PER_N, y + wy * ARROW_M_PER_N)));
    }
    let (mut lo, mut hi) = (
        (f64::INFINITY, f64::INFINITY),
        (f64::NEG_INFINITY, f64::NEG_INFINITY),
    );
    for &(x, y) in path.iter().chain(arrows.iter().map(|(_, tip)| tip)) {
        lo = (lo.0.min(x), lo.1.min(y));
        hi = (hi.0.max(x), hi.1.max(y));
    }
    let half = ((hi.0 - lo.0).max(hi.1 - lo.1) / 2.0 + 0.2).max(0.5);
    let centre = ((lo.0 + hi.0) / 2.0, (lo.1 + hi.1) / 2.0);
    let mut builder = ChartBuilder::on(&left);
    builder.margin(12);
    if text {
        builder
            .caption(
                "top view (world, m); red: push, 1 m per 200 N",
                ("sans-serif", 16),
            )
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
    chart
        .draw_series(LineSeries::new(path.clone(), BLUE.stroke_width(2)))
        .map_err(|e| err(&e))?;
    chart
        .draw_series(
            arrows
                .iter()
                .map(|&(from, to)| PathElement::new(vec![from, to], RED.stroke_width(2))),
        )
        .map_err(|e| err(&e))?;
    chart
        .draw_series(path.first().map(|&p| Circle::new(p, 5, GREEN.filled())))
        .map_err(|e| err(&e))?;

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
