//! Link faults on one host's link, on what the host sends (the egress of its end of the
//! link, as `tc qdisc add dev VETH root netem` does): `tc netem` (loss, delay ± jitter)
//! where the kernel has it; where it does not (kernels built without
//! `CONFIG_NET_SCH_NETEM`), the same fault model in user space: the host's link is a pair of
//! TAP devices, one in the host's namespace and one on the LAN bridge, and a relay here
//! copies every Ethernet frame between them; frames from the host are dropped with
//! probability `loss` and the others delivered after `delay` plus a uniform jitter in
//! ±`jitter` (netem's default distribution), in order of due time, so that they reorder as
//! under netem. Frames towards the host pass unchanged.

use std::collections::BinaryHeap;
use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};

/// What goes wrong on a link, on what the host sends.
#[derive(Debug, Clone, Copy)]
pub struct Faults {
    /// Probability that a frame is lost.
    pub loss: f64,
    /// Mean one-way delay added.
    pub delay: Duration,
    /// Half-width of the uniform jitter around `delay`.
    pub jitter: Duration,
}

impl Faults {
    /// The link: 5 % loss, 20 ms ± 5 ms.
    pub const LAB: Faults = Faults {
        loss: 0.05,
        delay: Duration::from_millis(20),
        jitter: Duration::from_millis(5),
    };

    /// The `tc qdisc ... netem` arguments.
    pub fn netem_args(&self) -> Vec<String> {
        vec![
            "netem".into(),
            "loss".into(),
            format!("{}%", self.loss * 100.0),
            "delay".into(),
            format!("{}ms", self.delay.as_millis()),
            format!("{}ms", self.jitter.as_millis()),
        ]
    }
}

/// How a link's faults are made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultMethod {
    /// `tc qdisc add dev VETH root netem ...` on the host's end of its veth.
    Netem,
    /// The user-space relay over a TAP pair.
    TapRelay,
}

/// Frames the relay counted.
#[derive(Debug, Default)]
pub struct RelayCounts {
    /// Frames read from either side.
    pub frames: AtomicU64,
    /// Frames dropped (loss).
    pub dropped: AtomicU64,
}

/// Longest Ethernet frame the relay copies (a TAP frame is at most MTU + header; jumbo
/// frames are not configured on the lab links).
const FRAME_BYTES: usize = 65_536;
/// How long a relay thread waits for a frame before checking for due frames and stop.
const POLL: Duration = Duration::from_millis(5);

/// Opens TAP device `name` (created, not persistent: it goes when the file closes) in
/// network namespace `ns`, on a scratch thread that enters the namespace.
fn open_tap(ns: &str, name: &str) -> std::io::Result<File> {
    let (ns, name) = (ns.to_string(), name.to_string());
    std::thread::spawn(move || -> std::io::Result<File> {
        let netns = File::open(format!("/run/netns/{ns}"))?;
        // SAFETY: setns on a valid namespace fd; it changes only this scratch thread's
        // network namespace, and the thread ends right after opening the device.
        if unsafe { libc::setns(netns.as_raw_fd(), libc::CLONE_NEWNET) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        let tun = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open("/dev/net/tun")?;
        // SAFETY: ifreq is plain old data; all-zero is a valid value.
        let mut req: libc::ifreq = unsafe { std::mem::zeroed() };
        for (dst, src) in req.ifr_name.iter_mut().zip(name.as_bytes()) {
            *dst = *src as libc::c_char;
        }
        req.ifr_ifru.ifru_flags = (libc::IFF_TAP | libc::IFF_NO_PI) as libc::c_short;
        // SAFETY: TUNSETIFF reads and writes the ifreq we own, on an open /dev/net/tun.
        if unsafe { libc::ioctl(tun.as_raw_fd(), libc::TUNSETIFF, &mut req) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(tun)
    })
    .join()
    .map_err(|_| std::io::Error::other("the TAP thread panicked"))?
}

/// Waits up to `timeout` for `file` to be readable.
fn readable(file: &File, timeout: Duration) -> bool {
    let mut fds = libc::pollfd {
        fd: file.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    let ms = libc::c_int::try_from(timeout.as_millis()).unwrap_or(libc::c_int::MAX);
    // SAFETY: one valid pollfd, for the duration of the call.
    let n = unsafe { libc::poll(&mut fds, 1, ms) };
    n > 0 && fds.revents & libc::POLLIN != 0
}

/// A frame waiting for its due time (a min-heap by due time, then arrival).
struct Due {
    at: Instant,
    order: u64,
    frame: Vec<u8>,
}

impl PartialEq for Due {
    fn eq(&self, other: &Self) -> bool {
        (self.at, self.order) == (other.at, other.order)
    }
}
impl Eq for Due {}
impl PartialOrd for Due {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Due {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        (other.at, other.order).cmp(&(self.at, self.order))
    }
}

/// SCHED_FIFO priority of the relay threads: they are the wire, and a wire does not wait for
/// a core. At normal priority, on a machine loaded by other work, a relay thread that waits
/// a second for a core holds every frame of the link for that second, and the lab's zenoh
/// links (1 s lease) drop the rig: a fault the machine made, not the link the test means.
/// The lab runs as root, so the priority is granted; where it is not, the relay runs as a
/// normal thread.
const RELAY_RT_PRIORITY: libc::c_int = 20;

/// Raises the calling thread to SCHED_FIFO [`RELAY_RT_PRIORITY`]; false if refused.
fn realtime_thread() -> bool {
    let param = libc::sched_param {
        sched_priority: RELAY_RT_PRIORITY,
    };
    // SAFETY: sched_setscheduler(2) on the calling thread (pid 0) with a valid policy and a
    // parameter that lives for the call.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 }
}

/// Copies frames from `src` to `dst` with `faults` until `stop`.
fn relay(mut src: File, mut dst: File, faults: Faults, seed: u64, stop: &AtomicBool, counts: &RelayCounts) {
    if !realtime_thread() {
        eprintln!(
            "the fault relay runs as a normal thread (SCHED_FIFO refused: {})",
            std::io::Error::last_os_error()
        );
    }
    // The named random stream of this direction of the link.
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut queue = BinaryHeap::new();
    let mut order = 0u64;
    let mut buf = vec![0u8; FRAME_BYTES];
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        while queue.peek().is_some_and(|d: &Due| d.at <= now) {
            if let Some(d) = queue.pop() {
                // A full TAP queue drops the frame, as a full device queue would.
                let _ = dst.write(&d.frame);
            }
        }
        let wait = queue
            .peek()
            .map_or(POLL, |d: &Due| d.at.saturating_duration_since(now).min(POLL));
        if !readable(&src, wait) {
            continue;
        }
        let n = match src.read(&mut buf) {
            Ok(n) => n,
            Err(_) => continue,
        };
        counts.frames.fetch_add(1, Ordering::Relaxed);
        if rng.random::<f64>() < faults.loss {
            counts.dropped.fetch_add(1, Ordering::Relaxed);
            continue;
        }
        let jitter_s = faults.jitter.as_secs_f64() * (2.0 * rng.random::<f64>() - 1.0);
        let delay = Duration::from_secs_f64((faults.delay.as_secs_f64() + jitter_s).max(0.0));
        order += 1;
        queue.push(Due {
            at: Instant::now() + delay,
            order,
            frame: buf[..n].to_vec(),
        });
    }
}

/// A host's faulty link in user space: TAP `host_if` in the host's namespace and TAP
/// `lan_if` in the LAN's, relayed both ways, with `faults` on what the host sends. Dropping
/// it stops the relay and removes both devices.
pub struct TapLink {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    /// What the relay saw.
    pub counts: Arc<RelayCounts>,
}

impl TapLink {
    /// Creates the pair (the caller then configures both devices with `ip`).
    pub fn new(
        host_ns: &str,
        host_if: &str,
        lan_ns: &str,
        lan_if: &str,
        faults: Faults,
        seed: u64,
    ) -> std::io::Result<Self> {
        let host = open_tap(host_ns, host_if)?;
        let lan = open_tap(lan_ns, lan_if)?;
        let stop = Arc::new(AtomicBool::new(false));
        let counts = Arc::new(RelayCounts::default());
        let mut threads = Vec::new();
        let clean = Faults {
            loss: 0.0,
            delay: Duration::ZERO,
            jitter: Duration::ZERO,
        };
        let directions = [(host.try_clone()?, lan.try_clone()?, faults), (lan, host, clean)];
        for (i, (src, dst, faults)) in directions.into_iter().enumerate() {
            let (stop, counts) = (stop.clone(), counts.clone());
            let stream_seed = seed.wrapping_mul(2).wrapping_add(i as u64);
            threads.push(
                std::thread::Builder::new()
                    .name(format!("tap-relay-{i}"))
                    .spawn(move || relay(src, dst, faults, stream_seed, &stop, &counts))?,
            );
        }
        Ok(Self { stop, threads, counts })
    }
}

impl Drop for TapLink {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}
