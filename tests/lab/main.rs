//! Acceptance tests of a lab deployment on separate hosts: each host a Linux network
//! namespace (router, server, rigs, clients, rogues), linked by veth pairs to one LAN bridge,
//! running the `deploy/` configuration as shipped: the lab profile router with mutual TLS
//! and access control, `serve.toml`, the systemd units' command lines, certificates from
//! `pamrc certs`. They need root (CI runs as root) and skip with a message elsewhere.
//!
//! Labs are independent (their namespaces, devices and `/etc/netns` entries are named after
//! the test process and a counter, the LAN exists only inside them), so the tests run beside
//! each other and beside the other test binaries; none asserts how fast anything happened
//! (that is what a loaded machine changes), only what happened, each wait with a hang guard.
//!
//! - [`secure`]: the experiment through the server from a fifth host equals the in-process
//!   run; strangers cannot connect; another rig's certificate cannot command, forge or
//!   lease rig-a; each denial observed.
//! - [`restart`]: the router killed mid-session, then restarted.
//! - [`faults`]: loss and delay on the rigs' links (netem, or its user-space equivalent).
//! - [`serve_config`]: `pamrc serve --config deploy/serve.toml` as documented.
//! - [`walkthrough`]: deploy/README.md's "A lab, step by step", run from the doc's own commands.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]
#![allow(
    clippy::disallowed_methods,
    reason = "probes pace their traffic with short sleeps on plain threads"
)]

mod faults;
mod netem;
mod netns;
mod probe;
mod proc;
mod restart;
mod secure;
mod serve_config;
mod setup;
mod walkthrough;
