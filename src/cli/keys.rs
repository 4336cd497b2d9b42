//! `pamrc keys`: API keys of a server's data directory (`add`, `list`, `revoke`), written
//! straight to its state store (the server, if running, picks changes up within a second).
//! `add` prints the key once: only its SHA-256 is stored.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use pamrc_server::{create_key, rfc3339, Role, StateStore as Store};

/// Arguments of `pamrc keys`.
#[derive(Debug, clap::Args)]
pub struct KeysArgs {
    #[command(subcommand)]
    command: KeysCommand,
    /// The server's data directory (where its state store is).
    #[arg(long, default_value = "pamrc-data", global = true)]
    data_dir: PathBuf,
}

#[derive(Debug, clap::Subcommand)]
enum KeysCommand {
    /// Creates a key for principal NAME and prints it (once).
    Add {
        /// The principal (owner of its sessions, grants and results): 1 to 64 of A-Z a-z 0-9 . _ @ -
        name: String,
        /// What the key may do.
        #[arg(long, value_enum)]
        role: RoleArg,
        /// Lifetime, e.g. 30d, 12h, 90m (default: never expires).
        #[arg(long, value_parser = parse_lifetime)]
        expires_in: Option<Duration>,
    },
    /// Lists every key: name, role, id, created, expires, last used, revoked.
    List,
    /// Revokes the key with this id, or every live key of the principal with this name.
    Revoke {
        /// A key id or a principal name.
        key: String,
    },
}

/// Roles on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum RoleArg {
    Observer,
    Operator,
    Admin,
}

impl From<RoleArg> for Role {
    fn from(r: RoleArg) -> Self {
        match r {
            RoleArg::Observer => Role::Observer,
            RoleArg::Operator => Role::Operator,
            RoleArg::Admin => Role::Admin,
        }
    }
}

fn parse_lifetime(text: &str) -> Result<Duration, String> {
    let d = humantime::parse_duration(text.trim())
        .map_err(|e| format!("'{text}' is not a lifetime such as 30d, 12h or 90m: {e}"))?;
    if d < Duration::from_secs(1) {
        return Err(format!("a key's lifetime must be at least 1 s, not {text}"));
    }
    Ok(d)
}

fn when(t: Option<i64>, none: &str) -> String {
    t.map_or_else(|| none.to_string(), rfc3339)
}

/// Runs `pamrc keys`.
pub fn run(args: KeysArgs) -> anyhow::Result<()> {
    let mut store = Store::open(&args.data_dir)
        .with_context(|| format!("opening the state store of {}", args.data_dir.display()))?;
    match args.command {
        KeysCommand::Add { name, role, expires_in } => {
            let (k, key) = create_key(&mut store, &name, role.into(), expires_in)?;
            eprintln!(
                "created key {} for `{}` with role {} (expires: {}); it is shown once, only its hash is stored:",
                k.id,
                k.name,
                k.role,
                when(k.expires_unix_s, "never")
            );
            super::print_stdout(&key)?;
        }
        KeysCommand::List => {
            let keys = store.keys()?;
            let mut lines = vec![format!(
                "{:<24} {:<9} {:<9} {:<21} {:<21} {:<21} {}",
                "NAME", "ROLE", "ID", "CREATED", "EXPIRES", "LAST USED", "REVOKED"
            )];
            for k in keys {
                lines.push(format!(
                    "{:<24} {:<9} {:<9} {:<21} {:<21} {:<21} {}",
                    k.name,
                    k.role,
                    k.id,
                    rfc3339(k.created_unix_s),
                    when(k.expires_unix_s, "never"),
                    when(k.last_used_unix_s, "never"),
                    when(k.revoked_unix_s, "-"),
                ));
            }
            super::print_stdout(&lines.join("\n"))?;
        }
        KeysCommand::Revoke { key } => {
            let revoked = store.revoke_keys(&key, pamrc_server::unix_now_s())?;
            for k in revoked {
                super::print_stdout(&format!("revoked key {} of `{}` ({})", k.id, k.name, k.role))?;
            }
        }
    }
    Ok(())
}
