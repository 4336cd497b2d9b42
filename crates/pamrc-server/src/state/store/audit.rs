//! The `audit` table: every mutating call (time, principal, method, target ids, outcome
//! code).
//!
//! A burst of identical calls (the same principal, key, method, targets and outcome, each
//! within [`COALESCE_WINDOW_MS`] of the previous one, as `StepRig` driven step by step is)
//! is one row with a `count` and its first and last time, so that a remote experiment's
//! hundred thousand steps do not write a hundred thousand rows; every call is still
//! counted.

use rusqlite::{params, OptionalExtension, Row};

use super::{Store, StoreResult};

/// Calls closer than this to the previous identical one of the same principal join its row.
pub const COALESCE_WINDOW_MS: i64 = 1000;
/// Most rows one query returns.
pub const MAX_AUDIT_ROWS: u32 = 10_000;
/// Rows a query returns when it does not say.
pub const DEFAULT_AUDIT_ROWS: u32 = 1000;

/// One call to record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AuditEntry {
    /// When it was made, Unix ms.
    pub time_unix_ms: i64,
    /// Who made it (`-` when unauthenticated).
    pub principal: String,
    /// With which key.
    pub key_id: Option<String>,
    /// The full gRPC method, e.g. `/pamrc.v1.Sessions/StopSession`.
    pub method: String,
    /// The ids it acted on (rigs, sessions, recordings, keys).
    pub targets: Vec<String>,
    /// The gRPC status code it ended with (0 = OK).
    pub code: i32,
}

/// A stored row.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AuditRow {
    /// Row id (increasing).
    pub id: i64,
    /// The call (for a coalesced burst: its first call).
    pub entry: AuditEntry,
    /// Time of the last call of the burst, Unix ms.
    pub last_unix_ms: i64,
    /// Calls in the burst.
    pub count: u64,
}

/// Which rows to read.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct AuditFilter {
    /// Only this principal.
    pub principal: Option<String>,
    /// Only calls at or after, Unix ms.
    pub since_unix_ms: Option<i64>,
    /// Only calls before, Unix ms.
    pub until_unix_ms: Option<i64>,
    /// Only calls that acted on this id.
    pub target: Option<String>,
    /// Only this method (full name or its last part, e.g. `StopSession`).
    pub method: Option<String>,
    /// The most recent this many (0: [`DEFAULT_AUDIT_ROWS`]; at most [`MAX_AUDIT_ROWS`]).
    pub limit: u32,
}

fn from_row(r: &Row<'_>) -> rusqlite::Result<AuditRow> {
    let targets: String = r.get(7)?;
    Ok(AuditRow {
        id: r.get(0)?,
        last_unix_ms: r.get(2)?,
        count: r.get::<_, i64>(3)? as u64,
        entry: AuditEntry {
            time_unix_ms: r.get(1)?,
            principal: r.get(4)?,
            key_id: r.get(5)?,
            method: r.get(6)?,
            targets: serde_json::from_str(&targets).unwrap_or_default(),
            code: r.get(8)?,
        },
    })
}

impl Store {
    /// Appends `entries` in one transaction (coalescing bursts).
    pub fn append_audit(&mut self, entries: &[AuditEntry]) -> StoreResult<()> {
        let file = self.file.clone();
        let e = |x| super::sqlite(&file, x);
        let tx = self.conn.transaction().map_err(e)?;
        for a in entries {
            let targets = serde_json::to_string(&a.targets).unwrap_or_else(|_| "[]".into());
            let last: Option<(i64, i64, Option<String>, String, String, i32)> = tx
                .query_row(
                    "SELECT id, last_unix_ms, key_id, method, targets, code FROM audit
                     WHERE principal = ?1 ORDER BY id DESC LIMIT 1",
                    [&a.principal],
                    |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?, r.get(5)?)),
                )
                .optional()
                .map_err(e)?;
            let joins = last.as_ref().is_some_and(|(_, last_ms, key, method, t, code)| {
                *key == a.key_id
                    && *method == a.method
                    && *t == targets
                    && *code == a.code
                    && (0..=COALESCE_WINDOW_MS).contains(&(a.time_unix_ms - last_ms))
            });
            match last {
                Some((id, ..)) if joins => {
                    tx.execute(
                        "UPDATE audit SET count = count + 1, last_unix_ms = ?2 WHERE id = ?1",
                        params![id, a.time_unix_ms],
                    )
                    .map_err(e)?;
                }
                _ => {
                    tx.execute(
                        "INSERT INTO audit (time_unix_ms, last_unix_ms, count, principal, key_id, method, targets, code)
                         VALUES (?1, ?1, 1, ?2, ?3, ?4, ?5, ?6)",
                        params![a.time_unix_ms, a.principal, a.key_id, a.method, targets, a.code],
                    )
                    .map_err(e)?;
                }
            }
        }
        tx.commit().map_err(e)
    }

    /// The most recent rows matching `f`, oldest first.
    pub fn audit(&self, f: &AuditFilter) -> StoreResult<Vec<AuditRow>> {
        let limit = match f.limit {
            0 => DEFAULT_AUDIT_ROWS,
            n => n.min(MAX_AUDIT_ROWS),
        };
        let method = f.method.as_ref().map(|m| {
            if m.starts_with('/') {
                m.clone()
            } else {
                format!("%/{m}")
            }
        });
        let mut st = self
            .conn
            .prepare(
                "SELECT * FROM (
                    SELECT id, time_unix_ms, last_unix_ms, count, principal, key_id, method, targets, code
                    FROM audit
                    WHERE (?1 IS NULL OR principal = ?1)
                      AND (?2 IS NULL OR last_unix_ms >= ?2)
                      AND (?3 IS NULL OR time_unix_ms < ?3)
                      AND (?4 IS NULL OR EXISTS (SELECT 1 FROM json_each(audit.targets) WHERE value = ?4))
                      AND (?5 IS NULL OR method LIKE ?5)
                    ORDER BY id DESC LIMIT ?6
                 ) ORDER BY id",
            )
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map(
                params![f.principal, f.since_unix_ms, f.until_unix_ms, f.target, method, limit],
                from_row,
            )
            .map_err(|e| self.err(e))?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(|e| self.err(e))?;
        Ok(rows)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn call(t: i64, who: &str, method: &str, target: &str, code: i32) -> AuditEntry {
        AuditEntry {
            time_unix_ms: t,
            principal: who.into(),
            key_id: Some(format!("{who}-key")),
            method: format!("/pamrc.v1.Rigs/{method}"),
            targets: vec![target.into()],
            code,
        }
    }

    #[test]
    fn bursts_coalesce_and_filters_select() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Store::open(dir.path()).unwrap();
        let mut batch: Vec<AuditEntry> = (0..100)
            .map(|i| call(1000 + i * 10, "alice", "StepRig", "sim-0", 0))
            .collect();
        // bob's calls in between do not split alice's burst
        batch.insert(50, call(1500, "bob", "StepRig", "sim-1", 0));
        s.append_audit(&batch).unwrap();
        // a refused call, a later burst (gap > window) and another target: rows of their own
        s.append_audit(&[
            call(2000, "alice", "StepRig", "sim-0", 7),
            call(5000, "alice", "StepRig", "sim-0", 0),
            call(5001, "alice", "SetLoad", "sim-0", 0),
            call(5002, "alice", "StepRig", "sim-1", 0),
        ])
        .unwrap();
        let all = s.audit(&AuditFilter::default()).unwrap();
        assert_eq!(all.len(), 6, "{all:#?}");
        assert_eq!(
            (all[0].count, all[0].entry.time_unix_ms, all[0].last_unix_ms),
            (100, 1000, 1990)
        );
        assert_eq!(all.iter().map(|r| r.count).sum::<u64>(), 105);

        let f = |p: Option<&str>, t: Option<&str>, m: Option<&str>, since: Option<i64>| AuditFilter {
            principal: p.map(Into::into),
            target: t.map(Into::into),
            method: m.map(Into::into),
            since_unix_ms: since,
            ..Default::default()
        };
        assert_eq!(s.audit(&f(Some("bob"), None, None, None)).unwrap().len(), 1);
        assert_eq!(s.audit(&f(None, Some("sim-1"), None, None)).unwrap().len(), 2);
        assert_eq!(s.audit(&f(None, None, Some("SetLoad"), None)).unwrap().len(), 1);
        assert_eq!(s.audit(&f(Some("alice"), None, None, Some(4000))).unwrap().len(), 3);
        let last = s
            .audit(&AuditFilter {
                limit: 2,
                ..Default::default()
            })
            .unwrap();
        assert_eq!(
            last.iter().map(|r| r.entry.time_unix_ms).collect::<Vec<_>>(),
            [5001, 5002]
        );
    }
}
