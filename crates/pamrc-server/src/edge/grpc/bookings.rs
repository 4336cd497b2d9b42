//! The `Bookings` service: book a rig or a pool for a window, list, cancel, decide (the
//! rules are the domain's, `domain::bookings`).

use tonic::{Request, Response, Status};

use super::{Api, Target};
use crate::domain::bookings::{booking_proto, parse_booking_id};
use pamrc_proto::v1::{self, bookings_server};

#[tonic::async_trait]
impl bookings_server::Bookings for Api {
    async fn add_booking(&self, req: Request<v1::AddBookingRequest>) -> Result<Response<v1::Booking>, Status> {
        let call = self.begin(&req, Target::Ids(&[&req.get_ref().target]))?;
        let p = call.principal();
        let booking = self
            .app
            .add_booking(p.name(), p.overrides_owners(), req.get_ref())
            .await?;
        call.note([&booking.booking_id]);
        Ok(Response::new(booking))
    }

    async fn list_bookings(
        &self,
        req: Request<v1::ListBookingsRequest>,
    ) -> Result<Response<v1::ListBookingsResponse>, Status> {
        self.begin(&req, Target::Nothing)?;
        let rows = self.app.bookings.list(req.get_ref()).await?;
        Ok(Response::new(v1::ListBookingsResponse {
            bookings: rows.iter().map(booking_proto).collect(),
            rules: Some(self.app.bookings.rules().to_proto()),
        }))
    }

    async fn cancel_booking(&self, req: Request<v1::CancelBookingRequest>) -> Result<Response<v1::Booking>, Status> {
        let call = self.begin(&req, Target::Ids(&[&req.get_ref().booking_id]))?;
        let r = req.get_ref();
        let id = parse_booking_id(&r.booking_id)?;
        let p = call.principal();
        let row = self
            .app
            .bookings
            .cancel(id, p.name(), p.overrides_owners(), &r.reason)
            .await?;
        Ok(Response::new(booking_proto(&row)))
    }

    async fn decide_booking(&self, req: Request<v1::DecideBookingRequest>) -> Result<Response<v1::Booking>, Status> {
        let call = self.begin(&req, Target::Ids(&[&req.get_ref().booking_id]))?;
        let r = req.get_ref();
        let id = parse_booking_id(&r.booking_id)?;
        let row = self
            .app
            .bookings
            .decide(id, call.principal().name(), r.approve, &r.reason)
            .await?;
        Ok(Response::new(booking_proto(&row)))
    }
}
