//! The bookings on the dashboard: `GET /api/bookings` (JSON, the calendar page) and
//! `GET /api/bookings.ics`, an iCalendar feed (RFC 5545) of the bookings from 7 days ago to
//! the horizon, so people see their slots in the calendar they already use. The feed takes
//! the dashboard's login cookie or, for a calendar application that cannot log in, the
//! API key as `Authorization: Bearer <key>` (any role: bookings are open to observers).

use std::sync::Arc;

use axum::extract::State;
use axum::http::{header, HeaderMap};
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};
use chrono::{DateTime, Utc};
use icalendar::{Calendar, Component, Event, EventLike, EventStatus};

use super::api::WebError;
use super::login::{self, Viewer};
use super::WebState;
use crate::base::clock::unix_now_s;
use crate::base::model::AuthMode;
use crate::domain::bookings::{booking_name, booking_proto};
use crate::state::store::bookings::{BookingRow, BookingState};
use pamrc_proto::v1;

fn utc(ms: i64) -> DateTime<Utc> {
    DateTime::<Utc>::from_timestamp_millis(ms).unwrap_or_default()
}

/// The feed of `rows`: one VEVENT per booking (UID `b<N>@pamrc`), pending ones TENTATIVE.
pub fn ics(rows: &[BookingRow]) -> String {
    let mut cal = Calendar::new();
    cal.name("pamrc bookings");
    for b in rows {
        let mut e = Event::new();
        e.uid(&format!("{}@pamrc", booking_name(b.id)))
            .summary(&format!("{} booked by {}", b.target, b.principal))
            .description(&format!(
                "{} of `{}` on {} (rigs {}); {}{}",
                booking_name(b.id),
                b.principal,
                b.target,
                b.rigs.join(", "),
                b.state.as_str(),
                if b.note.is_empty() {
                    String::new()
                } else {
                    format!(": {}", b.note)
                }
            ))
            .starts(utc(b.start_unix_ms))
            .ends(utc(b.end_unix_ms))
            .created(utc(b.created_unix_ms))
            .status(match b.state {
                BookingState::Approved => EventStatus::Confirmed,
                BookingState::Pending => EventStatus::Tentative,
                BookingState::Cancelled | BookingState::Rejected => EventStatus::Cancelled,
            })
            .location(&b.rigs.join(", "));
        cal.push(e.done());
    }
    cal.done().to_string()
}

async fn rows(state: &WebState) -> Result<Vec<BookingRow>, WebError> {
    Ok(state.app.bookings.list(&v1::ListBookingsRequest::default()).await?)
}

/// `GET /api/bookings`: the bookings and the rules, as `Bookings.ListBookings` gives them.
pub async fn bookings(
    State(state): State<Arc<WebState>>,
    Extension(_viewer): Extension<Viewer>,
) -> Result<Json<serde_json::Value>, WebError> {
    let list: Vec<serde_json::Value> = rows(&state)
        .await?
        .iter()
        .map(|b| {
            let p = booking_proto(b);
            serde_json::json!({
                "booking_id": p.booking_id,
                "principal": p.principal,
                "target": p.target,
                "rig_ids": p.rig_ids,
                "start_unix_ms": p.start_unix_ms,
                "end_unix_ms": p.end_unix_ms,
                "state": b.state.as_str(),
                "note": p.note,
                "decided_by": p.decided_by,
            })
        })
        .collect();
    let rules = state.app.bookings.rules();
    Ok(Json(serde_json::json!({
        "bookings": list,
        "rules": {
            "max_hours_per_week": rules.max_hours_per_week,
            "horizon_days": rules.horizon_days,
            "approval": rules.approval.as_str(),
            "warn_before_s": rules.warn_before.as_secs_f64(),
        },
    })))
}

/// `GET /api/bookings.ics`: the iCalendar feed (the login cookie, or a Bearer API key).
pub async fn bookings_ics(State(state): State<Arc<WebState>>, headers: HeaderMap) -> Result<Response, WebError> {
    let bearer = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "));
    match (login::resolve(&state, &headers), bearer) {
        (Ok(_), _) => {}
        (Err(_), Some(key)) if state.app.auth.mode() == AuthMode::Keys => {
            state
                .app
                .auth
                .cache()
                .check(key.trim(), unix_now_s())
                .map_err(|refusal| WebError::unauthorized(refusal.to_string()))?;
        }
        (Err(e), _) => return Err(e),
    }
    let body = ics(&rows(&state).await?);
    Ok((
        [
            (header::CONTENT_TYPE, "text/calendar; charset=utf-8"),
            (header::CONTENT_DISPOSITION, "inline; filename=\"pamrc-bookings.ics\""),
        ],
        body,
    )
        .into_response())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_feed_has_one_event_per_booking_with_its_window_and_state() {
        let b = |id, state| BookingRow {
            id,
            principal: "bob".into(),
            target: "pool:std".into(),
            rigs: vec!["sim-0".into(), "sim-1".into()],
            start_unix_ms: 1_798_207_200_000,
            end_unix_ms: 1_798_214_400_000,
            state,
            note: "class; week 1".into(),
            created_unix_ms: 1_798_200_000_000,
            decided_by: "auto".into(),
            reason: String::new(),
        };
        let text = ics(&[b(3, BookingState::Approved), b(4, BookingState::Pending)]);
        assert!(text.starts_with("BEGIN:VCALENDAR\r\n"), "{text}");
        assert_eq!(text.matches("BEGIN:VEVENT").count(), 2, "{text}");
        for needle in [
            "UID:b3@pamrc",
            "DTSTART:20261225T140000Z",
            "DTEND:20261225T160000Z",
            "STATUS:CONFIRMED",
            "STATUS:TENTATIVE",
            "SUMMARY:pool:std booked by bob",
        ] {
            assert!(text.contains(needle), "{needle} missing in {text}");
        }
        // Text values are escaped (RFC 5545 3.3.11): the note's ';'; long lines are folded.
        assert!(text.replace("\r\n ", "").contains("class\\; week 1"), "{text}");
    }
}
