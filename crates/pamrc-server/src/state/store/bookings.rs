//! The `bookings` table: a principal's reservation of a rig or a pool (`target`) for a window
//! `[start, end)`, the rigs it covers, its state and who decided it. The rules (overlaps,
//! horizon, weekly hours, approval) are the domain's (`domain::bookings`); this module only
//! stores and reads, one statement or one transaction per call.

use rusqlite::{params, OptionalExtension, Row};

use super::{Store, StoreError, StoreResult};

/// The state of a booking.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BookingState {
    /// Waits for an admin; holds its window against other bookings.
    Pending,
    /// In force.
    Approved,
    /// Cancelled by its principal or an admin.
    Cancelled,
    /// Rejected by an admin.
    Rejected,
}

impl BookingState {
    /// Its name in the store.
    pub fn as_str(self) -> &'static str {
        match self {
            BookingState::Pending => "pending",
            BookingState::Approved => "approved",
            BookingState::Cancelled => "cancelled",
            BookingState::Rejected => "rejected",
        }
    }

    /// From its name in the store.
    pub fn parse(s: &str) -> Option<Self> {
        [
            BookingState::Pending,
            BookingState::Approved,
            BookingState::Cancelled,
            BookingState::Rejected,
        ]
        .into_iter()
        .find(|x| x.as_str() == s)
    }

    /// Pending or approved: it holds its window.
    pub fn is_live(self) -> bool {
        matches!(self, BookingState::Pending | BookingState::Approved)
    }
}

/// A booking as stored.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BookingRow {
    /// Booking number (`b<id>`).
    pub id: i64,
    /// Who booked.
    pub principal: String,
    /// A rig id or `pool:NAME`.
    pub target: String,
    /// The rigs it covers.
    pub rigs: Vec<String>,
    /// Unix ms.
    pub start_unix_ms: i64,
    /// Unix ms (exclusive).
    pub end_unix_ms: i64,
    /// Its state.
    pub state: BookingState,
    /// The booker's note.
    pub note: String,
    /// Unix ms.
    pub created_unix_ms: i64,
    /// Who approved, rejected or cancelled it (`auto`: the rule approved it).
    pub decided_by: String,
    /// Why it was rejected or cancelled.
    pub reason: String,
}

impl BookingRow {
    /// Whether its window overlaps `[from, to)`.
    pub fn overlaps(&self, from_unix_ms: i64, to_unix_ms: i64) -> bool {
        self.start_unix_ms < to_unix_ms && from_unix_ms < self.end_unix_ms
    }

    /// Whether it covers rig `id`.
    pub fn covers(&self, rig: &str) -> bool {
        self.rigs.iter().any(|r| r == rig)
    }
}

/// A booking to insert.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NewBooking {
    /// Who books.
    pub principal: String,
    /// A rig id or `pool:NAME`.
    pub target: String,
    /// The rigs it covers.
    pub rigs: Vec<String>,
    /// Unix ms.
    pub start_unix_ms: i64,
    /// Unix ms (exclusive).
    pub end_unix_ms: i64,
    /// Pending or approved.
    pub state: BookingState,
    /// The booker's note.
    pub note: String,
    /// `auto` when approved by the rule, else empty.
    pub decided_by: String,
}

const COLUMNS: &str =
    "id, principal, target, rigs, start_unix_ms, end_unix_ms, state, note, created_unix_ms, decided_by, reason";

fn booking_from_row(r: &Row<'_>) -> rusqlite::Result<BookingRow> {
    let rigs: String = r.get(3)?;
    let state: String = r.get(6)?;
    Ok(BookingRow {
        id: r.get(0)?,
        principal: r.get(1)?,
        target: r.get(2)?,
        rigs: serde_json::from_str(&rigs).unwrap_or_default(),
        start_unix_ms: r.get(4)?,
        end_unix_ms: r.get(5)?,
        state: BookingState::parse(&state).unwrap_or(BookingState::Cancelled),
        note: r.get(7)?,
        created_unix_ms: r.get(8)?,
        decided_by: r.get(9)?,
        reason: r.get(10)?,
    })
}

impl Store {
    /// Inserts a booking; returns it.
    pub fn booking_insert(&mut self, b: &NewBooking, now_unix_ms: i64) -> StoreResult<BookingRow> {
        let rigs = serde_json::to_string(&b.rigs).unwrap_or_else(|_| "[]".into());
        self.conn
            .execute(
                "INSERT INTO bookings (principal, target, rigs, start_unix_ms, end_unix_ms, state, note, created_unix_ms, decided_by)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
                params![
                    b.principal,
                    b.target,
                    rigs,
                    b.start_unix_ms,
                    b.end_unix_ms,
                    b.state.as_str(),
                    b.note,
                    now_unix_ms,
                    b.decided_by
                ],
            )
            .map_err(|e| self.err(e))?;
        let id = self.conn.last_insert_rowid();
        self.booking_get(id)?
            .ok_or_else(|| StoreError::NotFound(format!("booking b{id} vanished after its insert")))
    }

    /// Booking `id`.
    pub fn booking_get(&self, id: i64) -> StoreResult<Option<BookingRow>> {
        self.conn
            .query_row(
                &format!("SELECT {COLUMNS} FROM bookings WHERE id = ?1"),
                [id],
                booking_from_row,
            )
            .optional()
            .map_err(|e| self.err(e))
    }

    /// Moves booking `id` from one of `expect` to `to`, naming who and why; returns it.
    pub fn booking_set_state(
        &mut self,
        id: i64,
        expect: &[BookingState],
        to: BookingState,
        by: &str,
        reason: &str,
    ) -> StoreResult<BookingRow> {
        let current = self
            .booking_get(id)?
            .ok_or_else(|| StoreError::NotFound(format!("no booking b{id} (Bookings.ListBookings lists them)")))?;
        if !expect.contains(&current.state) {
            return Err(StoreError::Invalid(format!(
                "booking b{id} is {}, not {}",
                current.state.as_str(),
                expect.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(" or ")
            )));
        }
        self.conn
            .execute(
                "UPDATE bookings SET state = ?2, decided_by = ?3, reason = ?4 WHERE id = ?1",
                params![id, to.as_str(), by, reason],
            )
            .map_err(|e| self.err(e))?;
        self.booking_get(id)?
            .ok_or_else(|| StoreError::NotFound(format!("booking b{id} vanished")))
    }

    /// Bookings that end after `from` and begin before `to`, in start order; closed ones
    /// (cancelled, rejected) only with `include_closed`. At most `limit`.
    pub fn bookings_between(
        &self,
        from_unix_ms: i64,
        to_unix_ms: i64,
        include_closed: bool,
        limit: u32,
    ) -> StoreResult<Vec<BookingRow>> {
        let mut st = self
            .conn
            .prepare(&format!(
                "SELECT {COLUMNS} FROM bookings
                 WHERE end_unix_ms > ?1 AND start_unix_ms < ?2
                   AND (?3 OR state IN ('pending', 'approved'))
                 ORDER BY start_unix_ms, id LIMIT ?4"
            ))
            .map_err(|e| self.err(e))?;
        let rows = st
            .query_map(
                params![from_unix_ms, to_unix_ms, include_closed, i64::from(limit)],
                booking_from_row,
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

    fn new(principal: &str, rig: &str, start: i64, end: i64) -> NewBooking {
        NewBooking {
            principal: principal.into(),
            target: rig.into(),
            rigs: vec![rig.into()],
            start_unix_ms: start,
            end_unix_ms: end,
            state: BookingState::Approved,
            note: "class".into(),
            decided_by: "auto".into(),
        }
    }

    #[test]
    fn bookings_are_stored_listed_by_window_and_change_state_once() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Store::open(dir.path()).unwrap();
        let a = s.booking_insert(&new("alice", "sim-0", 1_000, 2_000), 10).unwrap();
        let b = s.booking_insert(&new("bob", "sim-1", 3_000, 4_000), 11).unwrap();
        assert_eq!(
            (a.id, a.rigs.clone(), a.created_unix_ms),
            (1, vec!["sim-0".to_string()], 10)
        );
        let ids = |v: Vec<BookingRow>| v.into_iter().map(|b| b.id).collect::<Vec<_>>();
        assert_eq!(
            ids(s.bookings_between(0, 10_000, false, 100).unwrap()),
            vec![a.id, b.id]
        );
        // [2000, 3000) touches neither window: both are half open.
        assert!(s.bookings_between(2_000, 3_000, false, 100).unwrap().is_empty());
        let c = s
            .booking_set_state(
                a.id,
                &[BookingState::Approved],
                BookingState::Cancelled,
                "alice",
                "moved",
            )
            .unwrap();
        assert_eq!(
            (c.state, c.decided_by.as_str(), c.reason.as_str()),
            (BookingState::Cancelled, "alice", "moved")
        );
        assert_eq!(ids(s.bookings_between(0, 10_000, false, 100).unwrap()), vec![b.id]);
        assert_eq!(ids(s.bookings_between(0, 10_000, true, 100).unwrap()), vec![a.id, b.id]);
        let e = s
            .booking_set_state(a.id, &[BookingState::Approved], BookingState::Cancelled, "alice", "")
            .unwrap_err();
        assert!(e.to_string().contains("is cancelled, not approved"), "{e}");
        assert!(matches!(
            s.booking_set_state(99, &[BookingState::Pending], BookingState::Approved, "ops", ""),
            Err(StoreError::NotFound(_))
        ));
        drop(s);
        let s = Store::open(dir.path()).unwrap();
        assert_eq!(s.booking_get(b.id).unwrap().unwrap(), b);
    }
}
