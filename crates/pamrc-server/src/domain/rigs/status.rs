//! Each rig's `status` topic (`RigStatus`: events and heartbeats with the rig's counters):
//! the hub keeps its watchdog trips and whether the watchdog holds the safe pressure now,
//! for `RigState` (the dashboard's overview, `/metrics`), and the lease holder the rig
//! reports (any controller on the network: `RigState.controller`).

use std::sync::atomic::Ordering;
use std::sync::Arc;

use zenoh::pubsub::Subscriber;
use zenoh::Wait;

use super::{RigHub, Telemetry};
use crate::base::error::{ApiError, ApiResult};
use pamrc_proto::v1;
use pamrc_rig::topics::RigTopics;
use pamrc_rig::wire as proto;

impl RigHub {
    pub(super) fn subscribe_status_zenoh(&self, id: &str, t: Arc<Telemetry>) -> ApiResult<Subscriber<()>> {
        let topics = RigTopics::new(&self.prefix, id).map_err(|e| ApiError::InvalidArgument(e.to_string()))?;
        let ours = self.holder.clone();
        self.session
            .declare_subscriber(topics.status())
            .callback(move |sample| {
                let Ok(msg) = proto::decode::<v1::RigStatus>("RigStatus", &sample.payload().to_bytes()) else {
                    return;
                };
                if let Some(c) = &msg.counters {
                    // Counters only grow while an agent runs; a restarted agent starts over.
                    t.watchdog_trips.store(c.watchdog_trips, Ordering::Relaxed);
                }
                t.watchdog_tripped.store(msg.watchdog_tripped, Ordering::Relaxed);
                t.set_controller(&msg.lease_holder, &ours);
            })
            .wait()
            .map_err(|e| ApiError::Unavailable(format!("status subscriber for {id}: {e}")))
    }
}
