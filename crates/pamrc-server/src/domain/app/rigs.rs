//! A rig's load, set by the holder of its grant or of its session.

use super::{Acting, App};
use crate::base::error::ApiResult;
use pamrc_core::session::LoadSchedule;

impl App {
    /// Sets the load of rig `rig` from its next step (`Rigs.SetLoad`, the dashboard's load
    /// control): through its session when one uses it (that rig alone: the session's other
    /// rigs keep their loads), else on the granted rig. Returns the step it applies from.
    pub async fn set_rig_load(&self, acting: &Acting, rig: &str, load_n: f64) -> ApiResult<u64> {
        match self.rigs.set_load(rig, &acting.name, load_n)? {
            Some(session) => {
                self.sessions
                    .set_rig_load(&session, &acting.name, rig, LoadSchedule::constant(load_n))
                    .await
            }
            None => Ok(self.rigs.next_seq(rig)),
        }
    }
}
