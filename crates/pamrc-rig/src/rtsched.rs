//! Real-time scheduling for the threads that keep a realtime rig's time: a rig agent's step
//! clocks (`pamrc rig sim --rt-priority`) and a server's session threads (`pamrc serve
//! --session-rt-priority`).
//!
//! A thread at SCHED_FIFO runs as soon as its timer or its samples wake it, ahead of every
//! normal thread of the host (the gRPC executor, stream fan-out, the recorder's writer, a
//! compiler next door). The threads raised here block on every step (a clock until its
//! next boundary, a session until its rigs' samples), so they cannot starve the machine.
//! [`lock_memory`] keeps the process's pages resident (`mlockall`), so a step never waits
//! for a page the kernel reclaimed (the binary's code, a buffer untouched for a while). A
//! process without the right (root, or CAP_SYS_NICE / CAP_IPC_LOCK, or rlimits that allow
//! it) stays normal and says so once.

/// Lowest and highest SCHED_FIFO priority Linux accepts.
pub const PRIORITY_RANGE: std::ops::RangeInclusive<i32> = 1..=99;

/// Asks for SCHED_FIFO at `priority` for the calling thread; logs the outcome with `what`
/// (the thread's role and name, e.g. "session s1" or "rig clock rt-a").
pub fn raise_this_thread(priority: i32, what: &str) {
    match set_fifo(priority) {
        Ok(()) => tracing::info!(thread = what, priority, "thread runs at SCHED_FIFO"),
        Err(e) => tracing::warn!(
            thread = what,
            priority,
            "thread stays a normal thread: SCHED_FIFO refused ({e}); run as root or grant CAP_SYS_NICE"
        ),
    }
}

/// Locks every page of the process, present and future, in memory (`mlockall`); logs the
/// outcome.
pub fn lock_memory() {
    match mlockall() {
        Ok(()) => tracing::info!("process memory locked (mlockall): no step waits for a page fault"),
        Err(e) => tracing::warn!(
            "process memory stays pageable: mlockall refused ({e}); run as root, grant CAP_IPC_LOCK or raise RLIMIT_MEMLOCK"
        ),
    }
}

#[cfg(target_os = "linux")]
fn set_fifo(priority: i32) -> std::io::Result<()> {
    if !PRIORITY_RANGE.contains(&priority) {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("priority {priority} is outside 1..=99"),
        ));
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param for the duration of the call; pid 0 is the
    // calling thread (Linux schedules threads as tasks), whose policy alone changes.
    let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(target_os = "linux")]
fn mlockall() -> std::io::Result<()> {
    // SAFETY: mlockall takes flags only and changes no memory the program sees.
    let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(not(target_os = "linux"))]
fn set_fifo(_priority: i32) -> std::io::Result<()> {
    Err(std::io::Error::new(
        std::io::ErrorKind::Unsupported,
        "real-time scheduling is implemented for Linux only",
    ))
}

#[cfg(not(target_os = "linux"))]
fn mlockall() -> std::io::Result<()> {
    Err(std::io::Error::new(
        std::io::ErrorKind::Unsupported,
        "memory locking is implemented for Linux only",
    ))
}
