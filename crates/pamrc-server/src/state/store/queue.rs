//! The queue's tables: `queue_items` (one row per item: owner, rigs, state, its place in
//! the order, the protocol as protobuf bytes, results), `queue_transitions` (every change
//! of an item's state, numbered: what `Queue.Watch` replays) and `queue_paused` (rigs an
//! admin paused).
//!
//! Every change of an item's state is one transaction that updates the item and appends
//! its transition, so the two never disagree, even after a SIGKILL.

use rusqlite::{params, OptionalExtension, Row, Transaction};

use super::{Store, StoreError, StoreResult};
use crate::base::ItemState;

/// Columns of an item row, without the protocol (List never reads it).
const ITEM_COLUMNS: &str = "id, owner, rigs, label, state, order_key, total_steps, submitted_unix_ms, \
     started_unix_ms, finished_unix_ms, session_id, recording_id, results, error, cancelled_by, requested";

/// Most rows one page of finished items or transitions returns.
pub const MAX_PAGE: u32 = 1000;

/// An item as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct ItemRow {
    /// Item number (`q<id>`).
    pub id: i64,
    /// The submitting principal.
    pub owner: String,
    /// Its rigs, in state order: as submitted while queued, the rigs it runs or ran on once
    /// started (a `pool:NAME` entry becomes a member of the pool).
    pub rigs: Vec<String>,
    /// Its rigs as submitted (with `pool:NAME` entries).
    pub requested: Vec<String>,
    /// Its label.
    pub label: String,
    /// Its state.
    pub state: ItemState,
    /// Its place in the queue's order (lower first).
    pub order_key: i64,
    /// Steps of its protocol.
    pub total_steps: u64,
    /// Unix ms.
    pub submitted_unix_ms: i64,
    /// Unix ms.
    pub started_unix_ms: Option<i64>,
    /// Unix ms.
    pub finished_unix_ms: Option<i64>,
    /// Its session (while or after it ran).
    pub session_id: String,
    /// Its recording.
    pub recording_id: String,
    /// Encoded phase results (the queue module's format).
    pub results: Vec<u8>,
    /// Why it failed, was cancelled or interrupted.
    pub error: String,
    /// Who cancelled it.
    pub cancelled_by: String,
}

/// An item to insert.
#[derive(Debug, Clone, PartialEq)]
pub struct NewItem {
    /// The submitting principal.
    pub owner: String,
    /// Its rigs.
    pub rigs: Vec<String>,
    /// Its label.
    pub label: String,
    /// The protocol, protobuf bytes.
    pub protocol: Vec<u8>,
    /// Steps of the protocol.
    pub total_steps: u64,
}

/// A stored transition.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TransitionRow {
    /// Its number (increasing).
    pub seq: i64,
    /// The item.
    pub item_id: i64,
    /// State before (none: submitted).
    pub from: Option<ItemState>,
    /// State after.
    pub to: ItemState,
    /// Unix ms.
    pub time_unix_ms: i64,
    /// Why.
    pub reason: String,
}

/// What a transition changes besides the state.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ItemChange {
    /// Sets `started_unix_ms`.
    pub started_unix_ms: Option<i64>,
    /// Sets `finished_unix_ms`.
    pub finished_unix_ms: Option<i64>,
    /// Sets the session and recording ids.
    pub session: Option<(String, String)>,
    /// Sets the results.
    pub results: Option<Vec<u8>>,
    /// Sets the error.
    pub error: Option<String>,
    /// Sets who cancelled.
    pub cancelled_by: Option<String>,
    /// Sets the rigs (those a pool item was given when it started; its requested rigs when
    /// it waits again).
    pub rigs: Option<Vec<String>>,
}

/// A paused rig.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PausedRow {
    /// The rig.
    pub rig_id: String,
    /// Who paused it.
    pub paused_by: String,
    /// Why.
    pub reason: String,
}

/// Which finished items to list.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FinishedFilter {
    /// Only these states (empty: every finished state).
    pub states: Vec<ItemState>,
    /// Only items on this rig.
    pub rig_id: Option<String>,
    /// Only items of this owner.
    pub owner: Option<String>,
    /// Only items older than this id.
    pub before_id: Option<i64>,
    /// At most this many (capped at [`MAX_PAGE`]).
    pub limit: u32,
}

fn item_from_row(r: &Row<'_>) -> rusqlite::Result<ItemRow> {
    let rigs: String = r.get(2)?;
    let state: String = r.get(4)?;
    Ok(ItemRow {
        id: r.get(0)?,
        owner: r.get(1)?,
        rigs: serde_json::from_str(&rigs).unwrap_or_default(),
        label: r.get(3)?,
        state: ItemState::parse(&state).unwrap_or(ItemState::Failed),
        order_key: r.get(5)?,
        total_steps: r.get::<_, i64>(6)? as u64,
        submitted_unix_ms: r.get(7)?,
        started_unix_ms: r.get(8)?,
        finished_unix_ms: r.get(9)?,
        session_id: r.get::<_, Option<String>>(10)?.unwrap_or_default(),
        recording_id: r.get::<_, Option<String>>(11)?.unwrap_or_default(),
        results: r.get::<_, Option<Vec<u8>>>(12)?.unwrap_or_default(),
        error: r.get(13)?,
        cancelled_by: r.get(14)?,
        requested: {
            let requested: String = r.get(15)?;
            if requested.is_empty() {
                serde_json::from_str(&rigs).unwrap_or_default()
            } else {
                serde_json::from_str(&requested).unwrap_or_default()
            }
        },
    })
}

fn transition_from_row(r: &Row<'_>) -> rusqlite::Result<TransitionRow> {
    let from: Option<String> = r.get(2)?;
    let to: String = r.get(3)?;
    Ok(TransitionRow {
        seq: r.get(0)?,
        item_id: r.get(1)?,
        from: from.as_deref().and_then(ItemState::parse),
        to: ItemState::parse(&to).unwrap_or(ItemState::Failed),
        time_unix_ms: r.get(4)?,
        reason: r.get(5)?,
    })
}

fn append_transition(
    tx: &Transaction<'_>,
    item_id: i64,
    from: Option<ItemState>,
    to: ItemState,
    now_unix_ms: i64,
    reason: &str,
) -> rusqlite::Result<TransitionRow> {
    tx.execute(
        "INSERT INTO queue_transitions (item_id, from_state, to_state, time_unix_ms, reason) VALUES (?1, ?2, ?3, ?4, ?5)",
        params![item_id, from.map(ItemState::as_str), to.as_str(), now_unix_ms, reason],
    )?;
    Ok(TransitionRow {
        seq: tx.last_insert_rowid(),
        item_id,
        from,
        to,
        time_unix_ms: now_unix_ms,
        reason: reason.to_string(),
    })
}

fn get_item(conn: &rusqlite::Connection, id: i64) -> rusqlite::Result<Option<ItemRow>> {
    conn.query_row(
        &format!("SELECT {ITEM_COLUMNS} FROM queue_items WHERE id = ?1"),
        [id],
        item_from_row,
    )
    .optional()
}

impl Store {
    /// Inserts a queued item at the end of the order, with its submission transition.
    pub fn queue_insert(&mut self, item: &NewItem, now_unix_ms: i64) -> StoreResult<(ItemRow, TransitionRow)> {
        let file = self.file.clone();
        let run = |tx: &Transaction<'_>| -> rusqlite::Result<(ItemRow, TransitionRow)> {
            let order: i64 = tx.query_row("SELECT COALESCE(MAX(order_key), 0) + 1 FROM queue_items", [], |r| {
                r.get(0)
            })?;
            let rigs = serde_json::to_string(&item.rigs).unwrap_or_else(|_| "[]".into());
            tx.execute(
                "INSERT INTO queue_items (owner, rigs, label, state, order_key, protocol, total_steps, submitted_unix_ms, requested)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?2)",
                params![
                    item.owner,
                    rigs,
                    item.label,
                    ItemState::Queued.as_str(),
                    order,
                    item.protocol,
                    item.total_steps as i64,
                    now_unix_ms
                ],
            )?;
            let id = tx.last_insert_rowid();
            let t = append_transition(tx, id, None, ItemState::Queued, now_unix_ms, "submitted")?;
            let row = get_item(tx, id)?.ok_or(rusqlite::Error::QueryReturnedNoRows)?;
            Ok((row, t))
        };
        let tx = self.conn.transaction().map_err(|e| super::sqlite(&file, e))?;
        let out = run(&tx).map_err(|e| super::sqlite(&file, e))?;
        tx.commit().map_err(|e| super::sqlite(&file, e))?;
        Ok(out)
    }

    /// Moves item `id` to state `to` (from whatever it is; `expect` refuses any other
    /// current state), applies `change`, and appends the transition; one transaction.
    pub fn queue_transition(
        &mut self,
        id: i64,
        expect: &[ItemState],
        to: ItemState,
        change: &ItemChange,
        reason: &str,
        now_unix_ms: i64,
    ) -> StoreResult<(ItemRow, TransitionRow)> {
        let file = self.file.clone();
        let tx = self.conn.transaction().map_err(|e| super::sqlite(&file, e))?;
        let current = get_item(&tx, id)
            .map_err(|e| super::sqlite(&file, e))?
            .ok_or_else(|| StoreError::NotFound(format!("no queue item q{id}")))?;
        if !expect.contains(&current.state) {
            return Err(StoreError::Invalid(format!(
                "queue item q{id} is {}, not {}",
                current.state.as_str(),
                expect.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(" or ")
            )));
        }
        let run = |tx: &Transaction<'_>| -> rusqlite::Result<(ItemRow, TransitionRow)> {
            tx.execute(
                "UPDATE queue_items SET state = ?2,
                    started_unix_ms = COALESCE(?3, started_unix_ms),
                    finished_unix_ms = COALESCE(?4, finished_unix_ms),
                    session_id = COALESCE(?5, session_id),
                    recording_id = COALESCE(?6, recording_id),
                    results = COALESCE(?7, results),
                    error = COALESCE(?8, error),
                    cancelled_by = COALESCE(?9, cancelled_by),
                    rigs = COALESCE(?10, rigs)
                 WHERE id = ?1",
                params![
                    id,
                    to.as_str(),
                    change.started_unix_ms,
                    change.finished_unix_ms,
                    change.session.as_ref().map(|s| s.0.as_str()),
                    change.session.as_ref().map(|s| s.1.as_str()),
                    change.results,
                    change.error,
                    change.cancelled_by,
                    change
                        .rigs
                        .as_ref()
                        .map(|r| serde_json::to_string(r).unwrap_or_else(|_| "[]".into()))
                ],
            )?;
            let t = append_transition(tx, id, Some(current.state), to, now_unix_ms, reason)?;
            let row = get_item(tx, id)?.ok_or(rusqlite::Error::QueryReturnedNoRows)?;
            Ok((row, t))
        };
        let out = run(&tx).map_err(|e| super::sqlite(&file, e))?;
        tx.commit().map_err(|e| super::sqlite(&file, e))?;
        Ok(out)
    }

    /// Records the session and recording of a running item (no state change).
    pub fn queue_set_session(&mut self, id: i64, session_id: &str, recording_id: &str) -> StoreResult<()> {
        self.conn
            .execute(
                "UPDATE queue_items SET session_id = ?2, recording_id = ?3 WHERE id = ?1",
                params![id, session_id, recording_id],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// Gives the items `ids` the order keys 1, 2, … in that order (one transaction).
    pub fn queue_reorder(&mut self, ids: &[i64]) -> StoreResult<()> {
        let file = self.file.clone();
        let tx = self.conn.transaction().map_err(|e| super::sqlite(&file, e))?;
        // Past every existing key first, so that no two items ever share one mid-way.
        let base: i64 = tx
            .query_row("SELECT COALESCE(MAX(order_key), 0) FROM queue_items", [], |r| r.get(0))
            .map_err(|e| super::sqlite(&file, e))?;
        for (i, id) in ids.iter().enumerate() {
            tx.execute(
                "UPDATE queue_items SET order_key = ?2 WHERE id = ?1",
                params![id, base + 1 + i as i64],
            )
            .map_err(|e| super::sqlite(&file, e))?;
        }
        tx.commit().map_err(|e| super::sqlite(&file, e))
    }

    /// Queued and running items, in queue order.
    pub fn queue_active(&self) -> StoreResult<Vec<ItemRow>> {
        let mut st = self
            .conn
            .prepare(&format!(
                "SELECT {ITEM_COLUMNS} FROM queue_items WHERE state IN ('queued', 'running') ORDER BY order_key"
            ))
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map([], item_from_row)
            .map_err(|e| self.err(e))?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(|e| self.err(e))?;
        Ok(rows)
    }

    /// Item `id` and its protocol bytes.
    pub fn queue_get(&self, id: i64) -> StoreResult<Option<(ItemRow, Vec<u8>)>> {
        let item = get_item(&self.conn, id).map_err(|e| self.err(e))?;
        let Some(item) = item else { return Ok(None) };
        let protocol: Vec<u8> = self
            .conn
            .query_row("SELECT protocol FROM queue_items WHERE id = ?1", [id], |r| r.get(0))
            .map_err(|e| self.err(e))?;
        Ok(Some((item, protocol)))
    }

    /// Finished items (done, failed, cancelled, interrupted), newest first.
    pub fn queue_finished(&self, f: &FinishedFilter) -> StoreResult<Vec<ItemRow>> {
        let states: Vec<ItemState> = if f.states.is_empty() {
            ItemState::FINISHED.to_vec()
        } else {
            f.states.iter().copied().filter(|s| s.is_finished()).collect()
        };
        if states.is_empty() {
            return Ok(Vec::new());
        }
        let list = states
            .iter()
            .map(|s| format!("'{}'", s.as_str()))
            .collect::<Vec<_>>()
            .join(", ");
        let limit = f.limit.clamp(1, MAX_PAGE);
        // The rig filter matches the JSON array's element exactly (rig ids never contain a
        // quote: the rig protocol's key expressions refuse them).
        let rig = f
            .rig_id
            .as_ref()
            .map(|r| format!("%\"{}\"%", r.replace(['%', '_'], "")));
        let mut st = self
            .conn
            .prepare(&format!(
                "SELECT {ITEM_COLUMNS} FROM queue_items
                 WHERE state IN ({list})
                   AND (?1 IS NULL OR owner = ?1)
                   AND (?2 IS NULL OR rigs LIKE ?2)
                   AND (?3 IS NULL OR id < ?3)
                 ORDER BY id DESC LIMIT ?4"
            ))
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map(params![f.owner, rig, f.before_id, limit], item_from_row)
            .map_err(|e| self.err(e))?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(|e| self.err(e))?;
        Ok(rows)
    }

    /// Transitions with `seq > after`, oldest first, at most `limit` ([`MAX_PAGE`] at most).
    pub fn queue_transitions_after(&self, after: i64, limit: u32) -> StoreResult<Vec<TransitionRow>> {
        let mut st = self
            .conn
            .prepare(
                "SELECT seq, item_id, from_state, to_state, time_unix_ms, reason FROM queue_transitions
                 WHERE seq > ?1 ORDER BY seq LIMIT ?2",
            )
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map(params![after, limit.clamp(1, MAX_PAGE)], transition_from_row)
            .map_err(|e| self.err(e))?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(|e| self.err(e))?;
        Ok(rows)
    }

    /// The last transition's seq (0: none yet).
    pub fn queue_last_seq(&self) -> StoreResult<i64> {
        self.conn
            .query_row("SELECT COALESCE(MAX(seq), 0) FROM queue_transitions", [], |r| r.get(0))
            .map_err(|e| self.err(e))
    }

    /// Items per state of `owner` (queued only: the per-principal limit).
    pub fn queue_count(&self, owner: &str, state: ItemState) -> StoreResult<u64> {
        self.conn
            .query_row(
                "SELECT COUNT(*) FROM queue_items WHERE owner = ?1 AND state = ?2",
                params![owner, state.as_str()],
                |r| r.get::<_, i64>(0),
            )
            .map(|n| n as u64)
            .map_err(|e| self.err(e))
    }

    /// Paused rigs.
    pub fn queue_paused(&self) -> StoreResult<Vec<PausedRow>> {
        let mut st = self
            .conn
            .prepare("SELECT rig_id, paused_by, reason FROM queue_paused ORDER BY rig_id")
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map([], |r| {
                Ok(PausedRow {
                    rig_id: r.get(0)?,
                    paused_by: r.get(1)?,
                    reason: r.get(2)?,
                })
            })
            .map_err(|e| self.err(e))?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(|e| self.err(e))?;
        Ok(rows)
    }

    /// Pauses (`Some(by, reason)`) or resumes (`None`) rig `rig`.
    pub fn queue_set_paused(&mut self, rig: &str, paused: Option<(&str, &str)>, now_unix_ms: i64) -> StoreResult<()> {
        let r = match paused {
            Some((by, reason)) => self.conn.execute(
                "INSERT INTO queue_paused (rig_id, paused_by, reason, paused_unix_ms) VALUES (?1, ?2, ?3, ?4)
                 ON CONFLICT (rig_id) DO UPDATE SET paused_by = ?2, reason = ?3, paused_unix_ms = ?4",
                params![rig, by, reason, now_unix_ms],
            ),
            None => self.conn.execute("DELETE FROM queue_paused WHERE rig_id = ?1", [rig]),
        };
        r.map_err(|e| self.err(e))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn new(owner: &str, rigs: &[&str]) -> NewItem {
        NewItem {
            owner: owner.into(),
            rigs: rigs.iter().map(|r| r.to_string()).collect(),
            label: "p".into(),
            protocol: vec![1, 2, 3],
            total_steps: 10,
        }
    }

    #[test]
    fn items_move_through_their_states_with_one_numbered_transition_each() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Store::open(dir.path()).unwrap();
        let (a, ta) = s.queue_insert(&new("alice", &["sim-0"]), 1).unwrap();
        let (b, tb) = s.queue_insert(&new("bob", &["sim-0", "sim-1"]), 2).unwrap();
        assert!(b.order_key > a.order_key && tb.seq > ta.seq);
        assert_eq!(ta.from, None);
        assert_eq!(
            s.queue_active().unwrap().iter().map(|i| i.id).collect::<Vec<_>>(),
            [a.id, b.id]
        );
        let start = ItemChange {
            started_unix_ms: Some(3),
            session: Some(("s1".into(), "s1-1".into())),
            ..ItemChange::default()
        };
        let (r, t) = s
            .queue_transition(a.id, &[ItemState::Queued], ItemState::Running, &start, "", 3)
            .unwrap();
        assert_eq!(
            (r.state, r.session_id.as_str(), t.from),
            (ItemState::Running, "s1", Some(ItemState::Queued))
        );
        // A transition from the wrong state is refused and changes nothing.
        let e = s
            .queue_transition(a.id, &[ItemState::Queued], ItemState::Running, &start, "", 4)
            .unwrap_err();
        assert!(e.to_string().contains("is running, not queued"), "{e}");
        s.queue_reorder(&[b.id, a.id]).unwrap();
        assert_eq!(s.queue_active().unwrap()[0].id, b.id);
        let done = ItemChange {
            finished_unix_ms: Some(5),
            results: Some(vec![9]),
            ..ItemChange::default()
        };
        s.queue_transition(a.id, &[ItemState::Running], ItemState::Done, &done, "", 5)
            .unwrap();
        let f = s
            .queue_finished(&FinishedFilter {
                limit: 10,
                rig_id: Some("sim-0".into()),
                ..FinishedFilter::default()
            })
            .unwrap();
        assert_eq!((f.len(), f[0].results.as_slice()), (1, [9u8].as_slice()));
        let all = s.queue_transitions_after(0, 100).unwrap();
        assert_eq!(all.len(), 4);
        assert!(all.windows(2).all(|w| w[0].seq < w[1].seq));
        assert_eq!(s.queue_transitions_after(ta.seq, 100).unwrap().len(), 3);
        assert_eq!(s.queue_count("bob", ItemState::Queued).unwrap(), 1);
        s.queue_set_paused("sim-0", Some(("root", "maintenance")), 6).unwrap();
        assert_eq!(s.queue_paused().unwrap()[0].reason, "maintenance");
        s.queue_set_paused("sim-0", None, 7).unwrap();
        assert!(s.queue_paused().unwrap().is_empty());
        drop(s);
        // Everything is there after reopening.
        let s = Store::open(dir.path()).unwrap();
        assert_eq!(s.queue_last_seq().unwrap(), all[3].seq);
        assert_eq!(s.queue_get(a.id).unwrap().unwrap().1, vec![1, 2, 3]);
    }
}
