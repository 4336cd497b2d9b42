//! Integration tests of the `pamrc` binary and library, one module per area.

mod cli_errors;
mod experiments;
mod util;
