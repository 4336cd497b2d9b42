//! The minimum role of every RPC (the same table is in `proto/pamrc/v1/*.proto` and the
//! README). A method missing here is refused (a test checks the table against the service
//! descriptors, so a new RPC without a rule fails it).
//!
//! Roles say which calls a principal may make at all; whose session, grant, readout or
//! recording it may act on is checked by the handlers (owner, or an admin with a key).

use std::collections::HashMap;
use std::sync::OnceLock;

use crate::base::model::{scope, Role};

/// The access rule of one RPC.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rule {
    /// Full method path, e.g. `/pamrc.v1.Rigs/SetLoad`.
    pub method: &'static str,
    /// The lowest role that may call it.
    pub role: Role,
    /// The scope it needs (held by that role and those above).
    pub scope: &'static str,
    /// Whether it changes state (then every call is in the audit log).
    pub mutates: bool,
}

const fn read(method: &'static str, scope: &'static str) -> Rule {
    Rule {
        method,
        role: Role::Observer,
        scope,
        mutates: false,
    }
}

const fn write(method: &'static str, scope: &'static str) -> Rule {
    Rule {
        method,
        role: Role::Operator,
        scope,
        mutates: true,
    }
}

const fn admin(method: &'static str, scope: &'static str, mutates: bool) -> Rule {
    Rule {
        method,
        role: Role::Admin,
        scope,
        mutates,
    }
}

/// Every RPC of the pamrc services.
pub const RULES: &[Rule] = &[
    // Rigs
    read("/pamrc.v1.Rigs/ListRigs", scope::READ_RIGS),
    read("/pamrc.v1.Rigs/WatchRigs", scope::READ_RIGS),
    read("/pamrc.v1.Rigs/StreamSamples", scope::READ_RIGS),
    write("/pamrc.v1.Rigs/SetLoad", scope::WRITE_RIGS),
    write("/pamrc.v1.Rigs/AcquireRig", scope::WRITE_RIGS),
    write("/pamrc.v1.Rigs/RenewRig", scope::WRITE_RIGS),
    write("/pamrc.v1.Rigs/ReleaseRig", scope::WRITE_RIGS),
    write("/pamrc.v1.Rigs/ResetRig", scope::WRITE_RIGS),
    write("/pamrc.v1.Rigs/StepRig", scope::WRITE_RIGS),
    // Sessions
    write("/pamrc.v1.Sessions/CreateSession", scope::WRITE_SESSIONS),
    read("/pamrc.v1.Sessions/GetSession", scope::READ_SESSIONS),
    read("/pamrc.v1.Sessions/ListSessions", scope::READ_SESSIONS),
    write("/pamrc.v1.Sessions/Run", scope::WRITE_SESSIONS),
    write("/pamrc.v1.Sessions/Train", scope::WRITE_SESSIONS),
    write("/pamrc.v1.Sessions/SetMode", scope::WRITE_SESSIONS),
    write("/pamrc.v1.Sessions/SetSessionLoad", scope::WRITE_SESSIONS),
    read("/pamrc.v1.Sessions/StreamSteps", scope::READ_SESSIONS),
    read("/pamrc.v1.Sessions/WatchSessions", scope::READ_SESSIONS),
    write("/pamrc.v1.Sessions/RunProtocol", scope::WRITE_SESSIONS),
    write("/pamrc.v1.Sessions/StopSession", scope::WRITE_SESSIONS),
    write("/pamrc.v1.Sessions/DeleteSession", scope::WRITE_SESSIONS),
    // Readouts
    read("/pamrc.v1.Readouts/GetReadout", scope::READ_READOUTS),
    write("/pamrc.v1.Readouts/PutReadout", scope::WRITE_SESSIONS),
    write("/pamrc.v1.Readouts/SetReadoutVisibility", scope::WRITE_VISIBILITY),
    // Analysis
    read("/pamrc.v1.Analysis/ComputeIpc", scope::READ_RECORDINGS),
    read("/pamrc.v1.Analysis/Bifurcation", scope::READ_RECORDINGS),
    // Recordings
    read("/pamrc.v1.Recordings/ListRecordings", scope::READ_RECORDINGS),
    read("/pamrc.v1.Recordings/DescribeRecording", scope::READ_RECORDINGS),
    read("/pamrc.v1.Recordings/ExportRecording", scope::READ_RECORDINGS),
    write("/pamrc.v1.Recordings/SetRecordingVisibility", scope::WRITE_VISIBILITY),
    write("/pamrc.v1.Recordings/DeleteRecording", scope::WRITE_SESSIONS),
    // Queue
    write("/pamrc.v1.Queue/Submit", scope::WRITE_QUEUE),
    read("/pamrc.v1.Queue/List", scope::READ_QUEUE),
    read("/pamrc.v1.Queue/Get", scope::READ_QUEUE),
    write("/pamrc.v1.Queue/Cancel", scope::WRITE_QUEUE),
    admin("/pamrc.v1.Queue/Move", scope::ADMIN_QUEUE, true),
    admin("/pamrc.v1.Queue/Pause", scope::ADMIN_QUEUE, true),
    admin("/pamrc.v1.Queue/Resume", scope::ADMIN_QUEUE, true),
    read("/pamrc.v1.Queue/Watch", scope::READ_QUEUE),
    // Bookings
    write("/pamrc.v1.Bookings/AddBooking", scope::WRITE_BOOKINGS),
    read("/pamrc.v1.Bookings/ListBookings", scope::READ_BOOKINGS),
    write("/pamrc.v1.Bookings/CancelBooking", scope::WRITE_BOOKINGS),
    admin("/pamrc.v1.Bookings/DecideBooking", scope::ADMIN_BOOKINGS, true),
    // Admin
    read("/pamrc.v1.Admin/WhoAmI", scope::READ_STATUS),
    admin("/pamrc.v1.Admin/CreateKey", scope::ADMIN_KEYS, true),
    admin("/pamrc.v1.Admin/ListKeys", scope::ADMIN_KEYS, false),
    admin("/pamrc.v1.Admin/RevokeKey", scope::ADMIN_KEYS, true),
    admin("/pamrc.v1.Admin/ListAudit", scope::ADMIN_AUDIT, false),
];

/// Services every caller may use without a key.
pub const OPEN_PREFIXES: &[&str] = &[
    "/grpc.health.v1.Health/",
    "/grpc.reflection.v1.ServerReflection/",
    "/grpc.reflection.v1alpha.ServerReflection/",
];

/// The rule of method `path`.
pub fn rule(path: &str) -> Option<&'static Rule> {
    static BY_PATH: OnceLock<HashMap<&'static str, &'static Rule>> = OnceLock::new();
    BY_PATH
        .get_or_init(|| RULES.iter().map(|r| (r.method, r)).collect())
        .get(path)
        .copied()
}

/// Whether `path` is open to every caller (health, reflection).
pub fn is_open(path: &str) -> bool {
    OPEN_PREFIXES.iter().any(|p| path.starts_with(p))
}

/// `Rigs.SetLoad` of `/pamrc.v1.Rigs/SetLoad`.
pub fn short_name(path: &str) -> String {
    let p = path.trim_start_matches('/');
    match p.split_once('/') {
        Some((service, method)) => format!("{}.{method}", service.rsplit('.').next().unwrap_or(service)),
        None => p.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;

    #[test]
    fn every_method_of_the_descriptors_has_exactly_one_rule_and_no_rule_is_stale() {
        let set = prost_types::FileDescriptorSet::decode(pamrc_proto::FILE_DESCRIPTOR_SET).unwrap();
        let mut methods = Vec::new();
        for f in &set.file {
            for s in &f.service {
                for m in &s.method {
                    methods.push(format!("/{}.{}/{}", f.package(), s.name(), m.name()));
                }
            }
        }
        methods.sort();
        let mut ruled: Vec<String> = RULES.iter().map(|r| r.method.to_string()).collect();
        ruled.sort();
        assert_eq!(methods, ruled, "every RPC needs exactly one rule in auth::rules::RULES");
        for r in RULES {
            assert!(
                r.role.has(r.scope),
                "{}: role {} lacks scope {}",
                r.method,
                r.role,
                r.scope
            );
            for lower in Role::ALL.into_iter().filter(|x| *x < r.role) {
                assert!(!lower.has(r.scope), "{}: {lower} has {}", r.method, r.scope);
            }
            assert_eq!(
                r.mutates || r.role == Role::Admin,
                r.role >= Role::Operator,
                "{}",
                r.method
            );
        }
        assert_eq!(short_name("/pamrc.v1.Rigs/SetLoad"), "Rigs.SetLoad");
        assert!(is_open("/grpc.health.v1.Health/Check") && !is_open("/pamrc.v1.Rigs/ListRigs"));
    }
}
