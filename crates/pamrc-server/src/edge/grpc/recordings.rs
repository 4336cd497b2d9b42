//! The `Recordings` service: list, describe, export, share and delete recordings.

use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};

use super::{Api, Target, EXPORT_CHUNK};
use crate::base::model::Visibility;
use crate::state::recording::stream_file;
use pamrc_proto::v1::{self, recordings_server};

#[tonic::async_trait]
impl recordings_server::Recordings for Api {
    async fn list_recordings(
        &self,
        req: Request<v1::ListRecordingsRequest>,
    ) -> Result<Response<v1::ListRecordingsResponse>, Status> {
        let call = self.begin(&req, Target::Nothing)?;
        Ok(Response::new(v1::ListRecordingsResponse {
            recordings: self.app.recordings_for(call.principal()).await?,
        }))
    }

    async fn describe_recording(
        &self,
        req: Request<v1::DescribeRecordingRequest>,
    ) -> Result<Response<v1::RecordingInfo>, Status> {
        let call = self.begin(&req, Target::Nothing)?;
        Ok(Response::new(
            self.app
                .readable_recording(call.principal(), &req.get_ref().recording_id)
                .await?,
        ))
    }

    type ExportRecordingStream = ReceiverStream<Result<v1::RecordingChunk, Status>>;

    async fn export_recording(
        &self,
        req: Request<v1::ExportRecordingRequest>,
    ) -> Result<Response<Self::ExportRecordingStream>, Status> {
        let call = self.begin(&req, Target::Nothing)?;
        let held = self.stream_slot(&call)?;
        let file = self
            .app
            .export_recording(call.principal(), &call.caller, &req.get_ref().recording_id)
            .await?;
        let (tx, rx) = mpsc::channel(4);
        tokio::task::spawn_blocking(move || {
            let _held = held;
            stream_file(file, EXPORT_CHUNK, |msg| {
                tx.blocking_send(msg.map_err(Status::from)).is_ok()
            });
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    async fn set_recording_visibility(
        &self,
        req: Request<v1::SetRecordingVisibilityRequest>,
    ) -> Result<Response<v1::RecordingInfo>, Status> {
        let call = self.begin(&req, Target::Ids(&[&req.get_ref().recording_id]))?;
        let r = req.get_ref();
        let v = Visibility::from_proto(r.visibility)?;
        Ok(Response::new(
            self.app
                .set_recording_visibility(call.principal(), &r.recording_id, v)
                .await?,
        ))
    }

    async fn delete_recording(
        &self,
        req: Request<v1::DeleteRecordingRequest>,
    ) -> Result<Response<v1::DeleteRecordingResponse>, Status> {
        let call = self.begin(&req, Target::Ids(&[&req.get_ref().recording_id]))?;
        self.app
            .delete_recording(call.principal(), &req.get_ref().recording_id)
            .await?;
        Ok(Response::new(v1::DeleteRecordingResponse {}))
    }
}
