//! Real-time settings a process can ask for (feature `std`, Linux): pinning to a CPU,
//! SCHED_FIFO, locking its memory. Each returns the OS error when not permitted, so the caller
//! can report what is active; [`describe`] reads what a process actually runs with from
//! `/proc`, for a harness to report.

use std::io;

/// Pins the calling thread (the whole process when called before other threads start) to
/// `cpu` (sched_setaffinity).
pub fn pin(cpu: usize) -> io::Result<()> {
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(io::Error::from(io::ErrorKind::InvalidInput));
    }
    // SAFETY: a zeroed cpu_set_t with one bit set (checked in range), for this thread.
    let ok = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    };
    if ok {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Runs the calling thread with SCHED_FIFO at `priority` (needs CAP_SYS_NICE or an rtprio
/// limit).
pub fn fifo(priority: i32) -> io::Result<()> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: a valid sched_param for this thread.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Bytes of stack [`lock_memory`] touches first, so the loop's stack is resident.
const PREFAULT_STACK: usize = 256 * 1024;

/// Touches 256 KiB of stack, then locks every current and future page of the
/// process in RAM (mlockall MCL_CURRENT | MCL_FUTURE): no page fault in the loop after
/// start-up. Needs CAP_IPC_LOCK or a large enough `ulimit -l`.
pub fn lock_memory() -> io::Result<()> {
    prefault_stack();
    // SAFETY: mlockall has no memory-safety preconditions.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

#[inline(never)]
fn prefault_stack() {
    let mut buf = [0u8; PREFAULT_STACK];
    // Touch one byte per page; black_box keeps the writes.
    for i in (0..PREFAULT_STACK).step_by(4096) {
        buf[i] = 1;
    }
    std::hint::black_box(&mut buf);
}

/// What process `pid` runs with, from `/proc`: its scheduling policy, the CPUs it may run
/// on and its locked memory, e.g. `"policy SCHED_FIFO, cpus 1, locked 10512 kB"`; `None` if
/// the process is gone.
pub fn describe(pid: u32) -> Option<String> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = &stat[stat.rfind(')')? + 2..];
    // Field 41 (policy) is the 39th after the command name's closing parenthesis.
    let policy = match rest.split_whitespace().nth(38)?.parse::<i32>().ok()? {
        libc::SCHED_OTHER => "SCHED_OTHER".to_owned(),
        libc::SCHED_FIFO => "SCHED_FIFO".to_owned(),
        libc::SCHED_RR => "SCHED_RR".to_owned(),
        libc::SCHED_BATCH => "SCHED_BATCH".to_owned(),
        libc::SCHED_IDLE => "SCHED_IDLE".to_owned(),
        other => format!("policy {other}"),
    };
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .map(|v| v.trim().to_owned())
    };
    Some(format!(
        "{policy}, cpus {}, locked {}",
        field("Cpus_allowed_list:")?,
        field("VmLck:")?
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn describes_this_process_and_refuses_a_cpu_out_of_range() {
        let me = describe(std::process::id()).expect("this process");
        assert!(me.starts_with("SCHED_"), "{me}");
        assert!(me.contains("cpus ") && me.contains("locked "), "{me}");
        assert_eq!(describe(u32::MAX), None);
        assert_eq!(
            pin(usize::MAX).unwrap_err().kind(),
            io::ErrorKind::InvalidInput
        );
    }
}
