//! The `Admin` service: `WhoAmI` for everyone, keys and the audit log for admins (the role
//! is checked by the auth layer before these handlers run).

use std::time::Duration;

use tonic::{Code, Request, Response, Status};

use super::{Api, Target};
use crate::base::model::Role;
use crate::domain::auth::keys::rfc3339;
use crate::state::store::audit::{AuditFilter, AuditRow};
use crate::state::store::keys::KeyRecord;
use pamrc_proto::v1::{self, admin_server};

/// The proto of a key (never its secret: the store has none).
pub fn key_info(k: &KeyRecord) -> v1::KeyInfo {
    v1::KeyInfo {
        id: k.id.clone(),
        name: k.name.clone(),
        role: k.role.to_proto() as i32,
        created_unix_s: k.created_unix_s,
        expires_unix_s: k.expires_unix_s.unwrap_or(0),
        last_used_unix_s: k.last_used_unix_s.unwrap_or(0),
        revoked_unix_s: k.revoked_unix_s.unwrap_or(0),
    }
}

fn audit_entry(r: &AuditRow) -> v1::AuditEntry {
    v1::AuditEntry {
        id: r.id as u64,
        time_unix_s: r.entry.time_unix_ms as f64 / 1e3,
        last_unix_s: r.last_unix_ms as f64 / 1e3,
        count: r.count,
        principal: r.entry.principal.clone(),
        key_id: r.entry.key_id.clone().unwrap_or_default(),
        method: r.entry.method.clone(),
        targets: r.entry.targets.clone(),
        code: r.entry.code as u32,
        code_name: code_name(r.entry.code),
    }
}

fn unix_ms(name: &str, s: f64) -> Result<Option<i64>, Status> {
    if !s.is_finite() || s < 0.0 {
        return Err(Status::invalid_argument(format!(
            "{name} must be a finite number of Unix seconds >= 0, got {s}"
        )));
    }
    Ok((s > 0.0).then_some((s * 1e3) as i64))
}

/// Uppercase words of a code, as gRPC names them (`PERMISSION_DENIED`).
pub fn code_name(code: i32) -> String {
    let name = format!("{:?}", Code::from_i32(code));
    let mut out = String::new();
    for (i, c) in name.chars().enumerate() {
        if c.is_uppercase() && i > 0 {
            out.push('_');
        }
        out.push(c.to_ascii_uppercase());
    }
    out
}

#[tonic::async_trait]
impl admin_server::Admin for Api {
    async fn who_am_i(&self, req: Request<v1::WhoAmIRequest>) -> Result<Response<v1::WhoAmIResponse>, Status> {
        let call = self.begin(&req, Target::Nothing)?;
        let p = call.principal();
        let auth = &self.app.auth;
        Ok(Response::new(v1::WhoAmIResponse {
            principal: p.name().to_string(),
            role: p.role().to_proto() as i32,
            scopes: p.role().scopes().iter().map(|s| s.to_string()).collect(),
            mode: auth.mode().to_proto() as i32,
            key_id: p.key_id().unwrap_or_default().to_string(),
            key_expires_unix_s: p.expires_unix_s().unwrap_or(0),
            warning: auth.warning().unwrap_or_default().to_string(),
            tls: auth.tls(),
        }))
    }

    async fn create_key(&self, req: Request<v1::CreateKeyRequest>) -> Result<Response<v1::CreateKeyResponse>, Status> {
        let call = self.begin(&req, Target::Nothing)?;
        let r = req.into_inner();
        let role = Role::from_proto(r.role)
            .ok_or_else(|| Status::invalid_argument("role must be ROLE_OBSERVER, ROLE_OPERATOR or ROLE_ADMIN"))?;
        let expires = (r.expires_in_s > 0).then(|| Duration::from_secs(r.expires_in_s));
        let (record, secret) = self.app.auth.create_key(&r.name, role, expires).await?;
        call.note([&record.id, &record.name]);
        tracing::info!(key = %record.id, name = %record.name, role = %record.role, "API key created");
        Ok(Response::new(v1::CreateKeyResponse {
            key: Some(key_info(&record)),
            secret,
        }))
    }

    async fn list_keys(&self, req: Request<v1::ListKeysRequest>) -> Result<Response<v1::ListKeysResponse>, Status> {
        self.begin(&req, Target::Nothing)?;
        Ok(Response::new(v1::ListKeysResponse {
            keys: self.app.auth.keys().await?.iter().map(key_info).collect(),
        }))
    }

    async fn revoke_key(&self, req: Request<v1::RevokeKeyRequest>) -> Result<Response<v1::RevokeKeyResponse>, Status> {
        let call = self.begin(&req, Target::Ids(&[&req.get_ref().key]))?;
        let which = req.into_inner().key;
        let revoked = self.app.auth.revoke(&which).await?;
        for k in &revoked {
            call.note([&k.id]);
            tracing::info!(key = %k.id, name = %k.name, at = %rfc3339(k.revoked_unix_s.unwrap_or(0)), "API key revoked");
        }
        Ok(Response::new(v1::RevokeKeyResponse {
            revoked: revoked.iter().map(key_info).collect(),
        }))
    }

    async fn list_audit(&self, req: Request<v1::ListAuditRequest>) -> Result<Response<v1::ListAuditResponse>, Status> {
        self.begin(&req, Target::Nothing)?;
        let r = req.into_inner();
        let some = |s: String| (!s.is_empty()).then_some(s);
        let filter = AuditFilter {
            since_unix_ms: unix_ms("since_unix_s", r.since_unix_s)?,
            until_unix_ms: unix_ms("until_unix_s", r.until_unix_s)?,
            principal: some(r.principal),
            target: some(r.target),
            method: some(r.method),
            limit: r.limit,
        };
        // Everything queued before this call is written first.
        let rows = self
            .app
            .auth
            .store()
            .call(move |s| s.audit(&filter))
            .await
            .map_err(crate::base::ApiError::from)?;
        Ok(Response::new(v1::ListAuditResponse {
            entries: rows.iter().map(audit_entry).collect(),
        }))
    }
}
