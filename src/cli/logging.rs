//! Logs on stderr: text for people, or one JSON object per line for log collectors
//! (`--log-format json`, e.g. journald → Loki or Elasticsearch). `PAMRC_LOG` sets the filter
//! (tracing's `EnvFilter` syntax, e.g. `PAMRC_LOG=info,pamrc_server=debug`).

/// How log lines are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines (colours on a terminal only).
    #[default]
    Text,
    /// One JSON object per line: timestamp, level, target, message and fields at the top level.
    Json,
}

/// The logging flag of the long-running subcommands.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct LogArgs {
    /// Log format on stderr: text, or json (one object per line) for log collectors.
    #[arg(long, value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
}

/// The default filter: warnings, without zenoh's routing chatter. The router's broker
/// bookkeeping is off: when the access control denies a node's declarations (a certificate
/// of another role, issue 24), zenoh lets the node's undeclarations through to "be rejected
/// by the routing logic", which logs each as an ERROR ("Unknown id", "Unknown token",
/// "Unknown subscriber") — five unexplained errors per denied node, none of them a fault.
/// `PAMRC_LOG=warn,zenoh::net::routing::hat=error` shows them again.
const DEFAULT_FILTER: &str = "warn,zenoh::net::routing::hat=error,zenoh::net::routing::hat::broker=off";

/// Installs the global subscriber (once; later calls do nothing).
pub fn init(format: LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_env("PAMRC_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_FILTER));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    let _ = match format {
        LogFormat::Text => builder
            // Colours only on a terminal: a log file or a pipe gets plain text.
            .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
            .try_init(),
        LogFormat::Json => builder.json().flatten_event(true).with_ansi(false).try_init(),
    };
}
