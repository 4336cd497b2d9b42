//! Multi-process integration tests of the zenoh rig protocol: real `pamrc rig sim`,
//! `pamrc router` and Python agent processes, the test as controller over loopback.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

mod arm;
mod configs;
mod lockstep;
mod presence;
mod python;
mod realtime;
mod safety;
mod util;
