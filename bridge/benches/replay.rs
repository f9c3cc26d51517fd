//! Replay throughput without IPC: `candump` lines parsed, decoded and resampled per second,
//! CSV rows per second, and the decoder's cost per frame (what the live path pays per frame).
//! `cargo bench -p pushsense-bridge --bench replay`; prints figures, asserts nothing.

use std::hint::black_box;
use std::time::Instant;

use pushsense_bridge::candump::CandumpSource;
use pushsense_bridge::csv::{ColumnSpec, CsvOptions, CsvSource, TimeBase, TimeUnit};
use pushsense_bridge::decode::Protocol;
use pushsense_bridge::frame::Frame;
use pushsense_bridge::resample::Resampler;
use pushsense_bridge::signal::{Negate, Signal, SignalSet};
use pushsense_bridge::timeline::{EventSource, Grid};

const TICKS: u32 = 300_000;

fn main() {
    let dir = std::env::temp_dir().join(format!("bridge-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let vesc = Protocol::Vesc {
        node: 0x1A,
        pole_pairs: 7.0,
    };

    // A VESC log: STATUS, STATUS_4, STATUS_5 every ms.
    let log = dir.join("bench.log");
    let mut text = String::new();
    for k in 0..TICKS {
        let (s, us) = (1_700_000_000 + k / 1000, (k % 1000) * 1000);
        text += &format!("({s}.{:06}) can0 0000091A#00001B58007B01F4\n", us + 10);
        text += &format!("({s}.{:06}) can0 0000101A#0160019000370000\n", us + 20);
        text += &format!("({s}.{:06}) can0 00001B1A#0000000000F20000\n", us + 30);
    }
    std::fs::write(&log, &text).unwrap();
    let lines = 3 * u64::from(TICKS);
    let start = Instant::now();
    let source = CandumpSource::open(&log, vesc, Negate::default(), None).unwrap();
    let resampler = Resampler::new(SignalSet::of(&Signal::CHANNEL), 25_000_000, 0);
    let mut grid = Grid::new(source, resampler, 1_000_000);
    let mut ticks = 0u64;
    while let Some(t) = grid.next_tick().unwrap() {
        black_box(t);
        ticks += 1;
    }
    let s = start.elapsed().as_secs_f64();
    println!(
        "candump replay (parse + decode + grid): {lines} lines, {ticks} ticks in {s:.3} s = {:.2} M lines/s, {:.0}x real time at 1 kHz",
        lines as f64 / s / 1e6,
        ticks as f64 / 1000.0 / s
    );

    // A CSV log of the same length: time, current, voltage, speed, force.
    let csv = dir.join("bench.csv");
    let mut text = String::from("t,dc_current_a,dc_voltage_v,speed_rpm,f\n");
    for k in 0..TICKS {
        text += &format!(
            "{},{},24.25,{},{}\n",
            k,
            1.0 + (k % 100) as f32 * 0.01,
            k % 600,
            k % 90
        );
    }
    std::fs::write(&csv, &text).unwrap();
    let col = |signal, name: &str| ColumnSpec {
        signal,
        name: name.into(),
        scale: 1.0,
        required: true,
    };
    let start = Instant::now();
    let mut source = CsvSource::open(
        &csv,
        CsvOptions {
            columns: vec![
                col(Signal::DcCurrent, "dc_current_a"),
                col(Signal::DcVoltage, "dc_voltage_v"),
                col(Signal::Speed, "speed_rpm"),
                col(Signal::Force, "f"),
            ],
            time: TimeBase::Column {
                name: "t".into(),
                unit: TimeUnit::Ms,
            },
            delimiter: ',',
            negate: Negate::default(),
        },
    )
    .unwrap();
    let mut rows = 0u64;
    while let Some(e) = source.next_event().unwrap() {
        black_box(e);
        rows += 1;
    }
    let s = start.elapsed().as_secs_f64();
    println!(
        "CSV read: {rows} rows in {s:.3} s = {:.2} M rows/s",
        rows as f64 / s / 1e6
    );

    // Decoding alone, per frame (the live path's per-frame work besides the socket read).
    let frames = [
        Frame::data(0x091A, true, &[0, 0, 0x1B, 0x58, 0, 0x7B, 1, 0xF4]).unwrap(),
        Frame::data(0x101A, true, &[1, 0x60, 1, 0x90, 0, 0x37, 0, 0]).unwrap(),
        Frame::data(0x1B1A, true, &[0, 0, 0, 0, 0, 0xF2, 0, 0]).unwrap(),
    ];
    let n = 30_000_000u64;
    let start = Instant::now();
    for k in 0..n {
        black_box(vesc.decode(black_box(&frames[(k % 3) as usize])));
    }
    let ns = start.elapsed().as_secs_f64() * 1e9 / n as f64;
    println!("VESC decode: {ns:.1} ns/frame");
    let _ = std::fs::remove_dir_all(&dir);
}
