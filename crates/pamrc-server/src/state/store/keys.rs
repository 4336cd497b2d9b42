//! The `keys` table: one row per API key. Only the SHA-256 of a key is stored, never the
//! key; the `id` (the key's public 8-character part) finds the row.

use rusqlite::{params, OptionalExtension, Row};

use super::{Store, StoreError, StoreResult};
use crate::base::{Principal, Role};

/// A key as stored.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyRecord {
    /// The public lookup id (8 characters, part of the key).
    pub id: String,
    /// The principal the key authenticates.
    pub name: String,
    /// What the key may do.
    pub role: Role,
    /// SHA-256 of the whole key.
    pub hash: [u8; 32],
    /// Unix time of creation, s.
    pub created_unix_s: i64,
    /// Unix time it stops working, s (`None`: never).
    pub expires_unix_s: Option<i64>,
    /// Unix time of its last use the server recorded, s (flushed every few seconds).
    pub last_used_unix_s: Option<i64>,
    /// Unix time it was revoked, s.
    pub revoked_unix_s: Option<i64>,
}

impl KeyRecord {
    /// The principal the key authenticates.
    pub fn principal(&self) -> Principal {
        Principal::of_key(&self.name, self.role, &self.id, self.expires_unix_s)
    }

    /// Whether the key authenticates at `now_unix_s`.
    pub fn live_at(&self, now_unix_s: i64) -> bool {
        self.revoked_unix_s.is_none() && self.expires_unix_s.is_none_or(|e| now_unix_s < e)
    }
}

const COLUMNS: &str = "id, name, role, hash, created_unix_s, expires_unix_s, last_used_unix_s, revoked_unix_s";

fn from_row(r: &Row<'_>) -> rusqlite::Result<KeyRecord> {
    let role: String = r.get(2)?;
    let hash: Vec<u8> = r.get(3)?;
    let bad = |what: String| rusqlite::Error::FromSqlConversionFailure(0, rusqlite::types::Type::Text, what.into());
    Ok(KeyRecord {
        id: r.get(0)?,
        name: r.get(1)?,
        role: Role::parse(&role).ok_or_else(|| bad(format!("unknown role `{role}`")))?,
        hash: hash
            .try_into()
            .map_err(|h: Vec<u8>| bad(format!("a key hash of {} bytes", h.len())))?,
        created_unix_s: r.get(4)?,
        expires_unix_s: r.get(5)?,
        last_used_unix_s: r.get(6)?,
        revoked_unix_s: r.get(7)?,
    })
}

impl Store {
    /// Adds a key; fails if its id is taken (the caller draws another).
    pub fn insert_key(&mut self, k: &KeyRecord) -> StoreResult<()> {
        let taken: Option<String> = self
            .conn
            .query_row("SELECT id FROM keys WHERE id = ?1", [&k.id], |r| r.get(0))
            .optional()
            .map_err(|e| self.err(e))?;
        if taken.is_some() {
            return Err(StoreError::Invalid(format!("key id {} is taken", k.id)));
        }
        self.conn
            .execute(
                &format!("INSERT INTO keys ({COLUMNS}) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)"),
                params![
                    k.id,
                    k.name,
                    k.role.as_str(),
                    &k.hash[..],
                    k.created_unix_s,
                    k.expires_unix_s,
                    k.last_used_unix_s,
                    k.revoked_unix_s
                ],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// Every key, oldest first.
    pub fn keys(&self) -> StoreResult<Vec<KeyRecord>> {
        let mut st = self
            .conn
            .prepare(&format!("SELECT {COLUMNS} FROM keys ORDER BY created_unix_s, id"))
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map([], from_row)
            .map_err(|e| self.err(e))?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(|e| self.err(e))?;
        Ok(rows)
    }

    /// Whether any key was ever created (revoked ones count: a server that had keys never
    /// falls back to single-user mode).
    pub fn has_keys(&self) -> StoreResult<bool> {
        self.conn
            .query_row("SELECT EXISTS (SELECT 1 FROM keys)", [], |r| r.get(0))
            .map_err(|e| self.err(e))
    }

    /// Revokes the key with id `which`, or else every live key of the principal named
    /// `which`; returns the keys revoked now.
    pub fn revoke_keys(&mut self, which: &str, now_unix_s: i64) -> StoreResult<Vec<KeyRecord>> {
        let all = self.keys()?;
        let by_id: Vec<&KeyRecord> = all.iter().filter(|k| k.id == which).collect();
        let matched: Vec<&KeyRecord> = if by_id.is_empty() {
            all.iter().filter(|k| k.name == which).collect()
        } else {
            by_id
        };
        if matched.is_empty() {
            return Err(StoreError::NotFound(format!(
                "no key with id or name `{which}`; `pamrc keys list` (Admin.ListKeys) shows them"
            )));
        }
        let live: Vec<&KeyRecord> = matched.into_iter().filter(|k| k.revoked_unix_s.is_none()).collect();
        if live.is_empty() {
            return Err(StoreError::Invalid(format!(
                "every key matching `{which}` is revoked already"
            )));
        }
        let file = self.file.clone();
        let tx = self.conn.transaction().map_err(|e| super::sqlite(&file, e))?;
        let mut out = Vec::with_capacity(live.len());
        for k in live {
            tx.execute(
                "UPDATE keys SET revoked_unix_s = ?2 WHERE id = ?1 AND revoked_unix_s IS NULL",
                params![k.id, now_unix_s],
            )
            .map_err(|e| super::sqlite(&file, e))?;
            out.push(KeyRecord {
                revoked_unix_s: Some(now_unix_s),
                ..k.clone()
            });
        }
        tx.commit().map_err(|e| super::sqlite(&file, e))?;
        Ok(out)
    }

    /// Records the last use of keys (id, unix s); only ever moves the time forward.
    pub fn touch_keys(&mut self, uses: &[(String, i64)]) -> StoreResult<()> {
        let file = self.file.clone();
        let tx = self.conn.transaction().map_err(|e| super::sqlite(&file, e))?;
        for (id, at) in uses {
            tx.execute(
                "UPDATE keys SET last_used_unix_s = ?2 WHERE id = ?1 AND (last_used_unix_s IS NULL OR last_used_unix_s < ?2)",
                params![id, at],
            )
            .map_err(|e| super::sqlite(&file, e))?;
        }
        tx.commit().map_err(|e| super::sqlite(&file, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(id: &str, name: &str, role: Role) -> KeyRecord {
        KeyRecord {
            id: id.into(),
            name: name.into(),
            role,
            hash: [7; 32],
            created_unix_s: 100,
            expires_unix_s: None,
            last_used_unix_s: None,
            revoked_unix_s: None,
        }
    }

    #[test]
    fn keys_are_added_listed_revoked_by_id_or_name_and_touched() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Store::open(dir.path()).unwrap();
        assert!(!s.has_keys().unwrap());
        s.insert_key(&key("aaaaaaaa", "alice", Role::Operator)).unwrap();
        s.insert_key(&key("bbbbbbbb", "alice", Role::Observer)).unwrap();
        s.insert_key(&key("cccccccc", "bob", Role::Admin)).unwrap();
        assert!(matches!(
            s.insert_key(&key("cccccccc", "eve", Role::Admin)),
            Err(StoreError::Invalid(_))
        ));
        assert!(s.has_keys().unwrap());
        assert_eq!(s.keys().unwrap().len(), 3);

        let r = s.revoke_keys("bbbbbbbb", 200).unwrap();
        assert_eq!(r.len(), 1);
        let r = s.revoke_keys("alice", 300).unwrap();
        assert_eq!(r.iter().map(|k| k.id.as_str()).collect::<Vec<_>>(), ["aaaaaaaa"]);
        assert!(matches!(s.revoke_keys("alice", 400), Err(StoreError::Invalid(_))));
        assert!(matches!(s.revoke_keys("nobody", 400), Err(StoreError::NotFound(_))));

        s.touch_keys(&[("cccccccc".into(), 500)]).unwrap();
        s.touch_keys(&[("cccccccc".into(), 450)]).unwrap();
        let keys = s.keys().unwrap();
        let bob = keys.iter().find(|k| k.name == "bob").unwrap();
        assert_eq!(bob.last_used_unix_s, Some(500));
        assert!(bob.live_at(1000));
        let a = keys.iter().find(|k| k.id == "aaaaaaaa").unwrap();
        assert_eq!(a.revoked_unix_s, Some(300));
        assert!(!a.live_at(1000));
    }
}
