//! Bookings: a principal reserves a rig, or every rig of a pool, for a window `[start, end)`
//! (proto/pamrc/v1/bookings.proto has the contract). This module owns the rules (no
//! overlap on a rig, not in the past, not beyond the horizon, hours per principal per
//! calendar week, who approves) and answers "who may use rig R from t0 to t1" for the
//! sessions, the grants and the queue. The stop at a booking's start is the app's
//! (`app::bookings`), the store's rows are `state::store::bookings`.
//!
//! One owner: [`Bookings`] keeps the live bookings (pending or approved, not yet ended) in
//! memory for the checks made on every session, grant and scheduling round, and writes
//! every change to the store before it answers; changes are serialised by one async lock
//! so that two overlapping bookings cannot both pass the overlap check.

use std::sync::{Mutex, PoisonError};
use std::time::Duration;

use tokio::sync::broadcast;

use crate::base::clock::unix_now_ms;
use crate::base::error::{ApiError, ApiResult};
use crate::state::store::bookings::{BookingRow, BookingState, NewBooking};
use crate::state::store::{Store, StoreError, StoreHandle};
use pamrc_proto::v1;

/// Default of `--booking-max-hours-per-week`: a class and a half a day.
pub const DEFAULT_MAX_HOURS_PER_WEEK: f64 = 20.0;
/// Default of `--booking-horizon-days`: four weeks ahead.
pub const DEFAULT_HORIZON_DAYS: f64 = 28.0;
/// Default of `--booking-warn-s`: sessions in the way are told five minutes ahead.
pub const DEFAULT_WARN_BEFORE: Duration = Duration::from_secs(300);
/// Longest single booking: a week.
pub const MAX_BOOKING_MS: i64 = 7 * DAY_MS;
/// A booking may begin this long before the server's clock says now (clock skew of the
/// booker's machine), not more.
pub const PAST_GRACE_MS: i64 = 60_000;
/// Most bookings a list returns.
pub const MAX_LIST: u32 = 1000;
/// Changes kept for slow watchers (the queue and the guard only need the hint).
const CHANGES_BUFFER: usize = 64;
const DAY_MS: i64 = 86_400_000;
const HOUR_MS: f64 = 3_600_000.0;

/// Who approves a booking.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Approval {
    /// Approved when made, if the rules allow it.
    Auto,
    /// Pending until an admin approves it (`pamrc book approve`).
    Admin,
}

impl Approval {
    /// `auto` or `admin`.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(Approval::Auto),
            "admin" => Ok(Approval::Admin),
            _ => Err(format!("booking approval `{s}` is not `auto` or `admin`")),
        }
    }

    /// Its name.
    pub fn as_str(self) -> &'static str {
        match self {
            Approval::Auto => "auto",
            Approval::Admin => "admin",
        }
    }
}

/// The server's booking rules (flags of `pamrc serve`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BookingRules {
    /// Hours one principal may book per calendar week, Monday 00:00 UTC to Monday
    /// (`--booking-max-hours-per-week`); admins are not bound by it.
    pub max_hours_per_week: f64,
    /// How far ahead a booking may begin, days (`--booking-horizon-days`).
    pub horizon_days: f64,
    /// Who approves (`--booking-approval`).
    pub approval: Approval,
    /// How long before a booking's start the sessions in its way are warned
    /// (`--booking-warn-s`).
    pub warn_before: Duration,
}

impl Default for BookingRules {
    fn default() -> Self {
        Self {
            max_hours_per_week: DEFAULT_MAX_HOURS_PER_WEEK,
            horizon_days: DEFAULT_HORIZON_DAYS,
            approval: Approval::Auto,
            warn_before: DEFAULT_WARN_BEFORE,
        }
    }
}

impl BookingRules {
    /// Refuses rules that cannot hold (a message naming the flag).
    pub fn check(&self) -> Result<(), String> {
        if !(self.max_hours_per_week.is_finite() && self.max_hours_per_week > 0.0 && self.max_hours_per_week <= 168.0) {
            return Err(format!(
                "--booking-max-hours-per-week {} must be in (0, 168]",
                self.max_hours_per_week
            ));
        }
        if !(self.horizon_days.is_finite() && self.horizon_days > 0.0 && self.horizon_days <= 366.0) {
            return Err(format!(
                "--booking-horizon-days {} must be in (0, 366]",
                self.horizon_days
            ));
        }
        Ok(())
    }

    /// As `ListBookings` reports them.
    pub fn to_proto(&self) -> v1::BookingRules {
        v1::BookingRules {
            max_hours_per_week: self.max_hours_per_week,
            horizon_days: self.horizon_days,
            approval: self.approval.as_str().to_string(),
            warn_before_s: self.warn_before.as_secs_f64(),
        }
    }
}

/// `b17` of booking 17.
pub fn booking_name(id: i64) -> String {
    format!("b{id}")
}

/// Booking 17 of `b17` (or `17`).
pub fn parse_booking_id(s: &str) -> ApiResult<i64> {
    s.strip_prefix('b')
        .unwrap_or(s)
        .parse::<i64>()
        .ok()
        .filter(|n| *n > 0)
        .ok_or_else(|| {
            ApiError::InvalidArgument(format!(
                "`{s}` is not a booking id (like b3; Bookings.ListBookings / pamrc book list list them)"
            ))
        })
}

/// A time as people read it in messages: `2026-12-25 14:00:00 UTC`.
pub fn utc(unix_ms: i64) -> String {
    let secs = unix_ms.div_euclid(1000);
    let days = secs.div_euclid(86_400);
    let rem = secs.rem_euclid(86_400);
    let (y, m, d) = civil_from_days(days);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02} UTC",
        rem / 3600,
        (rem % 3600) / 60,
        rem % 60
    )
}

/// The proleptic Gregorian date of a day count since 1970-01-01 (H. Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

/// Start of the calendar week (Monday 00:00 UTC) holding `unix_ms`.
pub fn week_start_ms(unix_ms: i64) -> i64 {
    // 1970-01-01 was a Thursday: day 0 is 3 days after a Monday.
    let day = unix_ms.div_euclid(DAY_MS);
    (day - (day + 3).rem_euclid(7)) * DAY_MS
}

fn overlap_ms(a: (i64, i64), b: (i64, i64)) -> i64 {
    (a.1.min(b.1) - a.0.max(b.0)).max(0)
}

/// A booking as the API shows it.
pub fn booking_proto(b: &BookingRow) -> v1::Booking {
    v1::Booking {
        booking_id: booking_name(b.id),
        principal: b.principal.clone(),
        target: b.target.clone(),
        rig_ids: b.rigs.clone(),
        start_unix_ms: b.start_unix_ms,
        end_unix_ms: b.end_unix_ms,
        state: match b.state {
            BookingState::Pending => v1::BookingState::Pending,
            BookingState::Approved => v1::BookingState::Approved,
            BookingState::Cancelled => v1::BookingState::Cancelled,
            BookingState::Rejected => v1::BookingState::Rejected,
        } as i32,
        note: b.note.clone(),
        created_unix_ms: b.created_unix_ms,
        decided_by: b.decided_by.clone(),
        reason: b.reason.clone(),
    }
}

/// How a booking is named in messages: `booking b3 of `bob` on sim-0 (2026-12-25 14:00:00
/// UTC to 16:00:00 UTC)`.
pub fn describe(b: &BookingRow) -> String {
    format!(
        "booking {} of `{}` on {} ({} to {})",
        booking_name(b.id),
        b.principal,
        b.target,
        utc(b.start_unix_ms),
        utc(b.end_unix_ms)
    )
}

/// What a new booking asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BookingRequest {
    /// Who books.
    pub principal: String,
    /// Whether the booker is an admin (not bound by the weekly hours; its booking is
    /// approved at once).
    pub admin: bool,
    /// A rig id or `pool:NAME`.
    pub target: String,
    /// The rigs it covers (the pool's members for a pool).
    pub rigs: Vec<String>,
    /// Unix ms.
    pub start_unix_ms: i64,
    /// Unix ms.
    pub end_unix_ms: i64,
    /// The booker's note.
    pub note: String,
}

/// The bookings of a server.
pub struct Bookings {
    store: StoreHandle,
    rules: BookingRules,
    /// Pending and approved bookings not yet ended, in start order.
    live: Mutex<Vec<BookingRow>>,
    /// Serialises changes: check and write are one step.
    writer: tokio::sync::Mutex<()>,
    changes: broadcast::Sender<()>,
}

impl std::fmt::Debug for Bookings {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bookings").field("rules", &self.rules).finish()
    }
}

impl Bookings {
    /// The bookings of `store` under `rules`; `live` are its pending and approved bookings
    /// not yet ended (read at start, [`Bookings::live_in`]).
    pub fn new(store: StoreHandle, rules: BookingRules, live: Vec<BookingRow>) -> Self {
        Self {
            store,
            rules,
            live: Mutex::new(live),
            writer: tokio::sync::Mutex::new(()),
            changes: broadcast::channel(CHANGES_BUFFER).0,
        }
    }

    /// The pending and approved bookings of `store` not yet ended (blocking; at start).
    pub fn live_in(store: &Store) -> ApiResult<Vec<BookingRow>> {
        Ok(store.bookings_between(unix_now_ms(), i64::MAX, false, u32::MAX)?)
    }

    /// The rules.
    pub fn rules(&self) -> &BookingRules {
        &self.rules
    }

    /// A hint after every change (a booking made, decided, cancelled).
    pub fn changes(&self) -> broadcast::Receiver<()> {
        self.changes.subscribe()
    }

    fn live(&self) -> std::sync::MutexGuard<'_, Vec<BookingRow>> {
        let mut live = self.live.lock().unwrap_or_else(PoisonError::into_inner);
        let now = unix_now_ms();
        live.retain(|b| b.end_unix_ms > now);
        live
    }

    fn replace(&self, row: &BookingRow) {
        let mut live = self.live();
        live.retain(|b| b.id != row.id);
        if row.state.is_live() {
            let at = live.partition_point(|b| (b.start_unix_ms, b.id) < (row.start_unix_ms, row.id));
            live.insert(at, row.clone());
        }
        drop(live);
        let _ = self.changes.send(());
    }

    /// The checks of a new booking against the rules and the live bookings, at `now`.
    fn check_new(&self, r: &BookingRequest, now: i64) -> ApiResult<()> {
        let (start, end) = (r.start_unix_ms, r.end_unix_ms);
        if end <= start {
            return Err(ApiError::InvalidArgument(format!(
                "the booking ends ({}) before it begins ({}): give end_unix_ms > start_unix_ms",
                utc(end),
                utc(start)
            )));
        }
        if start < now - PAST_GRACE_MS {
            return Err(ApiError::InvalidArgument(format!(
                "the booking begins at {}, in the past (now is {}): book a window that begins from now on",
                utc(start),
                utc(now)
            )));
        }
        let horizon_ms = (self.rules.horizon_days * DAY_MS as f64) as i64;
        if start > now + horizon_ms {
            return Err(ApiError::InvalidArgument(format!(
                "the booking begins at {}, beyond the server's horizon of {} days (until {}; --booking-horizon-days): book closer to now",
                utc(start),
                self.rules.horizon_days,
                utc(now + horizon_ms)
            )));
        }
        if end - start > MAX_BOOKING_MS {
            return Err(ApiError::InvalidArgument(format!(
                "the booking lasts {:.1} h, more than the longest booking of 168 h: split it",
                (end - start) as f64 / HOUR_MS
            )));
        }
        if r.rigs.is_empty() {
            return Err(ApiError::InvalidArgument(format!("`{}` covers no rig", r.target)));
        }
        let live = self.live();
        if let Some(b) = live
            .iter()
            .find(|b| b.overlaps(start, end) && r.rigs.iter().any(|rig| b.covers(rig)))
        {
            return Err(ApiError::FailedPrecondition(format!(
                "{} ({}) overlaps the window {} to {} on {}: pick another window or rig (pamrc book list)",
                describe(b),
                b.state.as_str(),
                utc(start),
                utc(end),
                r.rigs
                    .iter()
                    .filter(|rig| b.covers(rig))
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        if !r.admin {
            let max_ms = self.rules.max_hours_per_week * HOUR_MS;
            let mut week = week_start_ms(start);
            while week < end {
                let span = (week, week + 7 * DAY_MS);
                let held: i64 = live
                    .iter()
                    .filter(|b| b.principal == r.principal)
                    .map(|b| overlap_ms((b.start_unix_ms, b.end_unix_ms), span))
                    .sum();
                let asked = overlap_ms((start, end), span);
                if (held + asked) as f64 > max_ms {
                    return Err(ApiError::ResourceExhausted(format!(
                        "`{}` would hold {:.2} h of bookings in the week from {} ({:.2} h booked, {:.2} h asked), more than the server's {} h per principal per week (--booking-max-hours-per-week): book less, or ask an admin",
                        r.principal,
                        (held + asked) as f64 / HOUR_MS,
                        utc(week),
                        held as f64 / HOUR_MS,
                        asked as f64 / HOUR_MS,
                        self.rules.max_hours_per_week
                    )));
                }
                week += 7 * DAY_MS;
            }
        }
        Ok(())
    }

    /// Makes a booking (approved at once under `auto` or when an admin books; pending
    /// otherwise).
    pub async fn add(&self, r: BookingRequest) -> ApiResult<BookingRow> {
        if r.note.chars().count() > 500 {
            return Err(ApiError::InvalidArgument(format!(
                "the note has {} characters, more than 500",
                r.note.chars().count()
            )));
        }
        let _w = self.writer.lock().await;
        self.check_new(&r, unix_now_ms())?;
        let approved = r.admin || self.rules.approval == Approval::Auto;
        let new = NewBooking {
            principal: r.principal.clone(),
            target: r.target.clone(),
            rigs: r.rigs.clone(),
            start_unix_ms: r.start_unix_ms,
            end_unix_ms: r.end_unix_ms,
            state: if approved {
                BookingState::Approved
            } else {
                BookingState::Pending
            },
            note: r.note.clone(),
            decided_by: if approved {
                if r.admin {
                    r.principal.clone()
                } else {
                    "auto".into()
                }
            } else {
                String::new()
            },
        };
        let row = self.store.call(move |s| s.booking_insert(&new, unix_now_ms())).await?;
        self.replace(&row);
        Ok(row)
    }

    async fn get(&self, id: i64) -> ApiResult<BookingRow> {
        self.store.call(move |s| s.booking_get(id)).await?.ok_or_else(|| {
            ApiError::NotFound(format!(
                "no booking {} (Bookings.ListBookings / pamrc book list)",
                booking_name(id)
            ))
        })
    }

    /// Cancels booking `id` for `by` (its principal, or an admin: `overrides`, who must
    /// say why when it is not theirs).
    pub async fn cancel(&self, id: i64, by: &str, overrides: bool, reason: &str) -> ApiResult<BookingRow> {
        let _w = self.writer.lock().await;
        let b = self.get(id).await?;
        if b.principal != by {
            if !overrides {
                return Err(ApiError::PermissionDenied(format!(
                    "{} belongs to `{}`, not `{by}`: only its principal or an admin may cancel it",
                    booking_name(id),
                    b.principal
                )));
            }
            if reason.trim().is_empty() {
                return Err(ApiError::InvalidArgument(format!(
                    "{} is `{}`'s: say why you cancel it (reason)",
                    booking_name(id),
                    b.principal
                )));
            }
        }
        if b.end_unix_ms <= unix_now_ms() {
            return Err(ApiError::FailedPrecondition(format!(
                "{} ended at {}: only bookings not yet over can be cancelled",
                booking_name(id),
                utc(b.end_unix_ms)
            )));
        }
        let (by, reason) = (by.to_string(), reason.to_string());
        let row = self
            .store
            .call(move |s| {
                s.booking_set_state(
                    id,
                    &[BookingState::Pending, BookingState::Approved],
                    BookingState::Cancelled,
                    &by,
                    &reason,
                )
            })
            .await
            .map_err(|e| match e {
                StoreError::Invalid(m) => ApiError::FailedPrecondition(m),
                e => e.into(),
            })?;
        self.replace(&row);
        Ok(row)
    }

    /// Approves or rejects pending booking `id` (an admin `by`). Approval checks the
    /// overlap again (a pending booking already holds its window, so it passes unless the
    /// store was changed behind the server).
    pub async fn decide(&self, id: i64, by: &str, approve: bool, reason: &str) -> ApiResult<BookingRow> {
        if !approve && reason.trim().is_empty() {
            return Err(ApiError::InvalidArgument(
                "say why the booking is rejected (reason): the booker reads it".into(),
            ));
        }
        let _w = self.writer.lock().await;
        let b = self.get(id).await?;
        if b.state != BookingState::Pending {
            return Err(ApiError::FailedPrecondition(format!(
                "{} is {}, not pending: only pending bookings are approved or rejected",
                booking_name(id),
                b.state.as_str()
            )));
        }
        let to = if approve {
            BookingState::Approved
        } else {
            BookingState::Rejected
        };
        let (by, reason) = (by.to_string(), reason.to_string());
        let row = self
            .store
            .call(move |s| s.booking_set_state(id, &[BookingState::Pending], to, &by, &reason))
            .await?;
        self.replace(&row);
        Ok(row)
    }

    /// Bookings of the window `[from, to)` (0: from 7 days ago / to the horizon), filtered.
    pub async fn list(&self, r: &v1::ListBookingsRequest) -> ApiResult<Vec<BookingRow>> {
        let now = unix_now_ms();
        let from = if r.from_unix_ms == 0 {
            now - 7 * DAY_MS
        } else {
            r.from_unix_ms
        };
        let to = if r.to_unix_ms == 0 {
            now + ((self.rules.horizon_days + 8.0) * DAY_MS as f64) as i64
        } else {
            r.to_unix_ms
        };
        if to <= from {
            return Err(ApiError::InvalidArgument(format!(
                "to_unix_ms ({}) is not after from_unix_ms ({})",
                utc(to),
                utc(from)
            )));
        }
        let closed = r.include_closed;
        let rows = self
            .store
            .call(move |s| s.bookings_between(from, to, closed, MAX_LIST))
            .await?;
        Ok(rows
            .into_iter()
            .filter(|b| r.principal.is_empty() || b.principal == r.principal)
            .filter(|b| r.rig_id.is_empty() || b.covers(&r.rig_id) || b.target == r.rig_id)
            .collect())
    }

    /// Whether any booking is approved and not yet ended (the guard has nothing to do
    /// otherwise).
    pub fn any_approved(&self) -> bool {
        self.live().iter().any(|b| b.state == BookingState::Approved)
    }

    /// The approved booking of another principal than `principal` on rig `rig` that
    /// overlaps `[from, to)`, earliest first.
    pub fn barring(&self, rig: &str, principal: &str, from_unix_ms: i64, to_unix_ms: i64) -> Option<BookingRow> {
        self.live()
            .iter()
            .find(|b| {
                b.state == BookingState::Approved
                    && b.principal != principal
                    && b.covers(rig)
                    && b.overlaps(from_unix_ms, to_unix_ms)
            })
            .cloned()
    }

    /// FAILED_PRECONDITION naming the booking when another principal's approved booking
    /// holds one of `rigs` now (admins pass).
    pub fn check_use(&self, rigs: &[String], principal: &str, admin: bool) -> ApiResult<()> {
        if admin {
            return Ok(());
        }
        let now = unix_now_ms();
        for rig in rigs {
            if let Some(b) = self.barring(rig, principal, now, now + 1) {
                return Err(ApiError::FailedPrecondition(format!(
                    "rig {rig} is booked: {}; during it only `{}` (and admins) may use it: pick another rig, or a time after it (pamrc book list)",
                    describe(&b),
                    b.principal
                )));
            }
        }
        Ok(())
    }

    /// The earliest approved booking of another principal on any of `rigs` that begins
    /// within `within` from now or is in force now.
    pub fn next_in_the_way(&self, rigs: &[String], principal: &str, within: Duration) -> Option<BookingRow> {
        let now = unix_now_ms();
        let horizon = now + within.as_millis() as i64;
        rigs.iter()
            .filter_map(|rig| self.barring(rig, principal, now, horizon.max(now + 1)))
            .min_by_key(|b| (b.start_unix_ms, b.id))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_and_weeks_are_the_calendar_s() {
        assert_eq!(utc(0), "1970-01-01 00:00:00 UTC");
        // 2026-12-25 (a Friday) 14:30:05 UTC.
        let t = 1_798_209_005_000;
        assert_eq!(utc(t), "2026-12-25 14:30:05 UTC");
        // Its week began on Monday 2026-12-21.
        assert_eq!(utc(week_start_ms(t)), "2026-12-21 00:00:00 UTC");
        assert_eq!(week_start_ms(week_start_ms(t)), week_start_ms(t));
        assert_eq!(utc(week_start_ms(0)), "1969-12-29 00:00:00 UTC");
        assert_eq!(utc(951_782_400_000), "2000-02-29 00:00:00 UTC");
    }

    #[test]
    fn booking_ids_parse_or_say_what_they_look_like() {
        assert_eq!(parse_booking_id("b3").unwrap(), 3);
        assert_eq!(parse_booking_id("3").unwrap(), 3);
        for bad in ["b0", "x", "q3", ""] {
            assert!(
                parse_booking_id(bad).unwrap_err().message().contains("like b3"),
                "{bad}"
            );
        }
        assert_eq!(Approval::parse("admin").unwrap(), Approval::Admin);
        assert!(Approval::parse("yes").unwrap_err().contains("`auto` or `admin`"));
        let mut r = BookingRules::default();
        assert!(r.check().is_ok());
        r.max_hours_per_week = 0.0;
        assert!(r.check().unwrap_err().contains("--booking-max-hours-per-week"));
    }

    fn request(principal: &str, rig: &str, start: i64, end: i64) -> BookingRequest {
        BookingRequest {
            principal: principal.into(),
            admin: false,
            target: rig.into(),
            rigs: vec![rig.into()],
            start_unix_ms: start,
            end_unix_ms: end,
            note: String::new(),
        }
    }

    #[tokio::test]
    async fn the_rules_refuse_overlaps_the_past_the_horizon_and_extra_hours_and_bar_only_others() {
        let dir = tempfile::tempdir().unwrap();
        let store = StoreHandle::spawn(Store::open(dir.path()).unwrap()).unwrap();
        let rules = BookingRules {
            max_hours_per_week: 3.0,
            horizon_days: 14.0,
            approval: Approval::Auto,
            warn_before: Duration::from_secs(60),
        };
        let b = Bookings::new(store, rules, Vec::new());
        let hour = HOUR_MS as i64;
        // Monday 10:00 UTC of next week.
        let monday = week_start_ms(unix_now_ms()) + 7 * DAY_MS + 10 * hour;
        let first = b.add(request("bob", "sim-0", monday, monday + 2 * hour)).await.unwrap();
        assert_eq!(
            (first.state, first.decided_by.as_str()),
            (BookingState::Approved, "auto")
        );
        let e = b
            .add(request("ana", "sim-0", monday + hour, monday + 3 * hour))
            .await
            .unwrap_err();
        assert!(
            matches!(e, ApiError::FailedPrecondition(_)) && e.message().contains("overlaps"),
            "{e:?}"
        );
        // Another rig at the same time is fine; back to back on the same rig too.
        b.add(request("ana", "sim-1", monday, monday + hour)).await.unwrap();
        b.add(request("ana", "sim-0", monday + 2 * hour, monday + 3 * hour))
            .await
            .unwrap();
        // 2 h held by ana this week: 2 more are over her 3 h.
        let e = b
            .add(request("ana", "sim-1", monday + 5 * hour, monday + 7 * hour))
            .await
            .unwrap_err();
        assert!(matches!(e, ApiError::ResourceExhausted(_)), "{e:?}");
        assert!(
            e.message().contains("4.00 h") && e.message().contains("--booking-max-hours-per-week"),
            "{e:?}"
        );
        // An admin is not bound by the hours.
        let mut big = request("ops", "sim-1", monday + 5 * hour, monday + 10 * hour);
        big.admin = true;
        assert_eq!(b.add(big).await.unwrap().decided_by, "ops");
        let now = unix_now_ms();
        for (r, says) in [
            (
                request("ana", "sim-0", now - DAY_MS, now - DAY_MS + hour),
                "in the past",
            ),
            (
                request("ana", "sim-0", now + 15 * DAY_MS, now + 15 * DAY_MS + hour),
                "beyond the server's horizon",
            ),
            (
                request("ana", "sim-0", monday + 9 * hour, monday + 8 * hour),
                "before it begins",
            ),
            (
                request("ana", "sim-0", now + DAY_MS, now + 9 * DAY_MS),
                "longest booking",
            ),
        ] {
            let e = b.add(r).await.unwrap_err();
            assert!(e.message().contains(says), "{says}: {e:?}");
        }
        // Who is barred: others, not the booker; only while the windows overlap.
        assert!(b.barring("sim-0", "ana", monday, monday + 1).is_some());
        assert!(b.barring("sim-0", "bob", monday, monday + 1).is_none());
        assert!(b.barring("sim-0", "ana", monday - hour, monday).is_none());
        assert!(b.check_use(&["sim-0".into()], "ana", false).is_ok(), "not yet begun");
        // Cancelling: the booker, or an admin with a reason.
        let e = b.cancel(first.id, "ana", false, "").await.unwrap_err();
        assert!(matches!(e, ApiError::PermissionDenied(_)), "{e:?}");
        let e = b.cancel(first.id, "ops", true, "").await.unwrap_err();
        assert!(e.message().contains("say why"), "{e:?}");
        let c = b.cancel(first.id, "ops", true, "rig repair").await.unwrap();
        assert_eq!((c.state, c.reason.as_str()), (BookingState::Cancelled, "rig repair"));
        assert!(b.barring("sim-0", "ana", monday, monday + 1).is_none());
        let e = b.cancel(first.id, "bob", false, "").await.unwrap_err();
        assert!(matches!(e, ApiError::FailedPrecondition(_)), "{e:?}");
    }

    #[test]
    fn overlap_of_half_open_windows() {
        assert_eq!(overlap_ms((0, 10), (5, 20)), 5);
        assert_eq!(overlap_ms((0, 10), (10, 20)), 0);
        assert_eq!(overlap_ms((0, 10), (20, 30)), 0);
    }
}
