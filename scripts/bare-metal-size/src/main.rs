//! The runtime core as a bare-metal program would use it: validate the embedded default
//! model, then one estimator step per sample read from a (volatile) input register, the raw
//! output written to an output register. Never run: linked only to measure what the core
//! costs in flash (`.text`, `.rodata`) and RAM (`.bss`: the estimator's state lives in a
//! static, as it would on a microcontroller) on a Cortex-M4F.
#![no_std]
#![no_main]

use core::mem::MaybeUninit;
use core::ptr::{addr_of, addr_of_mut, read_volatile, write_volatile};

use pushsense_core::{DEFAULT_MODEL, Estimator, Kernel, MAX_INPUTS, Model};

/// Stand-ins for the measurement registers (DC-link current and voltage, rotor speed, …: the
/// model reads the first of them it has inputs).
static mut INPUT: [f32; MAX_INPUTS] = [0.0; MAX_INPUTS];
/// Stand-in for the consumer of the estimate.
static mut OUTPUT: i32 = 0;
/// The estimator (weights borrowed from flash; state: h, c and scratch vectors).
static mut ESTIMATOR: MaybeUninit<Estimator<'static>> = MaybeUninit::uninit();

/// The entry point (the reset handler on a real board).
#[unsafe(no_mangle)]
pub extern "C" fn _start() -> ! {
    // Opaque to the optimiser, like a table in a flash region written separately: no
    // specialisation on the known table's sizes.
    let Ok(model) = Model::from_bytes(core::hint::black_box(DEFAULT_MODEL)) else {
        halt()
    };
    // SAFETY: the only reference to ESTIMATOR, made once.
    let estimator = unsafe { &mut *addr_of_mut!(ESTIMATOR) }
        .write(Estimator::new(model, Kernel::from_target_features()));
    loop {
        // SAFETY: single-threaded; volatile so the loop is not optimised away.
        let x: [f32; MAX_INPUTS] =
            core::array::from_fn(|i| unsafe { read_volatile(addr_of!(INPUT[i])) });
        let estimate = estimator.push(&x);
        // SAFETY: as above.
        unsafe { write_volatile(addr_of_mut!(OUTPUT), estimate.raw[0]) };
    }
}

fn halt() -> ! {
    loop {
        core::hint::spin_loop();
    }
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    halt()
}
