//! A CSV log onto the 1 kHz grid: rows at 500 Hz, a voltage logged at 100 Hz (empty cells in
//! between), and a 50 ms hole in the recording.

use pushsense_bridge::csv::{ColumnSpec, CsvOptions, CsvSource, CurrentUnit, TimeBase, TimeUnit};
use pushsense_bridge::resample::Resampler;
use pushsense_bridge::signal::{Negate, Signal, SignalSet};
use pushsense_bridge::timeline::Grid;
use pushsense_shared::motor_flags;

#[test]
fn rows_are_held_between_ticks_go_stale_and_a_hole_publishes_nothing() {
    // Row r at 2r ms (r < 50) and at 150 + 2(r - 50) ms after the hole; current r A (logged
    // in mA), voltage 24 V on every fifth row only.
    let mut text = String::from("time_s,i_ma,v\n");
    for r in 0..76u32 {
        let t_ms = if r < 50 { 2 * r } else { 150 + 2 * (r - 50) };
        let v = if r % 5 == 0 { "24" } else { "" };
        text += &format!("{},{},{v}\n", f64::from(t_ms) / 1000.0, r * 1000);
    }
    let dir = std::env::temp_dir().join(format!("bridge-csv-grid-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("log.csv");
    std::fs::write(&path, text).unwrap();
    let col = |signal, name: &str, scale| ColumnSpec {
        signal,
        name: name.into(),
        scale,
        required: true,
    };
    let csv = CsvSource::open(
        &path,
        CsvOptions {
            columns: vec![
                col(Signal::DcCurrent, "i_ma", CurrentUnit::MilliA.scale()),
                col(Signal::DcVoltage, "v", 1.0),
            ],
            time: TimeBase::Column {
                name: "time_s".into(),
                unit: TimeUnit::S,
            },
            delimiter: ',',
            negate: Negate::default(),
        },
    )
    .unwrap();
    let provided = SignalSet::of(&[Signal::DcCurrent, Signal::DcVoltage]);
    let resampler = Resampler::new(provided, 25_000_000, motor_flags::REPLAYED);
    let mut grid = Grid::new(csv, resampler, 1_000_000);
    let ticks: Vec<_> = std::iter::from_fn(|| grid.next_tick().unwrap()).collect();
    assert_eq!(ticks.len(), 201, "ticks 0..=200 ms");
    for t in &ticks {
        let m = t.index as u32;
        let c = t.channel;
        match m {
            // Zero-order hold of the 500 Hz rows; the 100 Hz voltage held between its rows.
            0..=115 => {
                let c = c.unwrap();
                assert_eq!(c.dc_current_a, (m / 2).min(49) as f32, "tick {m}");
                assert_eq!(c.dc_voltage_v, 24.0, "tick {m}");
                assert_eq!(c.flags, motor_flags::REPLAYED, "tick {m}");
            }
            // The voltage (last at 90 ms) is stale, the current (98 ms) still held.
            116..=123 => {
                let c = c.unwrap();
                assert_eq!(c.dc_current_a, 49.0, "tick {m}");
                assert!(c.dc_voltage_v.is_nan(), "tick {m}");
                assert_ne!(c.flags & motor_flags::STALE, 0, "tick {m}");
            }
            // Everything stale: nothing to publish.
            124..=149 => assert_eq!(c, None, "tick {m}"),
            // After the hole: rows 50.. at 150 + 2k ms, voltage on rows 50, 55, …
            _ => {
                let c = c.unwrap();
                let row = 50 + (m - 150) / 2;
                assert_eq!(c.dc_current_a, row as f32, "tick {m}");
                assert_eq!(c.dc_voltage_v, 24.0, "tick {m}");
            }
        }
    }
}
