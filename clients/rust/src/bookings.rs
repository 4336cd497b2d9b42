//! Bookings (`Bookings` service): reserve a rig, or every rig of a pool, for a window.
//!
//! ```no_run
//! # async fn demo(client: pamrc_client::Client) -> Result<(), pamrc_client::Error> {
//! let hour_ms = 3_600_000;
//! let start = 1_798_207_200_000; // 2026-12-25 14:00 UTC
//! let b = client.bookings().add("pool:pam-std", start, start + 2 * hour_ms, "class").await?;
//! println!("{} {:?}", b.booking_id, b.rig_ids);
//! # Ok(()) }
//! ```

use crate::{proto, req, Client, Result};

/// The bookings of one server.
#[derive(Debug, Clone)]
pub struct Bookings {
    client: Client,
}

impl Client {
    /// The bookings.
    pub fn bookings(&self) -> Bookings {
        Bookings { client: self.clone() }
    }
}

impl Bookings {
    fn b(&self) -> proto::bookings_client::BookingsClient<crate::Svc> {
        self.client.bookings.clone()
    }

    /// Books `target` (a rig id or `pool:NAME`) for `[start, end)`, Unix ms.
    pub async fn add(&self, target: &str, start_unix_ms: i64, end_unix_ms: i64, note: &str) -> Result<proto::Booking> {
        let r = proto::AddBookingRequest {
            target: target.to_string(),
            start_unix_ms,
            end_unix_ms,
            note: note.to_string(),
        };
        Ok(self.b().add_booking(req(r, self.client.timeout)).await?.into_inner())
    }

    /// Bookings and the server's rules (`request` filters; the default: from a week ago to
    /// the horizon, live ones).
    pub async fn list(&self, request: proto::ListBookingsRequest) -> Result<proto::ListBookingsResponse> {
        Ok(self
            .b()
            .list_bookings(req(request, self.client.timeout))
            .await?
            .into_inner())
    }

    /// Cancels booking `id` (yours; an admin any, with a reason).
    pub async fn cancel(&self, id: &str, reason: &str) -> Result<proto::Booking> {
        let r = proto::CancelBookingRequest {
            booking_id: id.to_string(),
            reason: reason.to_string(),
        };
        Ok(self.b().cancel_booking(req(r, self.client.timeout)).await?.into_inner())
    }

    /// Approves (or, with `approve` false, rejects with `reason`) pending booking `id`. admin.
    pub async fn decide(&self, id: &str, approve: bool, reason: &str) -> Result<proto::Booking> {
        let r = proto::DecideBookingRequest {
            booking_id: id.to_string(),
            approve,
            reason: reason.to_string(),
        };
        Ok(self.b().decide_booking(req(r, self.client.timeout)).await?.into_inner())
    }
}
