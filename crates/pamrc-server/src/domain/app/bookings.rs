//! Pools and bookings where they meet the sessions: the rigs a new session gets (a
//! `pool:NAME` entry resolved to a free member; a rig another principal has booked for now
//! refused), a booking's use case (its target resolved to rigs), and the guard that warns
//! the sessions in a booking's way and ends them when it begins.

use std::collections::BTreeSet;
use std::time::Duration;

use super::App;
use crate::base::clock::unix_now_ms;
use crate::base::error::{ApiError, ApiResult};
use crate::base::model::session_state_name;
use crate::domain::bookings::{booking_name, describe, utc, BookingRequest};
use crate::domain::rigs::pools::pool_name;
use crate::state::store::bookings::BookingRow;
use pamrc_proto::v1;

/// How often the guard looks at the sessions and the bookings: a session in a booking's way
/// ends within this of its start.
pub const GUARD_EVERY: Duration = Duration::from_millis(200);

impl App {
    /// The rigs a new session of `owner` gets for `wanted`: `pool:NAME` entries become free
    /// members of the pool that no other principal's booking holds now; a named rig that
    /// another principal has booked for now is refused (admins pass).
    pub(super) fn session_rigs(&self, owner: &str, admin: bool, wanted: &[String]) -> ApiResult<Vec<String>> {
        let rigs = if wanted.iter().any(|r| pool_name(r).is_some()) {
            let states: std::collections::HashMap<String, v1::RigState> = self
                .rigs
                .list()
                .into_iter()
                .filter_map(|r| r.info.as_ref().map(|i| i.id.clone()).map(|id| (id, r)))
                .collect();
            let now = unix_now_ms();
            self.pools.resolve(&self.rigs, wanted, |rig| {
                let free = states
                    .get(rig)
                    .is_some_and(|s| s.online && s.session_id.is_empty() && (s.holder.is_empty() || s.holder == owner));
                free && (admin || self.bookings.barring(rig, owner, now, now + 1).is_none())
            })?
        } else {
            wanted.to_vec()
        };
        self.bookings.check_use(&rigs, owner, admin)?;
        Ok(rigs)
    }

    /// Books `r.target` (a rig or a pool: every member) for `principal`.
    pub async fn add_booking(&self, principal: &str, admin: bool, r: &v1::AddBookingRequest) -> ApiResult<v1::Booking> {
        let target = r.target.trim();
        if target.is_empty() {
            return Err(ApiError::InvalidArgument(
                "target is empty: name a rig or a pool (pool:NAME; Rigs.ListRigs lists both)".into(),
            ));
        }
        let rigs = match pool_name(target) {
            Some(name) => self.pools.all_members(name)?.to_vec(),
            None => {
                // A rig not seen now may be booked only if the server knows it (a pool
                // member, or a rig seen before); an unknown name is a typo.
                let known = self.rigs.ids().iter().any(|id| id == target)
                    || self.pools.specs().iter().any(|p| p.members.iter().any(|m| m == target));
                if !known {
                    return Err(ApiError::NotFound(format!(
                        "no rig `{target}` (Rigs.ListRigs lists the rigs and pools; a pool is booked as pool:NAME)"
                    )));
                }
                vec![target.to_string()]
            }
        };
        let row = self
            .bookings
            .add(BookingRequest {
                principal: principal.to_string(),
                admin,
                target: target.to_string(),
                rigs,
                start_unix_ms: r.start_unix_ms,
                end_unix_ms: r.end_unix_ms,
                note: r.note.clone(),
            })
            .await?;
        tracing::info!(booking = %booking_name(row.id), "{} made ({})", describe(&row), row.state.as_str());
        Ok(crate::domain::bookings::booking_proto(&row))
    }

    /// Warns every session in the way of another principal's approved booking
    /// `--booking-warn-s` before it begins (its notice) and ends it at the start; runs until
    /// shutdown.
    pub fn spawn_booking_guard(&self) {
        let app = self.clone();
        tokio::spawn(async move {
            let mut warned: BTreeSet<(String, i64)> = BTreeSet::new();
            let mut tick = tokio::time::interval(GUARD_EVERY);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                tokio::select! {
                    () = app.shutdown.cancelled() => return,
                    _ = tick.tick() => {}
                }
                app.guard_round(&mut warned);
            }
        });
    }

    fn guard_round(&self, warned: &mut BTreeSet<(String, i64)>) {
        // Nothing booked and nobody warned: no session to look at.
        if warned.is_empty() && !self.bookings.any_approved() {
            return;
        }
        let warn = self.bookings.rules().warn_before;
        let now = unix_now_ms();
        let mut alive = BTreeSet::new();
        for s in self.sessions.list() {
            if !matches!(session_state_name(s.state), "idle" | "running") {
                continue;
            }
            alive.insert(s.session_id.clone());
            let Some(b) = self.bookings.next_in_the_way(&s.rig_ids, &s.owner, warn) else {
                if warned.iter().any(|(id, _)| *id == s.session_id) {
                    // The booking was cancelled or moved: the notice goes.
                    warned.retain(|(id, _)| *id != s.session_id);
                    let _ = self.sessions.notify(&s.session_id, String::new());
                }
                continue;
            };
            if b.start_unix_ms <= now {
                let why = end_message(&s, &b);
                tracing::warn!(session = %s.session_id, "{why}");
                if let Err(e) = self.sessions.end(&s.session_id, why) {
                    tracing::warn!(session = %s.session_id, "ending the session for a booking failed: {e}");
                }
                warned.retain(|(id, _)| *id != s.session_id);
            } else if warned.insert((s.session_id.clone(), b.id)) {
                let text = warn_message(&s, &b, now);
                tracing::info!(session = %s.session_id, "{text}");
                let _ = self.sessions.notify(&s.session_id, text);
            }
        }
        warned.retain(|(id, _)| alive.contains(id));
    }
}

fn booked_rigs(s: &v1::SessionInfo, b: &BookingRow) -> String {
    s.rig_ids
        .iter()
        .filter(|r| b.covers(r))
        .cloned()
        .collect::<Vec<_>>()
        .join(", ")
}

/// The notice of a session that a booking will end.
fn warn_message(s: &v1::SessionInfo, b: &BookingRow, now_unix_ms: i64) -> String {
    format!(
        "{} begins at {} (in {} s) on {}: session {} will be ended then; finish or save your work (its recording is kept)",
        describe(b),
        utc(b.start_unix_ms),
        ((b.start_unix_ms - now_unix_ms).max(0) + 999) / 1000,
        booked_rigs(s, b),
        s.session_id
    )
}

/// The end status of a session that a booking ended.
fn end_message(s: &v1::SessionInfo, b: &BookingRow) -> String {
    format!(
        "session {} of `{}` was ended at the start of {}, which holds {}: its rigs were released{}; book the rig yourself (pamrc book add) to keep it",
        s.session_id,
        s.owner,
        describe(b),
        booked_rigs(s, b),
        if s.recording_id.is_empty() {
            String::new()
        } else {
            format!(" and its recording {} finished", s.recording_id)
        }
    )
}
