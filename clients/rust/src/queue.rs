//! The experiment queue (`Queue` service): submit a protocol for some rigs, find its
//! results and recording later, however many others queued theirs.
//!
//! ```no_run
//! # async fn demo(client: pamrc_client::Client) -> Result<(), pamrc_client::Error> {
//! let protocol = pamrc_client::protocol::from_file("examples/protocols/protocol-a.json".as_ref())
//!     .map_err(|e| pamrc_client::Error::Invalid(e.to_string()))?;
//! let item = client.queue().submit(protocol, &["sim-0"], "night run").await?;
//! let done = item.wait(std::time::Duration::from_secs(3600)).await?;
//! println!("{} {:?}", done.item_id, item.results().await?);
//! let parquet = item.recording().await?;
//! # Ok(()) }
//! ```

use std::time::Duration;

use tokio_stream::StreamExt;
use tonic::Streaming;

use crate::{proto, req, Client, Error, Result};

/// The queue of one server.
#[derive(Debug, Clone)]
pub struct Queue {
    client: Client,
}

/// Whether `state` (a `QueueItemState` value) will not change again.
pub fn is_finished(state: i32) -> bool {
    use proto::QueueItemState as S;
    matches!(
        S::try_from(state),
        Ok(S::Done | S::Failed | S::Cancelled | S::Interrupted)
    )
}

impl Client {
    /// The experiment queue.
    pub fn queue(&self) -> Queue {
        Queue { client: self.clone() }
    }
}

impl Queue {
    fn q(&self) -> proto::queue_client::QueueClient<crate::Svc> {
        self.client.queue.clone()
    }

    /// Queues `protocol` on `rigs` (empty: the protocol's own) with `label` (empty: the
    /// protocol's).
    pub async fn submit(&self, protocol: proto::Protocol, rigs: &[&str], label: &str) -> Result<QueueItem> {
        let r = proto::SubmitRequest {
            protocol: Some(protocol),
            rig_ids: rigs.iter().map(|s| s.to_string()).collect(),
            label: label.to_string(),
        };
        let out = self.q().submit(req(r, self.client.timeout)).await?.into_inner();
        let item = out
            .item
            .ok_or_else(|| Error::Invalid("the server's Submit answer has no item".into()))?;
        Ok(QueueItem {
            queue: self.clone(),
            position: out.position,
            item,
        })
    }

    /// Items (queued and running in order, then the newest finished) and the rigs.
    pub async fn list(&self, request: proto::ListQueueRequest) -> Result<proto::ListQueueResponse> {
        Ok(self.q().list(req(request, self.client.timeout)).await?.into_inner())
    }

    /// Item `id` (with its protocol).
    pub async fn get(&self, id: &str) -> Result<proto::QueueItem> {
        let r = proto::GetQueueItemRequest { item_id: id.into() };
        Ok(self.q().get(req(r, self.client.timeout)).await?.into_inner())
    }

    /// A handle on item `id`.
    pub async fn item(&self, id: &str) -> Result<QueueItem> {
        let item = self.get(id).await?;
        Ok(QueueItem {
            queue: self.clone(),
            position: item.position,
            item,
        })
    }

    /// Cancels item `id` (own items; an admin any, with a reason).
    pub async fn cancel(&self, id: &str, reason: &str) -> Result<proto::QueueItem> {
        let r = proto::CancelQueueItemRequest {
            item_id: id.into(),
            reason: reason.into(),
        };
        Ok(self.q().cancel(req(r, self.client.timeout)).await?.into_inner())
    }

    /// Moves queued item `id` to `position` among the queued items (0 = front). admin.
    pub async fn move_item(&self, id: &str, position: u32) -> Result<proto::QueueItem> {
        let r = proto::MoveQueueItemRequest {
            item_id: id.into(),
            position,
        };
        Ok(self.q().r#move(req(r, self.client.timeout)).await?.into_inner())
    }

    /// Stops starting items on `rig`. admin.
    pub async fn pause(&self, rig: &str, reason: &str) -> Result<proto::QueueRig> {
        let r = proto::PauseQueueRequest {
            rig_id: rig.into(),
            reason: reason.into(),
        };
        Ok(self.q().pause(req(r, self.client.timeout)).await?.into_inner())
    }

    /// Starts items on `rig` again. admin.
    pub async fn resume(&self, rig: &str) -> Result<proto::QueueRig> {
        let r = proto::ResumeQueueRequest { rig_id: rig.into() };
        Ok(self.q().resume(req(r, self.client.timeout)).await?.into_inner())
    }

    /// The queue now, then every change (`after_seq` > 0 also replays the stored
    /// transitions after it). The stream has no deadline.
    pub async fn watch(&self, after_seq: u64) -> Result<Streaming<proto::QueueEvent>> {
        let r = proto::WatchQueueRequest { after_seq };
        Ok(self.q().watch(r).await?.into_inner())
    }
}

/// A submitted item.
#[derive(Debug, Clone)]
pub struct QueueItem {
    queue: Queue,
    /// Its position when submitted (1 = next).
    pub position: u32,
    /// The item as last seen.
    pub item: proto::QueueItem,
}

impl QueueItem {
    /// Its id (`q12`).
    pub fn id(&self) -> &str {
        &self.item.item_id
    }

    /// The item now.
    pub async fn refresh(&self) -> Result<proto::QueueItem> {
        self.queue.get(&self.item.item_id).await
    }

    /// Waits until the item is done, failed, cancelled or interrupted (at most `timeout`)
    /// and returns it then.
    pub async fn wait(&self, timeout: Duration) -> Result<proto::QueueItem> {
        let id = self.item.item_id.clone();
        let fut = async {
            // Watch first, then look: a transition between the two is not missed.
            let mut events = self.queue.watch(0).await?;
            let now = self.refresh().await?;
            if is_finished(now.state) {
                return Ok(now);
            }
            while let Some(e) = events.next().await {
                if let Some(proto::queue_event::Event::Transition(t)) = e?.event {
                    if t.item_id == id && is_finished(t.to) {
                        return self.refresh().await;
                    }
                }
            }
            Err(Error::Invalid(format!(
                "the queue's watch stream ended before {id} finished"
            )))
        };
        tokio::time::timeout(timeout, fut)
            .await
            .map_err(|_| Error::Invalid(format!("{id} did not finish within {timeout:?}")))?
    }

    /// Its phase results (train reports, NMSE), as kept after its session ended.
    pub async fn results(&self) -> Result<Vec<proto::PhaseResult>> {
        Ok(self.refresh().await?.results)
    }

    /// Its recording, as the bytes of one Parquet file.
    pub async fn recording(&self) -> Result<Vec<u8>> {
        let item = self.refresh().await?;
        if item.recording_id.is_empty() {
            return Err(Error::Invalid(format!(
                "{} has no recording yet (it has not started)",
                item.item_id
            )));
        }
        self.queue.client.export_recording(&item.recording_id).await
    }

    /// Cancels it.
    pub async fn cancel(&self) -> Result<proto::QueueItem> {
        self.queue.cancel(&self.item.item_id, "").await
    }
}
