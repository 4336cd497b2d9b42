//! `pamrc`: the command line. Parses arguments, builds configuration and calls into the
//! library; nothing else lives here.

mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}
