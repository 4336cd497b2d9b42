//! deploy/README.md's "A lab, step by step", walked literally on the lab's hosts: the test
//! reads the section's ```sh blocks from the file when it runs (so the doc and the test
//! cannot drift), and runs every command, in the doc's order, on the host the doc's prose
//! names (`PLACES`), with only the substitutions a test on one machine needs, each in one
//! table with its reason (`SUBSTITUTIONS`). Then it checks what a user of the doc expects:
//! from the dashboard host, with the key step 4 printed and the lab CA, the experiment of
//! step 7 runs over TLS and equals the in-process run, the dashboard draws, a call without
//! the key is refused UNAUTHENTICATED, a plaintext client does not connect, and the
//! observer certificate connects to the router and sees the rigs.
//!
//! Every host is a network namespace with a directory of its own standing for its
//! filesystem (`/etc/pamrc`, `/var/lib/pamrc`, `/usr/local/bin`, `/etc/systemd/system`,
//! `/opt/pamrc`, `/tmp`): the test never writes the machine's /etc, /var, /usr or /opt
//! (every command is checked for an unmapped system path before it runs, and the real paths
//! are compared before and after the walk). The doc's `pamrc` service user exists only
//! inside the hosts (passwd and group lines that `ip netns exec` binds over the machine's),
//! so its ownerships, `runuser -u pamrc` and the units' `User=` work as written.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use pamrc_client::{proto, Client, ClientConfig, API_KEY_ENV, CA_CERT_ENV};
use serde_json::{json, Value};

use crate::netns::{HostSpec, Lab};
use crate::probe;
use crate::proc::{Proc, Stream};
use crate::setup;

/// The section walked.
const SECTION: &str = "## A lab, step by step";
/// Where the administrator's commands run: the machine itself, outside the lab's network
/// (the doc: "not on the lab network if you can help it"), in a directory of its own.
const ADMIN: &str = "admin";
/// The server's API as step 7 names it.
const SERVER_URL: &str = "https://server.lab:50051";
/// Hang guard of one command of the doc (a loaded machine makes them slow, never wrong).
const COMMAND: Duration = Duration::from_secs(300);
/// Hang guard of the commands started in the background (step 7's experiment).
const BACKGROUND: Duration = Duration::from_secs(15 * 60);
/// How long the server may take to list both rigs once they serve.
const RIGS_ONLINE_S: f64 = 60.0;
/// The environment variable carrying a [`user_probe`]'s task, and its report's prefix.
const PROBE_ENV: &str = "PAMRC_WALKTHROUGH_PROBE";
const PROBE_PREFIX: &str = "WALKTHROUGH ";
/// The PATH systemd gives a unit.
const UNIT_PATH: &str = "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin";

/// A host of the doc's example lab, and the certificate step 2 issues for it.
struct Node {
    host: &'static str,
    role: &'static str,
    name: &'static str,
}

/// The example lab: "the router at router.lab, the server lab-server at server.lab, rigs
/// rig-a and rig-b, a dashboard dashboard" (each host resolves every other as `NAME.lab`).
const NODES: [Node; 5] = [
    Node {
        host: "router",
        role: "router",
        name: "lab-router",
    },
    Node {
        host: "server",
        role: "server",
        name: "lab-server",
    },
    Node {
        host: "rig-a",
        role: "rig",
        name: "rig-a",
    },
    Node {
        host: "rig-b",
        role: "rig",
        name: "rig-b",
    },
    Node {
        host: "dashboard",
        role: "observer",
        name: "dashboard",
    },
];
const ALL: &[&str] = &["router", "server", "rig-a", "rig-b", "dashboard"];

/// Where a block runs.
#[derive(Debug, Clone, Copy)]
enum Place {
    /// The administrator's machine ([`ADMIN`]).
    Admin,
    /// These hosts, as written (each host all the lines, then the next host).
    On(&'static [&'static str]),
    /// These hosts, each with the block's rig-a lines rewritten for the host's own role and
    /// name by [`AS_RIG_A`].
    AsRigA(&'static [&'static str]),
    /// Nowhere, for this reason.
    Not(&'static str),
}

/// Where each ```sh block of the section runs, by the step's heading number ("" before
/// "### 1.") and the block's index in the step, with the doc's words that say so. A block
/// the doc gains or loses fails the test until it is placed here.
const PLACES: &[(&str, usize, Place, &str)] = &[
    ("", 0, Place::On(ALL), "the layout \"on every host\": the service user and /etc/pamrc"),
    ("1.", 0, Place::Admin, "\"On an administrator's machine\""),
    ("2.", 0, Place::Admin, "the certificates are issued where pki/ca.key stays"),
    (
        "2.",
        1,
        Place::AsRigA(ALL),
        "\"For example to rig-a's host, then on it (the same lines with each host's role and name)\"; its scp line runs on the administrator's machine",
    ),
    ("3.", 0, Place::Admin, "\"On the administrator's machine\""),
    ("3.", 1, Place::On(&["router"]), "\"On the router host\""),
    ("4.", 0, Place::On(&["server"]), "\"On the server host, before the server starts\""),
    ("5.", 0, Place::On(&["server"]), "the server"),
    (
        "6.",
        0,
        Place::AsRigA(&["rig-a", "rig-b"]),
        "\"A simulated rig, one unit instance per rig id\": rig-a, and rig-b too (rig-b is hardware in the doc; there is none here)",
    ),
    ("6.", 1, Place::On(&["rig-b"]), "the hardware rig rig-b (its agent replaced, SUBSTITUTIONS)"),
    (
        "6.",
        2,
        Place::Not("the command line of the unit of the block before, which is not run either (no hardware)"),
        "\"By hand, the same agent is\"",
    ),
    ("7.", 0, Place::Admin, "\"From the administrator's machine to a user's\""),
    ("7.", 1, Place::On(&["dashboard"]), "\"on the user's machine\": the dashboard host"),
];

/// How rig-a's lines of a [`Place::AsRigA`] block read on another host, in this order
/// (`{host}`, `{role}`, `{name}`: the host's [`Node`]).
const AS_RIG_A: &[(&str, &str)] = &[
    ("@rig-a.lab:", "@{host}.lab:"),
    ("rig/rig-a", "{role}/{name}"),
    ("pki/rig/", "pki/{role}/"),
    ("rig-a", "{name}"),
];

/// When a substitution applies.
#[derive(Debug, Clone, Copy)]
enum When {
    /// A command line starting with this.
    Starts(&'static str),
    /// A command line containing this.
    Has(&'static str),
    /// An absolute path starting with this, anywhere in a command line or a unit's paths.
    Path(&'static str),
    /// Before the first command (the layout the doc describes in prose).
    Layout,
    /// After the last command of step N.
    After(&'static str),
}

/// What it does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Then {
    /// The line is not run.
    Skip,
    /// useradd: the user is made inside the lab's hosts only.
    User,
    /// This text is replaced by a value of this lab.
    Put(&'static str, Val),
    /// This text is appended.
    Append(&'static str),
    /// The path is the same path under the host's own directory.
    Map,
    /// scp: the files are copied into the destination host's directory.
    Scp,
    /// systemctl enable --now: the unit's command line is started in the host.
    Start,
    /// export: the variable is set for the host's later commands.
    Export,
    /// Runs; its output is the key.
    Key,
    /// Runs in the background, waited for at the end of its block.
    Background,
    /// The hooks of [`When::Layout`] and [`When::After`].
    Binary,
    Checkout,
    WaitRigs,
}

/// A value of this lab.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Val {
    /// The router host's address on the lab's LAN.
    RouterIp,
    /// The key step 4's `pamrc keys add` printed.
    Key,
}

/// A substitution: on which host (None: any), when, what, and why.
struct Sub {
    on: Option<&'static str>,
    when: When,
    then: Then,
    why: &'static str,
}

/// Everything the walk does otherwise than the doc says, and why. Command lines go through
/// the table in order: every matching Put/Append changes the line (later rows see the
/// change), the first matching row of another kind decides what is done with it (none: it
/// runs in `sh -c` on its host, as root); then the paths are mapped.
const SUBSTITUTIONS: &[Sub] = &[
    // ---- the layout of every host ---------------------------------------------------------
    Sub {
        on: None,
        when: When::Layout,
        then: Then::Binary,
        why: "`cargo build --release && install target/release/pamrc /usr/local/bin/` (the doc's prose): each host's /usr/local/bin/pamrc is a symbolic link to a hard link of the binary cargo built for this test (CARGO_BIN_EXE_pamrc; the hard link, or a copy across filesystems, because cargo's target directory may be under root's 0700 home, out of the pamrc user's reach), that directory first on PATH",
    },
    Sub {
        on: None,
        when: When::Layout,
        then: Then::Checkout,
        why: "the lines naming deploy/ and clients/ run in a checkout of the repository: each host's home (its working directory and $HOME) holds a copy of deploy/ (no command can change the repository's) and a link to clients/ (only read; PYTHONDONTWRITEBYTECODE)",
    },
    Sub {
        on: None,
        when: When::Path("/etc/pamrc"),
        then: Then::Map,
        why: "the lab's configuration: the host's own directory, never the machine's /etc",
    },
    Sub {
        on: None,
        when: When::Path("/etc/systemd/system"),
        then: Then::Map,
        why: "the units the doc installs: the host's own directory (units were once installed into the machine's /etc/systemd/system by accident: never again)",
    },
    Sub {
        on: None,
        when: When::Path("/var/lib/pamrc"),
        then: Then::Map,
        why: "the server's data directory: the host's own directory, never the machine's /var",
    },
    Sub {
        on: None,
        when: When::Path("/usr/local/bin"),
        then: Then::Map,
        why: "the binary's install directory: the host's own (see the first row)",
    },
    Sub {
        on: None,
        when: When::Path("/opt/pamrc"),
        then: Then::Map,
        why: "the hardware agent's virtual environment: the host's own directory (not made, see python3 -m venv)",
    },
    Sub {
        on: None,
        when: When::Path("/tmp/"),
        then: Then::Map,
        why: "each host has a /tmp of its own: what step 2 and 3 copy to a host lands in that host's",
    },
    // ---- the service user -----------------------------------------------------------------
    Sub {
        on: None,
        when: When::Starts("useradd "),
        then: Then::User,
        why: "the `pamrc` system user exists only inside the lab's hosts: its passwd and group lines (a system id free on this machine, the home and shell of the line, the home mapped) go into each host's /etc/netns/NS/, which ip netns exec binds over /etc/passwd and /etc/group as it does the hosts file, and which the lab removes; useradd itself would write the machine's /etc/passwd, /etc/shadow and their lock files. The doc's -o/-g pamrc, runuser -u pamrc and the units' User=/Group= then work as written",
    },
    // ---- values of this lab ---------------------------------------------------------------
    Sub {
        on: None,
        when: When::Has("192.0.2.10"),
        then: Then::Put("192.0.2.10", Val::RouterIp),
        why: "the doc's example address of the router (TEST-NET-1) is the router host's address on the lab's LAN, in its certificate (--san) and in rig.env alike",
    },
    Sub {
        on: None,
        when: When::Has("pamrc_..."),
        then: Then::Put("pamrc_...", Val::Key),
        why: "\"the key of step 4\": the one `pamrc keys add` printed there",
    },
    Sub {
        on: None,
        when: When::Has("examples/dashboard.py"),
        then: Then::Append("--frames 3"),
        why: "headless: the dashboard's own option to draw 3 frames off-screen and exit (there is no display, and a live window never ends)",
    },
    Sub {
        on: None,
        when: When::Has("pamrc serve --config serve.toml"),
        then: Then::Append("--data-dir /var/lib/pamrc"),
        why: "serve.toml's data-dir is the absolute /var/lib/pamrc, inside a file no command line shows: the same path as a flag (a flag overrides its key, step 5), which is then mapped like every other",
    },
    // ---- commands done otherwise ----------------------------------------------------------
    Sub {
        on: Some("rig-a"),
        when: When::Starts("echo 'PAMRC_ROUTER="),
        then: Then::Skip,
        why: "\"only where router.lab does not resolve\": it resolves on rig-a's host. rig-b's host runs it (with the router's address), so that the address path is walked too",
    },
    Sub {
        on: None,
        when: When::Starts("scp "),
        then: Then::Scp,
        why: "no ssh between the hosts: `scp FILES USER@HOST.lab:/tmp/`, run on the administrator's machine, copies the files into that host's /tmp",
    },
    Sub {
        on: None,
        when: When::Starts("systemctl enable --now pamrc-rig-agent@"),
        then: Then::Skip,
        why: "rig-b is hardware in the doc: here it is pamrc-rig-sim@rig-b, started by step 6's simulated rig block, run for rig-b too",
    },
    Sub {
        on: None,
        when: When::Starts("systemctl enable --now "),
        then: Then::Start,
        why: "no systemd in the namespaces: the ExecStart= of the unit file the doc installed (the host's /etc/systemd/system), with its Environment=, EnvironmentFile= and WorkingDirectory=, %i and ${VAR} expanded, runs in the host's namespace as root, a child of the test killed at its end; User=/Group= by setpriv (util-linux), as the lab's pamrc user; the sandboxing, LimitNOFILE= and Restart= are not applied (the test asserts instead that no unit exited); the test then waits for the unit's ready line (READY), as a user waits for `systemctl status`",
    },
    Sub {
        on: None,
        when: When::Starts("journalctl "),
        then: Then::Skip,
        why: "no journal: the test reads the units' output (PAMRC_LAB_VERBOSE=1 shows it)",
    },
    Sub {
        on: None,
        when: When::Starts("python3 -m venv "),
        then: Then::Skip,
        why: "no virtual environment, no pip: the python of PATH (the test's virtual environment) with this worktree's clients/python on PYTHONPATH stands for it",
    },
    Sub {
        on: None,
        when: When::Has("pamrc keys add "),
        then: Then::Key,
        why: "runs as written (as the pamrc user, by runuser); the key it prints is kept for step 7 (\"hand it to alice\")",
    },
    Sub {
        on: None,
        when: When::Starts("export "),
        then: Then::Export,
        why: "each line is its own sh: the variable is set for the host's later commands",
    },
    Sub {
        on: None,
        when: When::Starts("pamrc experiment "),
        then: Then::Background,
        why: "started, and waited for at the end of its block: the dashboard of the next line watches it run (one after the other, the dashboard would wait a minute for a sample of an idle rig)",
    },
    // ---- waits and copies the doc leaves to the reader --------------------------------------
    Sub {
        on: None,
        when: When::After("6."),
        then: Then::WaitRigs,
        why: "the rigs serve before the server has seen them: the test waits (at most a minute) until the server lists rig-a and rig-b online, asked from the dashboard host with step 4's key, as a user looks before starting an experiment",
    },
];

/// The line each unit prints when it is ready, by unit name prefix.
const READY: &[(&str, Stream, &str)] = &[
    ("pamrc-router", Stream::Err, "running as zenoh router"),
    ("pamrc-serve", Stream::Out, "pamrc serve listening on"),
    ("pamrc-rig-sim@", Stream::Err, "pamrc rig sim: serving"),
];

/// Paths of the machine the walk must leave as they were.
const SYSTEM: &[&str] = &[
    "/etc/passwd",
    "/etc/group",
    "/etc/pamrc",
    "/var/lib/pamrc",
    "/usr/local/bin/pamrc",
    "/opt/pamrc",
    "/etc/systemd/system/pamrc-router.service",
    "/etc/systemd/system/pamrc-serve.service",
    "/etc/systemd/system/pamrc-rig-sim@.service",
    "/etc/systemd/system/pamrc-rig-agent@.service",
];

/// Top directories no command may name unless mapped.
const SYSTEM_DIRS: &[&str] = &[
    "/etc", "/var", "/usr", "/opt", "/srv", "/boot", "/lib", "/root", "/home",
];

/// One ```sh block: its step, its index in the step, its commands (continuations joined,
/// comment lines dropped).
struct Block {
    step: String,
    index: usize,
    lines: Vec<String>,
}

/// The ```sh blocks of [`SECTION`] in `doc`.
fn doc_blocks(doc: &str) -> Vec<Block> {
    let start = doc
        .find(SECTION)
        .unwrap_or_else(|| panic!("deploy/README.md has no section `{SECTION}`"));
    let section = &doc[start + SECTION.len()..];
    let section = &section[..section.find("\n## ").unwrap_or(section.len())];
    let (mut blocks, mut step, mut index) = (Vec::new(), String::new(), 0);
    let mut fence: Option<Vec<String>> = None;
    for line in section.lines() {
        if fence.is_some() {
            if line.trim_start().starts_with("```") {
                let raw = fence.take().unwrap_or_default();
                blocks.push(Block {
                    step: step.clone(),
                    index,
                    lines: commands(&raw),
                });
                index += 1;
            } else if let Some(f) = fence.as_mut() {
                f.push(line.to_string());
            }
        } else if let Some(h) = line.strip_prefix("### ") {
            step = h.split_whitespace().next().unwrap_or_default().to_string();
            index = 0;
        } else if line.trim_start().starts_with("```sh") {
            fence = Some(Vec::new());
        }
    }
    assert!(fence.is_none(), "an unclosed ```sh block in `{SECTION}`");
    blocks
}

/// The commands of a block's lines: continuation lines joined, blank and comment lines out.
fn commands(raw: &[String]) -> Vec<String> {
    let mut out = Vec::new();
    let mut current = String::new();
    for line in raw {
        let line = line.trim();
        if current.is_empty() && (line.is_empty() || line.starts_with('#')) {
            continue;
        }
        match line.strip_suffix('\\') {
            Some(head) => {
                current.push_str(head.trim_end());
                current.push(' ');
            }
            None => {
                current.push_str(line);
                out.push(std::mem::take(&mut current));
            }
        }
    }
    if !current.is_empty() {
        out.push(current);
    }
    out
}

fn node(host: &str) -> &'static Node {
    NODES
        .iter()
        .find(|n| n.host == host)
        .unwrap_or_else(|| panic!("no host {host} in the doc's example lab"))
}

/// Rig-a's `line` as it reads on `host` ([`AS_RIG_A`]).
fn as_host(line: &str, host: &str) -> String {
    let n = node(host);
    AS_RIG_A.iter().fold(line.to_string(), |l, (from, to)| {
        l.replace(
            from,
            &to.replace("{host}", n.host)
                .replace("{role}", n.role)
                .replace("{name}", n.name),
        )
    })
}

/// Characters after which a path starts in a command line.
fn boundary(c: char) -> bool {
    c.is_whitespace() || "='\":>".contains(c)
}

/// The keys and values of a unit file's [Service] section, continuation lines joined.
fn unit_service(text: &str) -> Vec<(String, String)> {
    let joined = text.replace("\\\n", " ");
    let mut in_service = false;
    let mut out = Vec::new();
    for l in joined.lines().map(str::trim) {
        if l.starts_with('[') {
            in_service = l == "[Service]";
        } else if in_service && !l.is_empty() && !l.starts_with('#') {
            if let Some((k, v)) = l.split_once('=') {
                out.push((k.trim().to_string(), v.trim().to_string()));
            }
        }
    }
    out
}

/// What the machine's own [`SYSTEM`] paths are (existence and modification time).
fn system_state() -> Vec<String> {
    SYSTEM
        .iter()
        .map(|p| match std::fs::symlink_metadata(p) {
            Ok(m) => format!("{p}: present, modified {:?}", m.modified().ok()),
            Err(_) => format!("{p}: absent"),
        })
        .collect()
}

/// The highest id below 1000 that is neither a user's nor a group's on this machine (where
/// `useradd --system` takes its ids).
fn free_system_id() -> u32 {
    let used = |file: &str| -> Vec<u32> {
        std::fs::read_to_string(file)
            .unwrap_or_default()
            .lines()
            .filter_map(|l| l.split(':').nth(2)?.parse().ok())
            .collect()
    };
    let (users, groups) = (used("/etc/passwd"), used("/etc/group"));
    (100..1000)
        .rev()
        .find(|id| !users.contains(id) && !groups.contains(id))
        .expect("a free system id")
}

/// Copies directory `from` into `to` (files and directories; the repository's deploy/).
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap_or_else(|e| panic!("{}: {e}", to.display()));
    for entry in std::fs::read_dir(from).unwrap_or_else(|e| panic!("{}: {e}", from.display())) {
        let entry = entry.expect("directory entry");
        let target = to.join(entry.file_name());
        if entry.file_type().expect("file type").is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap_or_else(|e| panic!("{}: {e}", target.display()));
        }
    }
}

/// A unit started by the walk.
struct Unit {
    unit: String,
    host: String,
    ready: String,
    proc: Proc,
}

/// The walk's state.
struct Walk<'a> {
    lab: &'a Lab,
    root: &'a Path,
    key: Option<String>,
    /// The id of the lab's pamrc user and group.
    uid: Option<u32>,
    exports: BTreeMap<String, Vec<(String, String)>>,
    units: Vec<Unit>,
    background: Vec<(String, String, Instant, Proc)>,
    /// Host, command as run, and its standard output, of every command run.
    outputs: Vec<(String, String, Vec<String>)>,
}

impl<'a> Walk<'a> {
    fn new(lab: &'a Lab, root: &'a Path) -> Self {
        // Like the machine's /: every directory 0755, so that the service user of the units
        // reaches its files (the temporary directory itself is made 0700).
        let open = |d: &Path| {
            std::fs::set_permissions(d, std::os::unix::fs::PermissionsExt::from_mode(0o755)).expect("chmod 0755")
        };
        open(root);
        for host in ALL.iter().chain([&ADMIN]) {
            for d in ["etc/systemd/system", "var/lib", "usr/local/bin", "opt", "tmp", "home"] {
                let mut path = root.to_path_buf();
                for part in std::iter::once(*host).chain(d.split('/')) {
                    path.push(part);
                    std::fs::create_dir_all(&path).expect("host directory");
                    open(&path);
                }
            }
        }
        Walk {
            lab,
            root,
            key: None,
            uid: None,
            exports: BTreeMap::new(),
            units: Vec::new(),
            background: Vec::new(),
            outputs: Vec::new(),
        }
    }

    /// The directory standing for `host`'s filesystem.
    fn dir(&self, host: &str) -> PathBuf {
        self.root.join(host)
    }

    fn val(&self, v: Val) -> String {
        match v {
            Val::RouterIp => self.lab.host("router").ip.to_string(),
            Val::Key => self.key.clone().expect("step 4's key, before it is used"),
        }
    }

    /// Runs the hooks of the rows whose [`When`] is `when`.
    fn hooks(&mut self, when: impl Fn(&When) -> bool) {
        for s in SUBSTITUTIONS.iter().filter(|s| when(&s.when)) {
            eprintln!("walkthrough: {:?}: {}", s.then, s.why);
            self.hook(s.then);
        }
    }

    fn hook(&mut self, then: Then) {
        match then {
            Then::Binary => {
                let bin = self.root.join("bin");
                std::fs::create_dir_all(&bin).expect("bin/");
                let exe = bin.join("pamrc");
                if std::fs::hard_link(setup::pamrc(), &exe).is_err() {
                    std::fs::copy(setup::pamrc(), &exe).expect("copy the binary");
                }
                for host in ALL.iter().chain([&ADMIN]) {
                    std::os::unix::fs::symlink(&exe, self.dir(host).join("usr/local/bin/pamrc"))
                        .expect("link the binary");
                }
            }
            Then::Checkout => {
                for host in ALL.iter().chain([&ADMIN]) {
                    let home = self.dir(host).join("home");
                    copy_dir(&setup::repo().join("deploy"), &home.join("deploy"));
                    std::os::unix::fs::symlink(setup::repo().join("clients"), home.join("clients"))
                        .expect("link clients/");
                }
            }
            Then::WaitRigs => {
                let ca = self.dir("dashboard").join("etc/pamrc/pki/ca.crt");
                let env = [
                    (API_KEY_ENV.to_string(), self.val(Val::Key)),
                    (CA_CERT_ENV.to_string(), ca.to_str().expect("utf-8").to_string()),
                ];
                let r = self.user_probe("rigs-online", &env);
                assert_eq!(r["online"], true, "the server never listed rig-a and rig-b online: {r}");
            }
            other => panic!("{other:?} is not a hook"),
        }
    }

    /// `line` through [`SUBSTITUTIONS`] on `host`: the changed line and what to do with it.
    fn rewrite(&self, host: &str, line: &str) -> (String, Option<(Then, &'static str)>) {
        let mut text = line.trim().to_string();
        let mut action = None;
        for s in SUBSTITUTIONS {
            if s.on.is_some_and(|h| h != host) {
                continue;
            }
            let hit = match s.when {
                When::Starts(p) => text.starts_with(p),
                When::Has(p) => text.contains(p),
                _ => false,
            };
            if !hit {
                continue;
            }
            match s.then {
                Then::Put(t, v) => text = text.replace(t, &self.val(v)),
                Then::Append(t) => {
                    assert!(!text.contains('#'), "appending to a line with a comment: {text}");
                    text = format!("{text} {t}");
                }
                other => {
                    if action.is_none() {
                        action = Some((other, s.why));
                    }
                }
            }
        }
        (text, action)
    }

    /// `text` with the [`When::Path`] prefixes under `host`'s directory, checked to name no
    /// other system path.
    fn mapped(&self, host: &str, text: &str) -> String {
        let dir = self.dir(host);
        let dir = dir.to_str().expect("utf-8 path");
        let prefixes: Vec<&str> = SUBSTITUTIONS
            .iter()
            .filter_map(|s| match s.when {
                When::Path(p) => Some(p),
                _ => None,
            })
            .collect();
        let mut out = String::new();
        let mut rest = text;
        let mut prev: Option<char> = None;
        'outer: while let Some(c) = rest.chars().next() {
            if prev.is_none_or(boundary) {
                for p in &prefixes {
                    if let Some(after) = rest.strip_prefix(p) {
                        if p.ends_with('/') || after.chars().next().is_none_or(|n| n == '/' || boundary(n)) {
                            out.push_str(dir);
                            out.push_str(p);
                            rest = after;
                            prev = p.chars().last();
                            continue 'outer;
                        }
                    }
                }
            }
            out.push(c);
            rest = &rest[c.len_utf8()..];
            prev = Some(c);
        }
        self.assert_confined(&out, text);
        out
    }

    /// Panics if `text` names a system path outside the walk's directories.
    fn assert_confined(&self, text: &str, original: &str) {
        let root = self.root.to_str().expect("utf-8 path");
        for (i, c) in text.char_indices() {
            if c != '/' || text[..i].chars().last().is_some_and(|p| !boundary(p)) {
                continue;
            }
            let rest = &text[i..];
            if rest.starts_with(root) {
                continue;
            }
            for d in SYSTEM_DIRS {
                if rest
                    .strip_prefix(d)
                    .is_some_and(|after| after.chars().next().is_none_or(|n| n == '/' || boundary(n)))
                {
                    panic!(
                        "`{original}` would touch the machine's {d} (as `{text}`): map the path in SUBSTITUTIONS before it runs"
                    );
                }
            }
        }
    }

    /// Sets the environment of a user's command on `at` (the doc's exports last).
    fn user_env(&self, at: &str, cmd: &mut Command) {
        let dir = self.dir(at);
        let path = format!(
            "{}:{}",
            dir.join("usr/local/bin").display(),
            std::env::var("PATH").unwrap_or_default()
        );
        cmd.current_dir(dir.join("home"))
            .env("HOME", dir.join("home"))
            .env("PATH", path)
            .env("PYTHONPATH", dir.join("home/clients/python"))
            .env("PYTHONDONTWRITEBYTECODE", "1")
            // Only what the doc exports reaches its commands.
            .env_remove(API_KEY_ENV)
            .env_remove(CA_CERT_ENV);
        for (k, v) in self.exports.get(at).into_iter().flatten() {
            cmd.env(k, v);
        }
    }

    /// `sh -c script` as root on `at` (the administrator's machine, or a lab host).
    fn shell(&self, at: &str, script: &str) -> Command {
        let mut cmd = if at == ADMIN {
            Command::new("sh")
        } else {
            self.lab.command(at, "sh", &[])
        };
        cmd.arg("-c").arg(script);
        self.user_env(at, &mut cmd);
        cmd
    }

    /// Runs `script` on `at` to its end; its standard output.
    fn run(&mut self, at: &str, script: &str) -> Vec<String> {
        let mut p = Proc::spawn(&format!("`{script}` on {at}"), self.shell(at, script));
        let (ok, out) = p.wait_exit(COMMAND);
        assert!(
            ok,
            "deploy/README.md's `{script}` failed on {at} (or ran past the {COMMAND:?} hang guard):\n{}",
            p.tail()
        );
        self.outputs.push((at.to_string(), script.to_string(), out.clone()));
        out
    }

    fn block(&mut self, b: &Block, place: Place) {
        match place {
            Place::Not(why) => {
                for line in &b.lines {
                    eprintln!("walkthrough [nowhere] $ {line}\n  not run: {why}");
                }
            }
            Place::Admin => {
                for line in &b.lines {
                    self.line(ADMIN, line);
                }
            }
            Place::On(hosts) => {
                for host in hosts {
                    for line in &b.lines {
                        self.line(host, line);
                    }
                }
            }
            Place::AsRigA(hosts) => {
                for host in hosts {
                    for line in &b.lines {
                        self.line(host, &as_host(line, host));
                    }
                }
            }
        }
        for (host, text, started, mut p) in std::mem::take(&mut self.background) {
            let (ok, out) = p.wait_exit(BACKGROUND);
            assert!(
                ok,
                "deploy/README.md's `{text}` failed on {host} (or ran past the {BACKGROUND:?} hang guard):\n{}",
                p.tail()
            );
            eprintln!("walkthrough [{host}] `{text}` took {:?}", started.elapsed());
            self.outputs.push((host, text, out));
        }
    }

    fn line(&mut self, host: &str, raw: &str) {
        let (text, action) = self.rewrite(host, raw);
        let at = if matches!(action, Some((Then::Scp, _))) {
            ADMIN
        } else {
            host
        };
        eprintln!("walkthrough [{at}] $ {raw}");
        if text != raw.trim() {
            // The key stays out of the log.
            let shown = match &self.key {
                Some(k) => text.replace(k.as_str(), "pamrc_(step 4's key)"),
                None => text.clone(),
            };
            eprintln!("  as: {shown}");
        }
        match action {
            Some((Then::Skip, why)) => eprintln!("  not run: {why}"),
            Some((Then::User, _)) => self.user(host, &text),
            Some((Then::Scp, _)) => self.scp(&text),
            Some((Then::Start, _)) => {
                let unit = text.trim_start_matches("systemctl enable --now ").trim().to_string();
                self.start(host, &unit);
            }
            Some((Then::Export, _)) => self.export(host, &text),
            Some((Then::Key, _)) => {
                let script = self.mapped(host, &text);
                let out = self.run(host, &script);
                let key = out
                    .iter()
                    .find(|l| l.starts_with("pamrc_"))
                    .unwrap_or_else(|| panic!("`{text}` printed no key: {out:?}"));
                self.key = Some(key.trim().to_string());
            }
            Some((Then::Background, _)) => {
                let script = self.mapped(host, &text);
                let p = Proc::spawn(&format!("`{script}` on {host}"), self.shell(host, &script));
                self.background.push((host.to_string(), script, Instant::now(), p));
            }
            None => {
                let script = self.mapped(host, &text);
                self.run(host, &script);
            }
            Some((other, _)) => panic!("{other:?} is not what a command line becomes"),
        }
    }

    /// `useradd --system --home-dir HOME --shell SHELL NAME` on `host`: NAME's passwd and
    /// group lines in the host's /etc/netns/NS/ (bound over /etc/passwd and /etc/group
    /// inside the host; the lab removes the directory), under an id free on this machine.
    fn user(&mut self, host: &str, text: &str) {
        let words: Vec<&str> = text.split_whitespace().collect();
        let arg = |flag: &str| {
            words
                .iter()
                .position(|w| *w == flag)
                .and_then(|i| words.get(i + 1))
                .copied()
                .unwrap_or_else(|| panic!("`{text}` has no {flag}"))
        };
        assert!(words.contains(&"--system"), "`{text}`: a system user");
        let (home, shell) = (self.mapped(host, arg("--home-dir")), arg("--shell"));
        let name = words.last().copied().expect("the user's name");
        let id = *self.uid.get_or_insert_with(free_system_id);
        let etc = PathBuf::from("/etc/netns").join(&self.lab.host(host).ns);
        assert!(etc.is_dir(), "the lab made {}", etc.display());
        for (file, line) in [
            ("passwd", format!("{name}:x:{id}:{id}:{name}:{home}:{shell}")),
            ("group", format!("{name}:x:{id}:")),
        ] {
            let real = std::fs::read_to_string(Path::new("/etc").join(file)).expect("the machine's /etc file");
            assert!(
                !real.lines().any(|l| l.starts_with(&format!("{name}:"))),
                "the machine has a {name} in /etc/{file} already"
            );
            std::fs::write(etc.join(file), format!("{}\n{line}\n", real.trim_end()))
                .unwrap_or_else(|e| panic!("{}: {e}", etc.join(file).display()));
        }
        eprintln!("  user {name} (id {id}, home {home}) inside {host} only");
    }

    /// `scp FILES... USER@HOST.lab:DIR`: the administrator's files into that host's DIR.
    fn scp(&self, text: &str) {
        let words: Vec<&str> = text
            .split_whitespace()
            .skip(1)
            .filter(|w| !w.starts_with('-'))
            .collect();
        let (dest, sources) = words.split_last().expect("scp FILES... DEST");
        let (user_host, path) = dest
            .split_once(':')
            .unwrap_or_else(|| panic!("`{text}`: the destination is not USER@HOST:PATH"));
        let name = user_host.rsplit('@').next().unwrap_or(user_host);
        let host = name
            .strip_suffix(".lab")
            .filter(|h| ALL.contains(h))
            .unwrap_or_else(|| panic!("`{text}`: {name} is no host of the example lab"));
        let dir = PathBuf::from(self.mapped(host, path));
        assert!(dir.is_dir(), "`{text}`: no directory {} on {host}", dir.display());
        for s in sources {
            let from = self.dir(ADMIN).join("home").join(s);
            let to = dir.join(Path::new(s).file_name().expect("a file name"));
            std::fs::copy(&from, &to)
                .unwrap_or_else(|e| panic!("`{text}`: {} to {}: {e}", from.display(), to.display()));
        }
    }

    /// `export NAME=VALUE` on `host`: NAME's value, as sh makes it, for the host's later
    /// commands.
    fn export(&mut self, host: &str, text: &str) {
        let name = text
            .strip_prefix("export ")
            .and_then(|r| r.split_once('='))
            .map(|(n, _)| n.trim().to_string())
            .unwrap_or_else(|| panic!("`{text}` is not `export NAME=VALUE`"));
        let script = format!("{}\nprintf '%s' \"${name}\"", self.mapped(host, text));
        let value = self.run(host, &script).join("\n");
        eprintln!("  {name}={}", if name == API_KEY_ENV { "(the key)" } else { &value });
        self.exports.entry(host.to_string()).or_default().push((name, value));
    }

    /// `systemctl enable --now UNIT` on `host`: the unit file's command line, ready.
    fn start(&mut self, host: &str, unit: &str) {
        let (file, instance) = match unit.split_once('@') {
            Some((base, instance)) => (format!("{base}@.service"), instance),
            None => (format!("{}.service", unit.trim_end_matches(".service")), ""),
        };
        let path = self.dir(host).join("etc/systemd/system").join(&file);
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
            panic!(
                "systemctl enable --now {unit} on {host}: no unit file {} ({e}); the doc's install line did not put it there",
                path.display()
            )
        });
        let service = unit_service(&text);
        let values = |key: &str| {
            service
                .iter()
                .filter(move |(k, _)| k == key)
                .map(|(_, v)| v.clone())
                .collect::<Vec<_>>()
        };
        // systemd: Environment= in order, then the EnvironmentFile= files over them.
        let mut env = BTreeMap::from([("PATH".to_string(), UNIT_PATH.to_string())]);
        for v in values("Environment") {
            for a in v.split_whitespace() {
                let (k, x) = a.split_once('=').unwrap_or_else(|| panic!("{file}: Environment={v}"));
                env.insert(k.to_string(), x.trim_matches('"').to_string());
            }
        }
        for v in values("EnvironmentFile") {
            let (optional, p) = v.strip_prefix('-').map_or((false, v.as_str()), |p| (true, p));
            let p = self.mapped(host, p);
            match std::fs::read_to_string(&p) {
                Ok(t) => {
                    for l in t
                        .lines()
                        .map(str::trim)
                        .filter(|l| !l.is_empty() && !l.starts_with('#'))
                    {
                        let (k, x) = l.split_once('=').unwrap_or_else(|| panic!("{p}: {l}"));
                        env.insert(k.trim().to_string(), x.trim().trim_matches('"').to_string());
                    }
                }
                Err(_) if optional => {}
                Err(e) => panic!("{file}: EnvironmentFile={p}: {e}"),
            }
        }
        let dir = values("WorkingDirectory").pop().unwrap_or_else(|| "/".into());
        let dir = self.mapped(host, &dir);
        let mut exec = values("ExecStart")
            .pop()
            .unwrap_or_else(|| panic!("{file} has no ExecStart="))
            .replace("%i", instance);
        for (k, v) in &env {
            exec = exec.replace(&format!("${{{k}}}"), v);
        }
        assert!(!exec.contains('$'), "{file}: a variable the unit does not set: {exec}");
        let (exec, _) = self.rewrite(host, &exec);
        let exec = self.mapped(host, &exec);
        let mut argv: Vec<String> = Vec::new();
        if let Some(user) = values("User").pop() {
            let group = values("Group").pop().unwrap_or_else(|| user.clone());
            argv.extend(
                [
                    "setpriv",
                    &format!("--reuid={user}"),
                    &format!("--regid={group}"),
                    "--init-groups",
                    "--",
                ]
                .map(String::from),
            );
        }
        argv.extend(exec.split_whitespace().map(String::from));
        eprintln!(
            "  unit {file}: in {dir}, {} {}",
            env.iter()
                .map(|(k, v)| format!("{k}={v}"))
                .collect::<Vec<_>>()
                .join(" "),
            argv.join(" ")
        );
        let args: Vec<&str> = argv[1..].iter().map(String::as_str).collect();
        let mut cmd = self.lab.command(host, &argv[0], &args);
        cmd.env_clear().envs(&env).current_dir(&dir);
        let proc = Proc::spawn(&format!("{unit} on {host}"), cmd);
        let (_, stream, ready) = READY
            .iter()
            .find(|(u, ..)| unit.starts_with(u))
            .unwrap_or_else(|| panic!("no ready line of {unit} in READY"));
        let ready = proc.expect_line(setup::START, |s, l| s == *stream && l.contains(ready));
        eprintln!("  ready: {ready}");
        self.units.push(Unit {
            unit: unit.to_string(),
            host: host.to_string(),
            ready,
            proc,
        });
    }

    /// Runs [`user_probe`] `check` on the dashboard host with the user's environment and
    /// `env`; its report.
    fn user_probe(&self, check: &str, env: &[(String, String)]) -> Value {
        let exe = std::env::current_exe().expect("the test binary's path");
        let mut cmd = self.lab.command(
            "dashboard",
            exe.to_str().expect("utf-8 path"),
            &[
                "--exact",
                "walkthrough::user_probe",
                "--ignored",
                "--nocapture",
                "--test-threads=1",
                "-q",
            ],
        );
        self.user_env("dashboard", &mut cmd);
        let task =
            json!({"check": check, "server": SERVER_URL, "rigs": ["rig-a", "rig-b"], "timeout_s": RIGS_ONLINE_S});
        cmd.envs(env.iter().map(|(k, v)| (k, v)))
            .env(PROBE_ENV, task.to_string());
        let mut p = Proc::spawn(&format!("user probe {check} on dashboard"), cmd);
        let line = p.expect_line(Duration::from_secs_f64(RIGS_ONLINE_S + 120.0), |_, l| {
            l.starts_with(PROBE_PREFIX)
        });
        p.wait_exit(Duration::from_secs(30));
        serde_json::from_str(line.trim_start_matches(PROBE_PREFIX)).expect("probe JSON")
    }

    /// The standard output of the first command run containing `what`.
    fn output_of(&self, what: &str) -> &[String] {
        self.outputs
            .iter()
            .find(|(_, c, _)| c.contains(what))
            .map(|(_, _, o)| o.as_slice())
            .unwrap_or_else(|| panic!("no command `{what}` ran"))
    }
}

#[test]
fn the_deploy_readme_lab_walkthrough_is_green() {
    crate::lab_or_skip!();
    let started = Instant::now();
    let before = system_state();
    let doc = std::fs::read_to_string(setup::repo().join("deploy/README.md")).expect("deploy/README.md");
    let blocks = doc_blocks(&doc);

    // The doc and the tables agree: every block placed, every place a block; every node's
    // certificate in the doc's copy table; step 7's server the one the checks call.
    let place_of = |b: &Block| {
        PLACES
            .iter()
            .find(|(s, i, ..)| *s == b.step && *i == b.index)
            .map(|(_, _, p, words)| (*p, *words))
            .unwrap_or_else(|| {
                panic!(
                    "deploy/README.md's block {} of step `{}` (`{}`) has no place in PLACES: say on which host it runs",
                    b.index,
                    b.step,
                    b.lines.first().map_or("", String::as_str)
                )
            })
    };
    for b in &blocks {
        place_of(b);
    }
    for (s, i, ..) in PLACES {
        assert!(
            blocks.iter().any(|b| b.step == *s && b.index == *i),
            "PLACES names block {i} of step `{s}`, which deploy/README.md's `{SECTION}` no longer has"
        );
    }
    for n in &NODES {
        let pair = format!("`{}/{}.crt`", n.role, n.name);
        assert!(doc.contains(&pair), "the doc's copy table lacks {pair} for {}", n.host);
    }
    assert!(
        doc.contains(&format!("--server {SERVER_URL} --server-rig rig-a")),
        "step 7 no longer calls {SERVER_URL}"
    );

    let lab = Lab::new(ALL.iter().map(|h| HostSpec::from(*h))).expect("lab");
    let root = tempfile::tempdir().expect("temp dir");
    let mut walk = Walk::new(&lab, root.path());
    walk.hooks(|w| matches!(w, When::Layout));
    let mut step: Option<String> = None;
    for b in &blocks {
        if step.as_deref() != Some(b.step.as_str()) {
            if let Some(prev) = step.take() {
                walk.hooks(|w| matches!(w, When::After(s) if *s == prev));
            }
            step = Some(b.step.clone());
        }
        let (place, words) = place_of(b);
        eprintln!("walkthrough: step {:?} block {}: {place:?} ({words})", b.step, b.index);
        walk.block(b, place);
    }
    if let Some(prev) = step {
        walk.hooks(|w| matches!(w, When::After(s) if *s == prev));
    }
    eprintln!("walkthrough: the doc's commands ran in {:?}", started.elapsed());

    // ---- what a user of the doc expects ----------------------------------------------------
    // The server requires keys and speaks TLS (step 5's two lines).
    let server = walk
        .units
        .iter()
        .find(|u| u.unit == "pamrc-serve")
        .expect("step 5 started pamrc-serve");
    assert!(
        server.ready.contains("auth: API keys") && server.ready.contains("TLS"),
        "the server's ready line: {}",
        server.ready
    );
    // Step 7's experiment, through the server over TLS with alice's key, found what the same
    // experiment finds in process.
    let results = walk.dir("dashboard").join("home/out/results.json");
    let remote: Value =
        serde_json::from_str(&std::fs::read_to_string(&results).expect("step 7's out/results.json")).expect("JSON");
    let local_dir = tempfile::tempdir().expect("temp dir");
    let local = setup::in_process("bifurcation-open", local_dir.path());
    setup::assert_same_results(&remote, &local);
    // The dashboard connected with the same environment and drew its frames.
    let drew = walk.output_of("examples/dashboard.py");
    eprintln!("walkthrough: the dashboard: {drew:?}");
    assert!(
        drew.iter().any(|l| l.starts_with("drew 3 frames")),
        "the dashboard's output: {drew:?}"
    );
    // With the doc's environment the key is alice's, an admin, over TLS; the same call
    // without the key is refused UNAUTHENTICATED; a plaintext client does not connect.
    let user = walk.user_probe("refused", &[]);
    eprintln!("walkthrough: the user's checks: {user}");
    assert_eq!(user["principal"], "alice", "{user}");
    assert_eq!(user["role"], "Admin", "{user}");
    assert_eq!(user["tls"], true, "{user}");
    assert_eq!(user["no_key_code"], "Unauthenticated", "a call without the key: {user}");
    assert!(
        user["plaintext_error"].is_string(),
        "a plaintext client of the TLS port: {user}"
    );
    // The dashboard host's observer certificate (step 2's copy) connects to the router and
    // sees the rigs, as the doc's last paragraph says.
    let dash_etc = walk.dir("dashboard").join("etc/pamrc");
    let task = json!({
        "kind": "connect", "endpoint": setup::ROUTER, "connect_timeout_ms": 3000,
        "ca": "pki/ca.crt", "cert": "pki/observer/dashboard.crt", "key": "pki/observer/dashboard.key",
    });
    let mut p = Proc::spawn(
        "observer probe on dashboard",
        probe::command(&lab, "dashboard", &dash_etc, &task),
    );
    let line = p.expect_line(Duration::from_secs(120), |_, l| probe::parse(l).is_some());
    p.wait_exit(Duration::from_secs(20));
    let seen = probe::parse(&line).expect("probe JSON");
    assert_eq!(seen["opened"], true, "the dashboard's observer certificate: {seen}");
    assert_eq!(
        seen["rigs"],
        json!(["rig-a", "rig-b"]),
        "a dashboard sees the rigs: {seen}"
    );

    // Every unit ran throughout (systemd would have restarted one that exited), and the
    // server stops cleanly on SIGTERM (`systemctl stop`).
    for u in &mut walk.units {
        assert!(u.proc.running(), "{} on {} exited\n{}", u.unit, u.host, u.proc.tail());
    }
    while let Some(mut u) = walk.units.pop() {
        let (ok, _) = u.proc.terminate(Duration::from_secs(30));
        if u.unit == "pamrc-serve" {
            assert!(ok, "the server did not stop cleanly on SIGTERM\n{}", u.proc.tail());
        }
    }
    assert_eq!(
        system_state(),
        before,
        "the walk changed the machine's own paths (it must only write its directories)"
    );
    eprintln!("walkthrough: green in {:?}", started.elapsed());
}

/// The user's side of the checks, run on the dashboard host by the walk (this test binary
/// again, under `ip netns exec`, its task in [`PROBE_ENV`]); prints `WALKTHROUGH {json}`.
#[test]
#[ignore = "run by the walkthrough inside the lab's dashboard host, as a user's program"]
fn user_probe() {
    let Ok(task) = std::env::var(PROBE_ENV) else {
        eprintln!("{PROBE_ENV} is not set: nothing to check (the walkthrough runs this inside its lab)");
        return;
    };
    let task: Value = serde_json::from_str(&task).expect("task JSON");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let report = rt.block_on(async {
        match task["check"].as_str() {
            Some("rigs-online") => rigs_online(&task).await,
            Some("refused") => refused(&task).await,
            other => json!({"error": format!("unknown check {other:?}")}),
        }
    });
    println!("{PROBE_PREFIX}{report}");
}

/// Waits until the server lists the task's rigs online (with PAMRC_API_KEY and
/// PAMRC_CA_CERT), at most its timeout.
async fn rigs_online(task: &Value) -> Value {
    let server = task["server"].as_str().unwrap_or_default();
    let want: Vec<&str> = task["rigs"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(Value::as_str)
        .collect();
    let deadline = Instant::now() + Duration::from_secs_f64(task["timeout_s"].as_f64().unwrap_or(60.0));
    let client = match Client::connect_with(ClientConfig::new(server).client_id("walkthrough")).await {
        Ok(c) => c,
        Err(e) => return json!({"online": false, "error": format!("connect to {server}: {e}")}),
    };
    loop {
        let rigs = client.rigs().await;
        let online: Vec<String> = rigs
            .as_ref()
            .map(|r| {
                r.iter()
                    .filter(|r| r.online)
                    .filter_map(|r| r.info.as_ref().map(|i| i.id.clone()))
                    .collect()
            })
            .unwrap_or_default();
        if want.iter().all(|w| online.iter().any(|o| o == w)) {
            return json!({"online": true, "rigs": online});
        }
        if Instant::now() > deadline {
            return json!({"online": false, "rigs": online, "error": rigs.err().map(|e| e.to_string())});
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// Who the environment's key is; the code of the same call without it; whether a plaintext
/// client of the server's port connects.
async fn refused(task: &Value) -> Value {
    let server = task["server"].as_str().unwrap_or_default();
    let mut report = json!({});
    match Client::connect_with(ClientConfig::new(server).client_id("walkthrough")).await {
        Ok(c) => match c.who_am_i().await {
            Ok(w) => {
                report["principal"] = json!(w.principal);
                report["role"] =
                    json!(proto::Role::try_from(w.role).map_or_else(|_| w.role.to_string(), |r| format!("{r:?}")));
                report["tls"] = json!(w.tls);
            }
            Err(e) => report["who_am_i_error"] = json!(e.to_string()),
        },
        Err(e) => report["connect_error"] = json!(e.to_string()),
    }
    // The CA of the environment, no key.
    let ca = std::env::var(CA_CERT_ENV).ok().and_then(|p| std::fs::read(p).ok());
    match ca {
        None => report["no_key_error"] = json!(format!("{CA_CERT_ENV} names no readable file")),
        Some(pem) => match Client::connect_with(ClientConfig::new(server).without_env().ca_pem(pem)).await {
            Ok(c) => match c.rigs().await {
                Ok(r) => report["no_key_code"] = json!(format!("Ok ({} rigs)", r.len())),
                Err(e) => {
                    report["no_key_code"] = json!(e.code().map(|c| format!("{c:?}")));
                    report["no_key_message"] = json!(e.to_string());
                }
            },
            Err(e) => report["no_key_error"] = json!(e.to_string()),
        },
    }
    // The key over plaintext to the same port.
    let plain = server.replacen("https://", "http://", 1);
    let key = std::env::var(API_KEY_ENV).unwrap_or_default();
    match Client::connect_with(ClientConfig::new(&plain).without_env().api_key(&key)).await {
        Ok(_) => report["plaintext_error"] = Value::Null,
        Err(e) => report["plaintext_error"] = json!(e.to_string()),
    }
    report
}
