//! The live loop allocates nothing per sample after start-up: thousands of samples go through
//! the process's own code path ([`Live::process_pending`] and [`Live::wait`]: iceoryx2
//! receive, the session, the estimator, publish, notify, listener wait) under a counting
//! global allocator.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

use pushsense_core::{DEFAULT_MODEL, Estimator, Kernel, Model};
use pushsense_runtime::live::{Live, LiveOptions, WaitMode};
use pushsense_shared::clock::monotonic_ns;
use pushsense_shared::ipc::{event, node, pubsub};
use pushsense_shared::{DriveId, ForceEstimate, MotorChannel, MotorSample, Stream};

struct Counting;

thread_local! {
    /// Allocations made by this thread (tests run on parallel threads).
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    ALLOCATIONS.with(|c| c.set(c.get() + 1));
}

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

// SAFETY: forwards to the system allocator, only counting.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: the caller's contract is passed on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract is passed on.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: the caller's contract is passed on.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn the_per_sample_loop_does_not_allocate() {
    let domain = format!("rt-noalloc-{}", std::process::id());
    let drive = DriveId::new("d0").unwrap();
    let model = Model::from_bytes(DEFAULT_MODEL).unwrap();
    let options = LiveOptions {
        domain: domain.clone(),
        drive: drive.clone(),
        wait: WaitMode::Blocking,
        stale_after: Duration::from_millis(50),
        fallback_poll: Duration::from_millis(1),
        stats_every: Duration::ZERO,
    };
    let mut live = Live::open(Estimator::new(model, Kernel::detect()), options).unwrap();

    // The test's side: a sample publisher + notifier, a force subscriber.
    let test_node = node(&domain, "noalloc-test").unwrap();
    let publisher = pubsub::<MotorSample>(&test_node, &drive, Stream::Samples)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let notifier = event(&test_node, &drive, Stream::Samples)
        .unwrap()
        .notifier_builder()
        .create()
        .unwrap();
    let force = pubsub::<ForceEstimate>(&test_node, &drive, Stream::Force)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();

    const WARM_UP: u64 = 200;
    const SAMPLES: u64 = 5_000;
    let mut in_loop = 0;
    let mut sends = 0;
    let mut answered = 0;
    for seq in 0..WARM_UP + SAMPLES {
        let channel = MotorChannel {
            dc_current_a: 1.0 + (seq % 13) as f32 * 0.5,
            dc_voltage_v: 9.0,
            speed_rpm: 350.0,
            motor_current_a: 2.0,
            flags: 0,
            ..MotorChannel::default()
        };
        // Every 500th sample is invalid, and a gap every 700: the flagged paths run too.
        let mut sample = MotorSample::single(seq + seq / 700, monotonic_ns(), channel);
        if seq % 500 == 499 {
            sample.channels[0].dc_current_a = f32::NAN;
        }
        publisher.send_copy(sample).unwrap();
        notifier.notify().unwrap();

        let published = live.published();
        let before = allocations();
        assert!(live.wait().unwrap(), "no termination request");
        let taken = live.process_pending().unwrap();
        let after = allocations();
        if seq >= WARM_UP {
            in_loop += after - before;
            sends += live.published() - published;
        }
        assert_eq!(taken, 1, "sample {seq}");
        while let Some(e) = force.receive().unwrap() {
            if e.flags & pushsense_shared::estimate_flags::STALE == 0 {
                assert_eq!(e.sample_seq, sample.seq);
                answered += 1;
            }
        }
    }
    assert_eq!(answered, WARM_UP + SAMPLES, "every sample answered");
    let stats = live.session().stats();
    assert_eq!(stats.invalid, (WARM_UP + SAMPLES) / 500);
    assert!(stats.gaps >= 7, "gaps seen: {}", stats.gaps);
    // iceoryx2 0.10 itself allocates one small `Arc` per loaned sample
    // (`ChunkMutSharedState::new`, port/details/chunk_mut_shared_state.rs), freed when the
    // sample is sent: that is the only allocation allowed, one per published estimate.
    // Everything of ours (receive, session, estimator, notify, wait) must add nothing.
    assert_eq!(sends, SAMPLES, "one estimate per sample");
    assert_eq!(
        in_loop, sends,
        "allocations in {SAMPLES} loop iterations beyond iceoryx2's one per send"
    );
}

#[test]
fn the_session_and_estimator_do_not_allocate_at_all() {
    use pushsense_core::Session;
    let model = Model::from_bytes(DEFAULT_MODEL).unwrap();
    let mut session = Session::new(Estimator::new(model, Kernel::detect()), 50_000_000, 0);
    let before = allocations();
    let mut answered = 0u64;
    for k in 0..20_000u64 {
        let channel = MotorChannel {
            dc_current_a: 1.0 + (k % 13) as f32 * 0.5,
            dc_voltage_v: if k % 777 == 0 { f32::INFINITY } else { 9.0 },
            speed_rpm: 350.0,
            motor_current_a: 2.0,
            flags: 0,
            ..MotorChannel::default()
        };
        let t = (k + 1) * 1_000_000;
        // Restarts every 5000 samples, gaps every 300.
        let seq = (k % 5000) + k / 300;
        answered += u64::from(
            session
                .on_sample(&MotorSample::single(seq, t, channel), t)
                .is_some(),
        );
        let _ = session.poll_stale(t);
    }
    assert_eq!(allocations() - before, 0);
    assert_eq!(answered, 20_000);
    assert!(session.stats().restarts >= 3 && session.stats().gaps > 0);
}
