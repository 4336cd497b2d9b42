//! The `Analysis` service: IPC and bifurcation diagrams, on the job pool.

use tonic::{Request, Response, Status};

use super::{Api, Target};
use pamrc_proto::v1::{self, analysis_server};

#[tonic::async_trait]
impl analysis_server::Analysis for Api {
    async fn compute_ipc(&self, req: Request<v1::IpcRequest>) -> Result<Response<v1::IpcResponse>, Status> {
        let call = self.begin(&req, Target::Nothing)?;
        Ok(Response::new(
            self.app.ipc(call.principal(), &call.caller, req.into_inner()).await?,
        ))
    }

    async fn bifurcation(
        &self,
        req: Request<v1::BifurcationRequest>,
    ) -> Result<Response<v1::BifurcationResponse>, Status> {
        let call = self.begin(&req, Target::Nothing)?;
        Ok(Response::new(
            self.app
                .recording_bifurcation(call.principal(), &call.caller, req.into_inner())
                .await?,
        ))
    }
}
