//! The runtime's per-sample policy ([`Session`]) with a hand-driven clock.

use pushsense_core::DEFAULT_MODEL;
use pushsense_core::{Estimator, Kernel, Model, Session};
use pushsense_shared::{ForceEstimate, MotorChannel, MotorSample, estimate_flags as f};

const MS: u64 = 1_000_000;
const STALE: u64 = 50 * MS;

fn model() -> Model<'static> {
    Model::from_bytes(DEFAULT_MODEL).expect("the shipped model loads")
}

fn session() -> Session<'static> {
    Session::new(Estimator::new(model(), Kernel::detect()), STALE, 0)
}

/// A drive-like sample: ~350 rpm, current varying with `k`.
fn sample(seq: u64, ts: u64, k: u64) -> MotorSample {
    MotorSample::single(
        seq,
        ts,
        MotorChannel {
            dc_current_a: 1.0 + (k % 17) as f32 * 0.3,
            dc_voltage_v: 9.0 + (k % 5) as f32 * 0.1,
            speed_rpm: 350.0,
            motor_current_a: 2.0,
            flags: 0,
            ..MotorChannel::default()
        },
    )
}

fn feed(s: &mut Session<'_>, seq: u64, k: u64) -> ForceEstimate {
    let ts = (k + 1) * MS;
    s.on_sample(&sample(seq, ts, k), ts).expect("answered")
}

#[test]
fn every_sample_is_answered_with_its_seq_and_timestamp() {
    let mut s = session();
    for k in 0..200 {
        let e = feed(&mut s, k, k);
        assert_eq!(e.sample_seq, k);
        assert_eq!(e.sample_timestamp_ns, (k + 1) * MS);
        assert_eq!(e.estimate_timestamp_ns, (k + 1) * MS);
        assert_eq!(e.model_id, model().checksum());
        assert_eq!(e.flags & !f::WINDOW_END, 0, "no flag on a clean stream");
        assert!(e.force_n.is_finite());
    }
    let st = s.stats();
    assert_eq!(
        (st.received, st.answered, st.lost, st.gaps),
        (200, 200, 0, 0)
    );
}

#[test]
fn a_sequence_gap_is_counted_flagged_once_and_keeps_the_state() {
    let mut s = session();
    let mut reference = session();
    for k in 0..10 {
        feed(&mut s, k, k);
        feed(&mut reference, k, k);
    }
    // Samples 10..13 are lost; the reference sees sample 13's input right after 9 too.
    let e = feed(&mut s, 13, 13);
    let r = feed(&mut reference, 10, 13);
    assert_ne!(e.flags & f::SEQUENCE_GAP, 0);
    assert_eq!(r.flags & f::SEQUENCE_GAP, 0);
    assert_eq!(e.force_n, r.force_n, "state carried over the gap");
    assert_eq!(feed(&mut s, 14, 14).flags & f::SEQUENCE_GAP, 0);
    assert_eq!((s.stats().gaps, s.stats().lost), (1, 3));
}

#[test]
fn huge_sequence_jumps_saturate_the_lost_counter() {
    // Regression (fuzzing/, `session`): 0 → 2^64 − 2, restart, 0 → 2^64 − 2 again overflowed
    // `lost` (a panic with overflow checks, a wrong count without).
    let mut s = session();
    feed(&mut s, 0, 0);
    feed(&mut s, u64::MAX - 1, 1);
    feed(&mut s, 0, 2);
    let e = feed(&mut s, u64::MAX - 1, 3);
    assert_ne!(e.flags & f::SEQUENCE_GAP, 0);
    assert_eq!(s.stats().gaps, 2);
    assert_eq!(s.stats().lost, u64::MAX);
}

#[test]
fn a_publisher_restart_resets_the_state_and_is_flagged() {
    let mut s = session();
    for k in 0..50 {
        feed(&mut s, k, k);
    }
    // The restarted publisher starts over at seq 0, later in time.
    let e = feed(&mut s, 0, 60);
    let fresh = feed(&mut session(), 0, 60);
    assert_ne!(e.flags & f::PUBLISHER_RESTART, 0);
    assert_eq!(e.force_n, fresh.force_n, "state reset");
    assert_eq!(e.flags & f::SEQUENCE_GAP, 0);
    assert_eq!(feed(&mut s, 1, 61).flags & f::PUBLISHER_RESTART, 0);
    assert_eq!(s.stats().restarts, 1);
}

#[test]
fn replayed_old_samples_are_ignored_and_leave_no_trace() {
    let mut s = session();
    let mut reference = session();
    for k in 0..20 {
        feed(&mut s, k, k);
        feed(&mut reference, k, k);
    }
    // History of an earlier run: higher and lower seqs, but older timestamps.
    for (seq, ts) in [(100, 5 * MS), (3, 2 * MS), (21, 20 * MS)] {
        assert!(s.on_sample(&sample(seq, ts, 0), 30 * MS).is_none());
    }
    assert_eq!(s.stats().replayed, 3);
    let e = feed(&mut s, 20, 20);
    let r = feed(&mut reference, 20, 20);
    assert_eq!((e.flags, e.force_n), (r.flags, r.force_n));
}

#[test]
fn invalid_input_is_flagged_and_the_state_untouched() {
    for bad in [f32::NAN, f32::INFINITY, -f32::INFINITY, 1e9] {
        let mut s = session();
        let mut reference = session();
        for k in 0..20 {
            feed(&mut s, k, k);
            feed(&mut reference, k, k);
        }
        let mut x = sample(20, 21 * MS, 20);
        x.channels[0].dc_current_a = bad;
        let e = s.on_sample(&x, 21 * MS).expect("answered");
        assert_ne!(e.flags & f::INVALID_INPUT, 0, "{bad}");
        assert!(e.force_n.is_nan());
        // The next valid sample gives what it would have given without the bad one.
        let next = s.on_sample(&sample(21, 22 * MS, 21), 22 * MS).unwrap();
        let want = reference
            .on_sample(&sample(20, 22 * MS, 21), 22 * MS)
            .unwrap();
        assert_eq!(next.force_n, want.force_n, "{bad}");
        assert_eq!(next.flags & f::INVALID_INPUT, 0);
        assert_eq!(s.stats().invalid, 1);
    }
}

#[test]
fn silence_gives_stale_heartbeats_every_deadline() {
    let mut s = session();
    assert!(s.poll_stale(49 * MS).is_none());
    let h = s.poll_stale(50 * MS).expect("no data since the start");
    assert_eq!(h.flags, f::STALE);
    assert!(h.force_n.is_nan());
    assert_eq!((h.sample_seq, h.sample_timestamp_ns), (0, 0));
    assert!(s.poll_stale(60 * MS).is_none());
    assert!(s.poll_stale(100 * MS).is_some(), "repeated each deadline");
    // A sample restarts the clock; the heartbeat names the last sample.
    let ts = 120 * MS;
    s.on_sample(&sample(7, ts, 0), ts).unwrap();
    assert!(s.poll_stale(169 * MS).is_none());
    let h = s.poll_stale(170 * MS).expect("stale again");
    assert_eq!((h.sample_seq, h.sample_timestamp_ns), (7, ts));
    assert_eq!(s.stats().stale_heartbeats, 3);
    assert_eq!(s.stale_deadline_ns(), 220 * MS);
}
