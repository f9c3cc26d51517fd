//! The hand-made `candump -l` fixtures (tests/fixtures/*.log, written by make_fixtures.py
//! from the protocol tables) through the same decoder and grid as `pushsense-bridge can
//! --candump`. The expected values below are worked out by hand from the fixtures' recipe:
//!
//! * odrive.log (node 3, 300 ms): 0x17 bus 24.0 V and 2.0 A + 0.5 A per 50 ms every ms,
//!   **stalled from 150 to 199 ms**; 0x09 velocity 5.0 rev/s and 0x14 Iq measured 1.5 A every
//!   ms; a heartbeat every 100 ms; at 50 ms two unknown ids, two malformed frames, two
//!   ignored frames, one frame on can1 and two malformed lines.
//! * vesc.log (controller 0x1A, 7 pole pairs, 200 ms): STATUS ERPM 7000 and 12.3 A,
//!   STATUS_4 input current 5.5 A + 0.5 A per 50 ms, STATUS_5 24.2 V **stalled from 100 to
//!   159 ms**; at 20 ms two unknown ids, one ignored, one malformed, an error frame, an FD
//!   frame and one malformed line.
//!
//! Tick k of the 1 kHz grid is at the first frame's time + k ms (10 µs into ms k).

use std::path::{Path, PathBuf};

use pushsense_bridge::candump::{CandumpCounters, CandumpError, CandumpSource};
use pushsense_bridge::decode::{FrameCounters, Protocol};
use pushsense_bridge::resample::Resampler;
use pushsense_bridge::signal::{Negate, Signal, SignalSet};
use pushsense_bridge::timeline::{Grid, Tick};
use pushsense_shared::{MotorChannel, motor_flags};

const MS: u64 = 1_000_000;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn replay(name: &str, protocol: Protocol, iface: Option<&str>) -> (Vec<Tick>, CandumpCounters) {
    let source = CandumpSource::open(
        &fixture(name),
        protocol,
        Negate::default(),
        iface.map(str::to_owned),
    )
    .unwrap();
    let resampler = Resampler::new(
        SignalSet::of(&Signal::CHANNEL),
        25 * MS,
        motor_flags::REPLAYED,
    );
    let mut grid = Grid::new(source, resampler, MS);
    let ticks: Vec<Tick> = std::iter::from_fn(|| grid.next_tick().unwrap()).collect();
    (ticks, grid.source().counters())
}

fn channel(t: &Tick) -> MotorChannel {
    t.channel
        .unwrap_or_else(|| panic!("tick {} has a sample", t.index))
}

fn stale(c: &MotorChannel) -> bool {
    c.flags & motor_flags::STALE != 0
}

#[test]
fn odrive_log_decodes_holds_and_marks_the_stall() {
    let (ticks, counters) = replay("odrive.log", Protocol::ODrive { node: 3 }, Some("can0"));
    assert_eq!(ticks.len(), 300);
    assert!(ticks.iter().enumerate().all(|(k, t)| t.index == k as u64));
    // Tick 0 sees only the first bus frame: speed and Iq have not arrived (NaN, not 0).
    let c0 = channel(&ticks[0]);
    assert_eq!((c0.dc_voltage_v, c0.dc_current_a), (24.0, 2.0));
    assert!(c0.speed_rpm.is_nan() && c0.motor_current_a.is_nan() && stale(&c0));
    for t in &ticks[1..] {
        let k = t.index;
        let c = channel(t);
        assert_eq!(c.speed_rpm, 300.0, "tick {k}: 5 rev/s");
        assert_eq!(c.motor_current_a, 1.5, "tick {k}");
        let current = match k {
            0..150 | 200.. => Some(2.0 + 0.5 * (k / 50) as f32),
            // Held: the last bus frame (149 ms) is at most 25 ms old.
            150..=174 => Some(3.0),
            // Stale: NaN and flagged, never the held 3 A.
            _ => None,
        };
        match current {
            Some(i) => {
                assert_eq!((c.dc_current_a, c.dc_voltage_v), (i, 24.0), "tick {k}");
                assert_eq!(c.flags, motor_flags::REPLAYED, "tick {k}");
            }
            None => {
                assert!(
                    c.dc_current_a.is_nan() && c.dc_voltage_v.is_nan(),
                    "tick {k}"
                );
                assert!(stale(&c), "tick {k}");
            }
        }
        assert!(t.truth.is_none());
    }
    assert_eq!(
        counters,
        CandumpCounters {
            frames: FrameCounters {
                frames: 859,
                decoded: 853,
                ignored: 2,
                unknown_id: 2,
                malformed: 2,
                error_frames: 0,
                unsupported: 0,
            },
            bad_lines: 2,
            other_interface: 1,
        }
    );
}

#[test]
fn odrive_log_without_an_interface_filter_decodes_the_other_bus_too() {
    let (_, counters) = replay("odrive.log", Protocol::ODrive { node: 3 }, None);
    assert_eq!(counters.other_interface, 0);
    assert_eq!(counters.frames.frames, 860);
    assert_eq!(counters.frames.decoded, 854);
}

#[test]
fn wrong_node_decodes_nothing() {
    let (ticks, counters) = replay("odrive.log", Protocol::ODrive { node: 5 }, Some("can0"));
    assert!(ticks.is_empty(), "no signal, no sample");
    assert_eq!(counters.frames.decoded, 0);
    assert_eq!(counters.frames.unknown_id, 859);
}

#[test]
fn vesc_log_decodes_scaled_integers_and_marks_the_stall() {
    let vesc = Protocol::Vesc {
        node: 0x1A,
        pole_pairs: 7.0,
    };
    let (ticks, counters) = replay("vesc.log", vesc, None);
    assert_eq!(ticks.len(), 200);
    let c0 = channel(&ticks[0]);
    assert_eq!((c0.speed_rpm, c0.motor_current_a), (1000.0, 12.3));
    assert!(c0.dc_current_a.is_nan() && c0.dc_voltage_v.is_nan() && stale(&c0));
    for t in &ticks[1..] {
        let k = t.index;
        let c = channel(t);
        assert_eq!((c.speed_rpm, c.motor_current_a), (1000.0, 12.3), "tick {k}");
        // STATUS_4 of ms k-1 (logged 10 µs after tick k-1).
        let current_in = f32::from(55 + 5 * ((k as i16 - 1) / 50)) / 10.0;
        assert_eq!(c.dc_current_a, current_in, "tick {k}");
        if (125..=160).contains(&k) {
            assert!(
                c.dc_voltage_v.is_nan() && stale(&c),
                "tick {k}: voltage stale"
            );
        } else {
            assert_eq!(c.dc_voltage_v, 24.2, "tick {k}");
            assert_eq!(c.flags, motor_flags::REPLAYED, "tick {k}");
        }
    }
    assert_eq!(
        counters,
        CandumpCounters {
            frames: FrameCounters {
                frames: 546,
                decoded: 540,
                ignored: 1,
                unknown_id: 2,
                malformed: 1,
                error_frames: 1,
                unsupported: 1,
            },
            bad_lines: 1,
            other_interface: 0,
        }
    );
}

#[test]
fn a_log_without_frames_is_an_error_naming_the_first_bad_line() {
    let dir = std::env::temp_dir().join(format!("bridge-candump-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.log");
    std::fs::write(&path, "\nnot a frame\n(1.0) can0 12#00\n").unwrap();
    let mut source =
        CandumpSource::open(&path, Protocol::ODrive { node: 0 }, Negate::default(), None).unwrap();
    use pushsense_bridge::timeline::EventSource;
    let e = source.next_event().unwrap_err();
    assert!(matches!(e, CandumpError::NoFrames { bad_lines: 2, .. }));
    let text = e.to_string();
    assert!(
        text.ends_with("bad.log: no CAN frame in the log (2 malformed lines; line 2: expected '(<seconds>.<microseconds>)' first)"),
        "{text}"
    );
    let missing = CandumpSource::open(
        &dir.join("missing.log"),
        Protocol::ODrive { node: 0 },
        Negate::default(),
        None,
    )
    .unwrap_err();
    assert!(missing.to_string().contains("missing.log"), "{missing}");
}

fn events(path: &Path) -> (Vec<pushsense_bridge::timeline::Event>, CandumpCounters) {
    use pushsense_bridge::timeline::EventSource;
    let mut source =
        CandumpSource::open(path, Protocol::ODrive { node: 3 }, Negate::default(), None).unwrap();
    let events: Vec<_> = std::iter::from_fn(|| source.next_event().unwrap()).collect();
    (events, source.counters())
}

#[test]
fn an_invalid_utf8_line_is_counted_and_skipped() {
    let dir = std::env::temp_dir().join(format!("bridge-candump-utf8-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read(fixture("odrive.log")).unwrap();
    let lines: Vec<&[u8]> = text.split_inclusive(|&b| b == b'\n').take(40).collect();
    let clean = dir.join("clean.log");
    std::fs::write(&clean, lines.concat()).unwrap();
    let mut corrupted_text = lines[..20].concat();
    corrupted_text.extend_from_slice(b"(1700000000.005010) can0 077#\xff\xfe\x80\n");
    corrupted_text.extend_from_slice(&lines[20..].concat());
    let corrupted = dir.join("corrupted.log");
    std::fs::write(&corrupted, corrupted_text).unwrap();

    let (clean_events, clean_counters) = events(&clean);
    let (events_after, counters) = events(&corrupted);
    assert_eq!(clean_counters.bad_lines, 0);
    assert_eq!(counters.bad_lines, 1);
    assert_eq!(counters.frames, clean_counters.frames);
    assert!(!clean_events.is_empty());
    assert_eq!(events_after.len(), clean_events.len());
    let last = |e: &[pushsense_bridge::timeline::Event]| e.last().map(|e| e.t_ns);
    assert_eq!(last(&events_after), last(&clean_events));

    let only_bad = dir.join("only_bad.log");
    std::fs::write(&only_bad, b"\n(1.0) can0 \xc3\x28#00\n").unwrap();
    let mut source = CandumpSource::open(
        &only_bad,
        Protocol::ODrive { node: 3 },
        Negate::default(),
        None,
    )
    .unwrap();
    use pushsense_bridge::timeline::EventSource;
    let e = source.next_event().unwrap_err();
    assert!(
        e.to_string().ends_with(
            "only_bad.log: no CAN frame in the log (1 malformed lines; line 2: the line is not valid UTF-8 (a candump line is ASCII))"
        ),
        "{e}"
    );
}
