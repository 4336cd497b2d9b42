//! `pamrc audit`: the audit log of a server's data directory (every mutating call), read
//! from its state store.

use std::path::PathBuf;
use std::time::SystemTime;

use anyhow::Context;
use pamrc_server::{code_name, AuditFilter, StateStore as Store};

/// Arguments of `pamrc audit`.
#[derive(Debug, clap::Args)]
pub struct AuditArgs {
    /// The server's data directory.
    #[arg(long, default_value = "pamrc-data")]
    data_dir: PathBuf,
    /// Only calls of this principal.
    #[arg(long)]
    principal: Option<String>,
    /// Only calls acting on this id (rig, session, recording, key).
    #[arg(long)]
    target: Option<String>,
    /// Only this method (e.g. StopSession).
    #[arg(long)]
    method: Option<String>,
    /// Only calls at or after this time (RFC 3339, e.g. 2026-01-31T12:00:00Z).
    #[arg(long, value_parser = parse_time)]
    since: Option<i64>,
    /// Only calls before this time (RFC 3339).
    #[arg(long, value_parser = parse_time)]
    until: Option<i64>,
    /// The most recent this many rows (at most 10000).
    #[arg(long, default_value_t = 1000)]
    limit: u32,
}

fn parse_time(text: &str) -> Result<i64, String> {
    let t = humantime::parse_rfc3339_weak(text.trim())
        .map_err(|e| format!("'{text}' is not an RFC 3339 time such as 2026-01-31T12:00:00Z: {e}"))?;
    t.duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .map_err(|_| format!("{text} is before 1970"))
}

fn ms(t: i64) -> String {
    let st = SystemTime::UNIX_EPOCH + std::time::Duration::from_millis(u64::try_from(t).unwrap_or(0));
    humantime::format_rfc3339_millis(st).to_string()
}

/// Runs `pamrc audit`.
pub fn run(args: AuditArgs) -> anyhow::Result<()> {
    let store = Store::open(&args.data_dir)
        .with_context(|| format!("opening the state store of {}", args.data_dir.display()))?;
    let rows = store.audit(&AuditFilter {
        principal: args.principal,
        since_unix_ms: args.since,
        until_unix_ms: args.until,
        target: args.target,
        method: args.method,
        limit: args.limit,
    })?;
    let mut lines = vec![format!(
        "{:<24} {:<20} {:<9} {:<40} {:<20} {:>6}  {}",
        "TIME", "PRINCIPAL", "KEY", "METHOD", "OUTCOME", "COUNT", "TARGETS"
    )];
    for r in rows {
        let e = &r.entry;
        lines.push(format!(
            "{:<24} {:<20} {:<9} {:<40} {:<20} {:>6}  {}",
            ms(e.time_unix_ms),
            e.principal,
            e.key_id.as_deref().unwrap_or("-"),
            e.method,
            code_name(e.code),
            r.count,
            e.targets.join(" ")
        ));
    }
    super::print_stdout(&lines.join("\n"))
}
