//! The `recording_visibility` table: recordings their owner shared with the lab. A
//! recording without a row is private to its owner (the manifest names the owner).

use std::collections::HashMap;

use rusqlite::params;

use super::{Store, StoreResult};
use crate::base::Visibility;

impl Store {
    /// Sets who may see recording `id`.
    pub fn set_recording_visibility(&mut self, id: &str, v: Visibility, by: &str, now_unix_s: i64) -> StoreResult<()> {
        self.conn
            .execute(
                "INSERT INTO recording_visibility (recording_id, visibility, set_by, set_unix_s) VALUES (?1, ?2, ?3, ?4)
                 ON CONFLICT (recording_id) DO UPDATE SET visibility = ?2, set_by = ?3, set_unix_s = ?4",
                params![id, v.as_str(), by, now_unix_s],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// Every recording's visibility that was set.
    pub fn recording_visibilities(&self) -> StoreResult<HashMap<String, Visibility>> {
        let mut st = self
            .conn
            .prepare("SELECT recording_id, visibility FROM recording_visibility")
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, String>(1)?)))
            .map_err(|e| self.err(e))?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(|e| self.err(e))?;
        Ok(rows
            .into_iter()
            .filter_map(|(id, v)| Visibility::parse(&v).map(|v| (id, v)))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn visibility_is_set_and_changed() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Store::open(dir.path()).unwrap();
        assert!(s.recording_visibilities().unwrap().is_empty());
        s.set_recording_visibility("s1-1", Visibility::Lab, "alice", 1).unwrap();
        s.set_recording_visibility("s1-1", Visibility::Private, "alice", 2)
            .unwrap();
        s.set_recording_visibility("s2-1", Visibility::Lab, "bob", 3).unwrap();
        let v = s.recording_visibilities().unwrap();
        assert_eq!(v.get("s1-1"), Some(&Visibility::Private));
        assert_eq!(v.get("s2-1"), Some(&Visibility::Lab));
    }
}
