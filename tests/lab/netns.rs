//! Hosts of a lab made of Linux network namespaces on this machine: one namespace per host,
//! each with a link to a LAN bridge (in a namespace of its own), addresses in a private
//! range that exists only inside these namespaces, and per-host `/etc/hosts` (`ip netns
//! exec` binds `/etc/netns/NS/hosts` over `/etc/hosts`) so that `router.lab` resolves.
//! Everything is named with the test process's pid and a counter, and removed on drop,
//! whatever happened (processes still running in the namespaces are killed first).

use std::net::Ipv4Addr;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};

use super::netem::{FaultMethod, Faults, TapLink};

/// The LAN of every lab (it exists only inside the lab's namespaces, so labs never clash).
pub const SUBNET: [u8; 3] = [10, 77, 0];
/// Prefix length of the LAN.
const PREFIX: u8 = 24;

static LABS: AtomicUsize = AtomicUsize::new(0);

/// Runs `ip args`; the error names the command and its stderr.
pub fn ip(args: &[&str]) -> Result<(), String> {
    run("ip", args)
}

fn run(program: &str, args: &[&str]) -> Result<(), String> {
    let out = Command::new(program)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("{program}: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{program} {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// Why lab tests cannot run here, if they cannot (not root, no `ip`, no namespaces).
pub fn unavailable() -> Option<String> {
    // Checked once per process: the tests start in parallel, and each adding and deleting
    // the same probe namespace made all but one of them fail `netns add` (File exists)
    // and skip, silently under `cargo test`'s capture.
    static CHECKED: std::sync::OnceLock<Option<String>> = std::sync::OnceLock::new();
    CHECKED
        .get_or_init(|| {
            let name = format!("pamrc-probe-{}", std::process::id());
            match ip(&["netns", "add", &name]) {
                Ok(()) => {
                    let _ = ip(&["netns", "del", &name]);
                    None
                }
                Err(e) => Some(format!(
                    "network namespaces cannot be created here ({e}); the lab tests need root and iproute2"
                )),
            }
        })
        .clone()
}

/// Skips the calling test (returns from it) with a clear message where namespaces cannot
/// be made.
#[macro_export]
macro_rules! lab_or_skip {
    () => {
        if let Some(why) = $crate::netns::unavailable() {
            eprintln!("SKIPPED: {why}");
            return;
        }
    };
}

/// One host of the lab.
#[derive(Debug, Clone)]
pub struct Host {
    /// Name in the lab (`router`, `server`, `rig-a`, ...), also its `.lab` host name.
    pub name: String,
    /// Its network namespace.
    pub ns: String,
    /// Its address on the LAN.
    pub ip: Ipv4Addr,
}

/// A lab of hosts on one LAN.
pub struct Lab {
    id: String,
    lan_ns: String,
    hosts: Vec<Host>,
    etc: Vec<PathBuf>,
    taps: Vec<TapLink>,
    namespaces: Vec<String>,
}

/// A host to create: its name and, if its link is faulty, how.
pub struct HostSpec<'a> {
    /// Name.
    pub name: &'a str,
    /// Faults on its link.
    pub faults: Option<Faults>,
}

impl<'a> From<&'a str> for HostSpec<'a> {
    fn from(name: &'a str) -> Self {
        Self { name, faults: None }
    }
}

/// Whether this kernel has netem (tried on a scratch veth pair in a scratch namespace).
pub fn netem_available() -> bool {
    let ns = format!("pamrc-netem-{}", std::process::id());
    if ip(&["netns", "add", &ns]).is_err() {
        return false;
    }
    let ok = ip(&["-n", &ns, "link", "add", "nt0", "type", "veth", "peer", "name", "nt1"]).is_ok()
        && run(
            "ip",
            &[
                "netns", "exec", &ns, "tc", "qdisc", "add", "dev", "nt0", "root", "netem", "delay", "1ms",
            ],
        )
        .is_ok();
    let _ = ip(&["netns", "del", &ns]);
    ok
}

impl Lab {
    /// Creates the hosts (addresses .1, .2, ... in host order) on one bridged LAN.
    pub fn new<'a>(hosts: impl IntoIterator<Item = HostSpec<'a>>) -> Result<Self, String> {
        let n = LABS.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        let id = format!("{pid}-{n}");
        let mut lab = Lab {
            lan_ns: format!("pamrc-{id}-lan"),
            id,
            hosts: Vec::new(),
            etc: Vec::new(),
            taps: Vec::new(),
            namespaces: Vec::new(),
        };
        let netem = std::sync::OnceLock::new();
        lab.add_ns(&lab.lan_ns.clone())?;
        ip(&["-n", &lab.lan_ns, "link", "add", "br0", "type", "bridge"])?;
        ip(&["-n", &lab.lan_ns, "link", "set", "br0", "up"])?;
        let specs: Vec<HostSpec<'a>> = hosts.into_iter().collect();
        for (i, spec) in specs.iter().enumerate() {
            let ns = format!("pamrc-{}-{}", lab.id, spec.name);
            lab.add_ns(&ns)?;
            let ip4 = Ipv4Addr::new(SUBNET[0], SUBNET[1], SUBNET[2], 1 + i as u8);
            // Interface names are at most 15 bytes: p{pid}{lab}h{i}{side}.
            let dev = format!("p{}{}h{}a", pid % 1_000_000, n % 100, i);
            let lan_dev = format!("p{}{}h{}b", pid % 1_000_000, n % 100, i);
            let method = match spec.faults {
                None => None,
                Some(_) if *netem.get_or_init(netem_available) => Some(FaultMethod::Netem),
                Some(_) => Some(FaultMethod::TapRelay),
            };
            if method == Some(FaultMethod::TapRelay) {
                let faults = spec.faults.unwrap_or(Faults::LAB);
                let tap = TapLink::new(&ns, &dev, &lab.lan_ns, &lan_dev, faults, 0x1ab_0000 + i as u64)
                    .map_err(|e| format!("TAP link of {}: {e}", spec.name))?;
                lab.taps.push(tap);
            } else {
                ip(&[
                    "-n",
                    &ns,
                    "link",
                    "add",
                    &dev,
                    "type",
                    "veth",
                    "peer",
                    "name",
                    &lan_dev,
                    "netns",
                    &lab.lan_ns,
                ])?;
            }
            ip(&["-n", &lab.lan_ns, "link", "set", &lan_dev, "master", "br0"])?;
            ip(&["-n", &lab.lan_ns, "link", "set", &lan_dev, "up"])?;
            ip(&["-n", &ns, "addr", "add", &format!("{ip4}/{PREFIX}"), "dev", &dev])?;
            ip(&["-n", &ns, "link", "set", &dev, "up"])?;
            ip(&["-n", &ns, "link", "set", "lo", "up"])?;
            if method == Some(FaultMethod::Netem) {
                let faults = spec.faults.unwrap_or(Faults::LAB);
                let args = faults.netem_args();
                let args: Vec<&str> = args.iter().map(String::as_str).collect();
                let mut all = vec![
                    "netns",
                    "exec",
                    ns.as_str(),
                    "tc",
                    "qdisc",
                    "add",
                    "dev",
                    dev.as_str(),
                    "root",
                ];
                all.extend(&args);
                run("ip", &all)?;
            }
            if let Some(m) = method {
                eprintln!("lab {}: link of {} faulty by {m:?}", lab.id, spec.name);
            }
            lab.hosts.push(Host {
                name: spec.name.to_string(),
                ns,
                ip: ip4,
            });
        }
        // Every host resolves every other by `NAME.lab`.
        let mut hosts_file = String::from("127.0.0.1 localhost\n");
        for h in &lab.hosts {
            hosts_file.push_str(&format!("{} {}.lab\n", h.ip, h.name));
        }
        for h in lab.hosts.clone() {
            let dir = PathBuf::from("/etc/netns").join(&h.ns);
            std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            lab.etc.push(dir.clone());
            std::fs::write(dir.join("hosts"), &hosts_file).map_err(|e| format!("{}: {e}", dir.display()))?;
        }
        Ok(lab)
    }

    fn add_ns(&mut self, ns: &str) -> Result<(), String> {
        ip(&["netns", "add", ns])?;
        self.namespaces.push(ns.to_string());
        Ok(())
    }

    /// The host `name`.
    pub fn host(&self, name: &str) -> &Host {
        self.hosts
            .iter()
            .find(|h| h.name == name)
            .unwrap_or_else(|| panic!("no host {name} in lab {}", self.id))
    }

    /// `program args` to run on host `name` (`ip netns exec NS program args`).
    pub fn command(&self, host: &str, program: &str, args: &[&str]) -> Command {
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", &self.host(host).ns, program]).args(args);
        cmd
    }

    /// Packets the user-space fault relays saw and dropped (0, 0 under netem).
    pub fn relay_counts(&self) -> (u64, u64) {
        self.taps.iter().fold((0, 0), |(f, d), t| {
            (
                f + t.counts.frames.load(Ordering::Relaxed),
                d + t.counts.dropped.load(Ordering::Relaxed),
            )
        })
    }
}

impl Drop for Lab {
    fn drop(&mut self) {
        // Anything still running in the lab's namespaces was started by this test.
        for ns in &self.namespaces {
            if let Ok(out) = Command::new("ip").args(["netns", "pids", ns]).output() {
                for pid in String::from_utf8_lossy(&out.stdout).split_whitespace() {
                    let _ = Command::new("kill").args(["-KILL", pid]).status();
                }
            }
        }
        self.taps.clear();
        for ns in self.namespaces.iter().rev() {
            if let Err(e) = ip(&["netns", "del", ns]) {
                eprintln!("lab teardown: {e}");
            }
        }
        for dir in &self.etc {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}
