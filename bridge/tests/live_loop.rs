//! The live CAN loop (`can::run`) with a scripted frame reader instead of a socket (this
//! machine has no CAN in its kernel): frames become readable at their scheduled wall-clock
//! times, the loop drains them at each tick and publishes over real iceoryx2 in a private
//! domain; the script ends with a read error, which ends the loop with an error naming the
//! interface. No timing is asserted: whatever the machine's load, every published sample
//! must carry only values the script sent, and sequence numbers must rise.

use pushsense_bridge::can::{self, Drive, FrameReader, LiveCanOptions, Received};
use pushsense_bridge::decode::Protocol;
use pushsense_bridge::error::{BridgeError, CanError};
use pushsense_bridge::frame::Frame;
use pushsense_bridge::replay::Output;
use pushsense_bridge::resample::Resampler;
use pushsense_bridge::signal::{Negate, Signal, SignalSet};
use pushsense_shared::clock::monotonic_ns;
use pushsense_shared::ipc::{node, pubsub};
use pushsense_shared::{DriveId, MotorSample, Stream, motor_flags};

const MS: u64 = 1_000_000;

/// Frames released at `start + offset` (stamped when read, as a socket's are); then idle
/// until `end`, then a read error of interface `scripted0`.
struct Script {
    start: u64,
    frames: Vec<(u64, Frame)>,
    next: usize,
    end: u64,
}

impl FrameReader for Script {
    fn read(&mut self, _until_ns: u64) -> Result<Received, BridgeError> {
        let now = monotonic_ns();
        match self.frames.get(self.next) {
            Some(&(at, frame)) if self.start + at <= now => {
                self.next += 1;
                Ok(Received::Frame(frame, now))
            }
            Some(_) => Ok(Received::Idle),
            None if now < self.start + self.end => Ok(Received::Idle),
            None => Err(BridgeError::Can(CanError::Read {
                iface: "scripted0".into(),
                source: std::io::Error::other("script over"),
            })),
        }
    }
}

#[test]
fn frames_are_drained_at_each_tick_and_published_with_rising_sequence_numbers() {
    let domain = format!("bridge-live-{}", std::process::id());
    let drive = DriveId::new(DriveId::DEFAULT).unwrap();
    let test_node = node(&domain, "test").unwrap();
    let subscriber = pubsub::<MotorSample>(&test_node, &drive, Stream::Samples)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let mut out = Output::open(&domain, &drive, false).unwrap();

    // VESC controller 0x1A, 7 pole pairs: STATUS (ERPM 7000, 12.3 A), STATUS_4 (5.5 A in) and
    // STATUS_5 (24.2 V) every 2 ms for 100 ms; an unknown id at 10 ms.
    let status = Frame::data(0x091A, true, &[0, 0, 0x1B, 0x58, 0, 0x7B, 1, 0xF4]).unwrap();
    let status4 = Frame::data(0x101A, true, &[1, 0x60, 1, 0x90, 0, 0x37, 0, 0]).unwrap();
    let status5 = Frame::data(0x1B1A, true, &[0, 0, 0, 1, 0, 0xF2, 0, 0]).unwrap();
    let mut frames = Vec::new();
    for k in 0..50 {
        for f in [status, status4, status5] {
            frames.push((2 * k * MS, f));
        }
    }
    frames.insert(15, (10 * MS, Frame::data(0x091B, true, &[0; 8]).unwrap()));
    let mut script = Script {
        start: monotonic_ns(),
        frames,
        next: 0,
        end: 120 * MS,
    };
    let mut drive = Drive {
        protocol: Protocol::Vesc {
            node: 0x1A,
            pole_pairs: 7.0,
        },
        negate: Negate(SignalSet::of(&[Signal::Speed])),
        resampler: Resampler::new(
            SignalSet::of(&[
                Signal::DcCurrent,
                Signal::DcVoltage,
                Signal::Speed,
                Signal::MotorCurrent,
            ]),
            25 * MS,
            0,
        ),
    };
    let result = can::run(
        &mut script,
        &mut drive,
        &mut out,
        &LiveCanOptions {
            source: "scripted0".into(),
            period_ns: MS,
            late_ns: 200_000,
            stats_every: std::time::Duration::ZERO,
            linger: std::time::Duration::ZERO,
        },
    );
    match result {
        Err(BridgeError::Can(e)) => {
            assert_eq!(e.to_string(), "reading 'scripted0' failed: script over")
        }
        other => panic!("expected the script's read error, got {other:?}"),
    }
    let mut seqs = Vec::new();
    let mut fresh = 0;
    while let Some(s) = subscriber.receive().unwrap() {
        let c = s.drive();
        seqs.push(s.seq);
        // Only values the script sent (or NaN for a signal not yet seen or stale).
        let sent = |v: f32, want: f32| v.is_nan() || v == want;
        assert!(sent(c.speed_rpm, -1000.0), "negated ERPM / 7: {c:?}");
        assert!(sent(c.motor_current_a, 12.3), "{c:?}");
        assert!(sent(c.dc_current_a, 5.5), "{c:?}");
        assert!(sent(c.dc_voltage_v, 24.2), "{c:?}");
        if c.flags & motor_flags::STALE == 0 {
            fresh += 1;
            assert!(!c.dc_voltage_v.is_nan() && !c.speed_rpm.is_nan(), "{c:?}");
        }
        assert_eq!(
            c.flags & !motor_flags::STALE,
            0,
            "live samples are not REPLAYED"
        );
    }
    assert!(!seqs.is_empty(), "samples were published");
    assert!(seqs.windows(2).all(|w| w[1] > w[0]), "rising: {seqs:?}");
    assert!(fresh > 0, "some sample had every signal fresh");
}
