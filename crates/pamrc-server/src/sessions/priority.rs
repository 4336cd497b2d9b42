//! Real-time scheduling of a session's thread (`pamrc serve --session-rt-priority`).
//!
//! A session thread at SCHED_FIFO runs as soon as its rigs' samples wake it, ahead of every
//! normal thread of the host (the gRPC executor, stream fan-out, the recorder's writer, a
//! compiler next door). It blocks on every step (it waits for samples), so it cannot starve
//! the machine; a thread that asks without the right (root or CAP_SYS_NICE, or an
//! `RLIMIT_RTPRIO` that allows it) stays a normal thread and says so once.

/// Lowest and highest SCHED_FIFO priority Linux accepts.
pub const PRIORITY_RANGE: std::ops::RangeInclusive<i32> = 1..=99;

/// Asks for SCHED_FIFO at `priority` for the calling thread; logs the outcome.
pub fn raise_this_thread(priority: i32, session: &str) {
    match set_fifo(priority) {
        Ok(()) => tracing::info!(session, priority, "session thread runs at SCHED_FIFO"),
        Err(e) => tracing::warn!(
            session,
            priority,
            "session thread stays a normal thread: SCHED_FIFO refused ({e}); run as root or grant CAP_SYS_NICE"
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

#[cfg(not(target_os = "linux"))]
fn set_fifo(_priority: i32) -> std::io::Result<()> {
    Err(std::io::Error::new(
        std::io::ErrorKind::Unsupported,
        "real-time scheduling is implemented for Linux only",
    ))
}
