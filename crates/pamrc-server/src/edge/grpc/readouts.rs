//! The `Readouts` service: a session's readout document, putting one, sharing it.

use tonic::{Request, Response, Status};

use super::{Api, Target};
use crate::base::model::Visibility;
use pamrc_proto::v1::{self, readouts_server};

#[tonic::async_trait]
impl readouts_server::Readouts for Api {
    async fn get_readout(&self, req: Request<v1::GetReadoutRequest>) -> Result<Response<v1::ReadoutDocument>, Status> {
        let call = self.begin(&req, Target::Nothing)?;
        Ok(Response::new(
            self.app
                .readout_document(call.principal(), &req.get_ref().session_id, req.get_ref().version)
                .await?,
        ))
    }

    async fn put_readout(&self, req: Request<v1::PutReadoutRequest>) -> Result<Response<v1::ReadoutDocument>, Status> {
        let call = self.begin(&req, Target::Session(&req.get_ref().session_id))?;
        let r = req.into_inner();
        Ok(Response::new(
            self.app.put_readout(&call.acting, &r.session_id, r.json).await?,
        ))
    }

    async fn set_readout_visibility(
        &self,
        req: Request<v1::SetReadoutVisibilityRequest>,
    ) -> Result<Response<v1::SetReadoutVisibilityResponse>, Status> {
        let call = self.begin(&req, Target::Session(&req.get_ref().session_id))?;
        let r = req.get_ref();
        let v = Visibility::from_proto(r.visibility)?;
        let v = self.app.set_readout_visibility(&call.acting, &r.session_id, v)?;
        Ok(Response::new(v1::SetReadoutVisibilityResponse {
            visibility: v.to_proto() as i32,
        }))
    }
}
