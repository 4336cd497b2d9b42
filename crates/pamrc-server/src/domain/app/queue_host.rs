//! The queue's narrow handle on the server: what an item's run needs, and nothing more.

use tokio::sync::{broadcast, mpsc};
use tokio_util::sync::CancellationToken;

use super::sessions::Phases;
use super::App;
use crate::base::error::ApiResult;
use crate::domain::queue::Host;
use crate::domain::sessions::PROTOCOL_BUFFER;
use pamrc_proto::v1;

impl Host for App {
    type Phases = Phases;

    fn rigs(&self) -> Vec<v1::RigState> {
        self.rigs.list()
    }

    fn rig_changes(&self) -> broadcast::Receiver<v1::RigChange> {
        self.rigs.watch()
    }

    fn pool_members(&self, name: &str) -> Vec<String> {
        self.pools.members(&self.rigs, name).unwrap_or_default()
    }

    fn booked(&self, rig: &str, owner: &str, from_unix_ms: i64, to_unix_ms: i64) -> Option<String> {
        self.bookings
            .barring(rig, owner, from_unix_ms, to_unix_ms)
            .map(|b| crate::domain::bookings::describe(&b))
    }

    fn booking_changes(&self) -> broadcast::Receiver<()> {
        self.bookings.changes()
    }

    fn shutdown(&self) -> &CancellationToken {
        &self.shutdown
    }

    async fn create_session(&self, owner: &str, settings: v1::CreateSessionRequest) -> ApiResult<v1::SessionInfo> {
        App::create_session(self, owner.to_string(), false, &settings).await
    }

    async fn phases(&self, owner: &str, session: &str, phases: Vec<v1::Phase>) -> ApiResult<Phases> {
        self.session_phases(owner, session, phases).await
    }

    async fn run_protocol(
        &self,
        owner: &str,
        session: &str,
        phases: Phases,
    ) -> ApiResult<mpsc::Receiver<ApiResult<v1::ProtocolEvent>>> {
        let (tx, rx) = mpsc::channel(PROTOCOL_BUFFER);
        self.sessions
            .run_protocol(session, owner, phases, tx, false, false)
            .await?;
        Ok(rx)
    }

    async fn stop_session(&self, owner: &str, session: &str) -> ApiResult<()> {
        let why = "stopped by the experiment queue (its item was cancelled)".to_string();
        self.sessions.stop(session, owner, why).await.map(|_| ())
    }

    async fn end_session(&self, owner: &str, session: &str) -> ApiResult<()> {
        App::end_session(self, owner, session).await
    }
}
