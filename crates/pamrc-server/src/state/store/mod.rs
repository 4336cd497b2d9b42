//! The server's state store: one SQLite database in the data directory
//! (`DATA/state.sqlite3`), the one place the server keeps state besides recordings: API
//! keys, the audit log, who may see which recording, the experiment queue.
//!
//! This module owns the connection and every SQL statement of the server; nothing outside
//! it writes SQL. SQLite is compiled in (rusqlite's `bundled`), opened in WAL mode with
//! `synchronous = FULL` (a commit is on disk before it returns, so a SIGKILL or a power cut
//! loses no committed row) and a [`BUSY_TIMEOUT`] (the CLI's `pamrc keys` may write while
//! the server runs).
//!
//! # Migrations
//!
//! [`MIGRATIONS`] is the schema's history, applied in order at open and recorded in
//! `PRAGMA user_version` (= the number of migrations applied). To change the schema, append
//! a [`Migration`]; never edit one that has shipped. A database from a newer pamrc (a
//! higher `user_version`) is refused rather than guessed at.
//!
//! # Layout
//!
//! - [`keys`]: the `keys` table (API keys: id, principal name, role, SHA-256 of the secret).
//! - [`audit`]: the `audit` table (every mutating call).
//! - [`visibility`]: the `recording_visibility` table (recordings shared with the lab).
//! - [`queue`]: the queue's tables (items, their numbered transitions, paused rigs).
//! - [`bookings`]: the `bookings` table (reservations of rigs and pools for a window).
//! - [`worker`]: the thread that owns the server's connection, and its async handle.

pub mod audit;
pub mod bookings;
pub mod keys;
pub mod queue;
pub mod visibility;
pub mod worker;

use std::path::{Path, PathBuf};
use std::time::Duration;

use rusqlite::Connection;
use thiserror::Error;

pub use worker::StoreHandle;

/// File name of the database inside the data directory.
pub const FILE_NAME: &str = "state.sqlite3";
/// How long a statement waits for another process's write lock before failing (the CLI's
/// `pamrc keys add` writes while the server runs; both hold the lock for milliseconds).
pub const BUSY_TIMEOUT: Duration = Duration::from_secs(5);

/// One step of the schema's history.
#[derive(Debug, Clone, Copy)]
pub struct Migration {
    /// What it does (for logs and errors).
    pub name: &'static str,
    /// The statements, run in one transaction.
    pub sql: &'static str,
}

/// The schema's history: `PRAGMA user_version` = how many have been applied. Append only.
pub const MIGRATIONS: &[Migration] = &[
    Migration {
        name: "keys, audit log, recording visibility",
        sql: "
        CREATE TABLE keys (
            id TEXT PRIMARY KEY NOT NULL,
            name TEXT NOT NULL,
            role TEXT NOT NULL CHECK (role IN ('observer', 'operator', 'admin')),
            hash BLOB NOT NULL CHECK (length(hash) = 32),
            created_unix_s INTEGER NOT NULL,
            expires_unix_s INTEGER,
            last_used_unix_s INTEGER,
            revoked_unix_s INTEGER
        );
        CREATE INDEX keys_by_name ON keys (name);
        CREATE TABLE audit (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            time_unix_ms INTEGER NOT NULL,
            last_unix_ms INTEGER NOT NULL,
            count INTEGER NOT NULL DEFAULT 1,
            principal TEXT NOT NULL,
            key_id TEXT,
            method TEXT NOT NULL,
            targets TEXT NOT NULL DEFAULT '[]',
            code INTEGER NOT NULL
        );
        CREATE INDEX audit_by_time ON audit (time_unix_ms);
        CREATE INDEX audit_by_principal ON audit (principal, time_unix_ms);
        CREATE TABLE recording_visibility (
            recording_id TEXT PRIMARY KEY NOT NULL,
            visibility TEXT NOT NULL CHECK (visibility IN ('private', 'lab')),
            set_by TEXT NOT NULL,
            set_unix_s INTEGER NOT NULL
        );
    ",
    },
    Migration {
        name: "the experiment queue: items, their transitions, paused rigs",
        sql: "
        CREATE TABLE queue_items (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            owner TEXT NOT NULL,
            rigs TEXT NOT NULL,
            label TEXT NOT NULL,
            state TEXT NOT NULL CHECK (state IN ('queued', 'running', 'done', 'failed', 'cancelled', 'interrupted')),
            order_key INTEGER NOT NULL,
            protocol BLOB NOT NULL,
            total_steps INTEGER NOT NULL,
            submitted_unix_ms INTEGER NOT NULL,
            started_unix_ms INTEGER,
            finished_unix_ms INTEGER,
            session_id TEXT,
            recording_id TEXT,
            results BLOB,
            error TEXT NOT NULL DEFAULT '',
            cancelled_by TEXT NOT NULL DEFAULT ''
        );
        CREATE INDEX queue_items_by_state ON queue_items (state, order_key);
        CREATE INDEX queue_items_by_owner ON queue_items (owner, state);
        CREATE TABLE queue_transitions (
            seq INTEGER PRIMARY KEY AUTOINCREMENT,
            item_id INTEGER NOT NULL REFERENCES queue_items (id),
            from_state TEXT,
            to_state TEXT NOT NULL,
            time_unix_ms INTEGER NOT NULL,
            reason TEXT NOT NULL DEFAULT ''
        );
        CREATE TABLE queue_paused (
            rig_id TEXT PRIMARY KEY NOT NULL,
            paused_by TEXT NOT NULL,
            reason TEXT NOT NULL,
            paused_unix_ms INTEGER NOT NULL
        );
    ",
    },
    Migration {
        name: "rig pools and bookings: an item's rigs as submitted, the bookings",
        sql: "
        ALTER TABLE queue_items ADD COLUMN requested TEXT NOT NULL DEFAULT '';
        CREATE TABLE bookings (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            principal TEXT NOT NULL,
            target TEXT NOT NULL,
            rigs TEXT NOT NULL,
            start_unix_ms INTEGER NOT NULL,
            end_unix_ms INTEGER NOT NULL CHECK (end_unix_ms > start_unix_ms),
            state TEXT NOT NULL CHECK (state IN ('pending', 'approved', 'cancelled', 'rejected')),
            note TEXT NOT NULL DEFAULT '',
            created_unix_ms INTEGER NOT NULL,
            decided_by TEXT NOT NULL DEFAULT '',
            reason TEXT NOT NULL DEFAULT ''
        );
        CREATE INDEX bookings_by_end ON bookings (end_unix_ms);
    ",
    },
];

/// Errors of the state store.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum StoreError {
    /// SQLite failed (disk, lock timeout, corruption).
    #[error("state store {file}: {source}")]
    Sqlite {
        /// The database file, relative to the data directory.
        file: String,
        /// SQLite's error.
        source: rusqlite::Error,
    },
    /// The database was written by a newer pamrc.
    #[error("state store {file} has schema version {found}, this pamrc knows up to {known}: use the pamrc that wrote it, or a newer one")]
    Newer {
        /// The database file.
        file: String,
        /// Its `user_version`.
        found: u32,
        /// [`MIGRATIONS`]`.len()`.
        known: u32,
    },
    /// A request the store refuses (bad name, unknown key); the message says what to fix.
    #[error("{0}")]
    Invalid(String),
    /// Nothing matched.
    #[error("{0}")]
    NotFound(String),
    /// The store's worker thread is gone (the server is shutting down).
    #[error("the state store is closed")]
    Closed,
}

/// Result of the store.
pub type StoreResult<T> = Result<T, StoreError>;

/// An open state store (one connection).
pub struct Store {
    conn: Connection,
    file: String,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store").field("file", &self.file).finish()
    }
}

/// The database file of `data_dir`.
pub fn path_in(data_dir: &Path) -> PathBuf {
    data_dir.join(FILE_NAME)
}

impl Store {
    /// Opens (creating it and the directory if needed) the store of `data_dir` and brings
    /// its schema up to date.
    pub fn open(data_dir: &Path) -> StoreResult<Self> {
        std::fs::create_dir_all(data_dir)
            .map_err(|e| StoreError::Invalid(format!("cannot create the data directory: {e}")))?;
        let conn = Connection::open(path_in(data_dir)).map_err(|e| sqlite(FILE_NAME, e))?;
        let mut store = Self {
            conn,
            file: FILE_NAME.to_string(),
        };
        store.configure()?;
        store.migrate()?;
        Ok(store)
    }

    fn err(&self, e: rusqlite::Error) -> StoreError {
        sqlite(&self.file, e)
    }

    fn configure(&mut self) -> StoreResult<()> {
        self.conn.busy_timeout(BUSY_TIMEOUT).map_err(|e| self.err(e))?;
        let mode: String = self
            .conn
            .query_row("PRAGMA journal_mode = WAL", [], |r| r.get(0))
            .map_err(|e| self.err(e))?;
        if !mode.eq_ignore_ascii_case("wal") {
            return Err(StoreError::Invalid(format!(
                "state store {}: the file system refused WAL mode (journal mode is {mode}); put the data directory on a local disk",
                self.file
            )));
        }
        self.conn
            .execute_batch("PRAGMA synchronous = FULL; PRAGMA foreign_keys = ON;")
            .map_err(|e| self.err(e))
    }

    /// The schema version (`PRAGMA user_version`).
    pub fn schema_version(&self) -> StoreResult<u32> {
        self.conn
            .query_row("PRAGMA user_version", [], |r| r.get(0))
            .map_err(|e| self.err(e))
    }

    fn migrate(&mut self) -> StoreResult<()> {
        let known = MIGRATIONS.len() as u32;
        let found = self.schema_version()?;
        if found > known {
            return Err(StoreError::Newer {
                file: self.file.clone(),
                found,
                known,
            });
        }
        for (i, m) in MIGRATIONS.iter().enumerate().skip(found as usize) {
            let version = i as u32 + 1;
            let file = self.file.clone();
            let tx = self.conn.transaction().map_err(|e| sqlite(&file, e))?;
            tx.execute_batch(m.sql).map_err(|e| sqlite(&file, e))?;
            // PRAGMA takes no parameters; the value is our own integer.
            tx.execute_batch(&format!("PRAGMA user_version = {version}"))
                .map_err(|e| sqlite(&file, e))?;
            tx.commit().map_err(|e| sqlite(&file, e))?;
            tracing::info!(version, migration = m.name, "state store migrated");
        }
        Ok(())
    }

    /// A number that changes whenever another connection (another process) commits: the
    /// server polls it to pick up `pamrc keys` run beside it.
    pub fn data_version(&self) -> StoreResult<u64> {
        self.conn
            .query_row("PRAGMA data_version", [], |r| r.get::<_, i64>(0))
            .map(|v| v as u64)
            .map_err(|e| self.err(e))
    }

    /// `PRAGMA integrity_check` is `ok`.
    pub fn integrity_ok(&self) -> StoreResult<bool> {
        let r: String = self
            .conn
            .query_row("PRAGMA integrity_check", [], |r| r.get(0))
            .map_err(|e| self.err(e))?;
        Ok(r == "ok")
    }
}

fn sqlite(file: &str, source: rusqlite::Error) -> StoreError {
    StoreError::Sqlite {
        file: file.to_string(),
        source,
    }
}

impl From<StoreError> for crate::base::ApiError {
    fn from(e: StoreError) -> Self {
        use crate::base::ApiError;
        match e {
            StoreError::Invalid(m) => ApiError::InvalidArgument(m),
            StoreError::NotFound(m) => ApiError::NotFound(m),
            StoreError::Closed => {
                ApiError::Unavailable("the state store is closed: the server is shutting down".into())
            }
            // SQLite and the OS name the database's path: a client sees it from the data
            // directory on.
            other => ApiError::Internal(crate::base::redact::scrub_paths(&other.to_string())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_new_store_is_migrated_to_the_last_version_and_reopens_unchanged() {
        let dir = tempfile::tempdir().unwrap();
        let s = Store::open(dir.path()).unwrap();
        assert_eq!(s.schema_version().unwrap(), MIGRATIONS.len() as u32);
        assert!(s.integrity_ok().unwrap());
        drop(s);
        let s = Store::open(dir.path()).unwrap();
        assert_eq!(s.schema_version().unwrap(), MIGRATIONS.len() as u32);
    }

    #[test]
    fn a_store_from_a_newer_pamrc_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let s = Store::open(dir.path()).unwrap();
        s.conn.execute_batch("PRAGMA user_version = 99").unwrap();
        drop(s);
        let e = Store::open(dir.path()).unwrap_err();
        assert!(matches!(e, StoreError::Newer { found: 99, .. }), "{e}");
        assert!(e.to_string().contains("schema version 99"), "{e}");
    }
}
