//! Integration tests of the `pamrc` binary and library, one module per area.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod access;
mod calibrate;
mod cli_errors;
mod connections;
mod dashboard;
mod deploy;
mod experiments;
mod house;
mod labs;
mod multirig;
mod online;
mod queue;
mod robustness;
mod server;
mod streams;
mod util;
