//! Access control of the rig network: the `access_control` block of a lab router's zenoh
//! configuration, built from the keys of [`crate::topics`], and the certificate common names
//! its subjects match.
//!
//! zenoh enforces the block at the router, per link, on what enters the router from a node
//! (`ingress`) and what leaves it towards a node (`egress`); everything not allowed is
//! denied (`default_permission: deny`). A node is known by the common name of the client
//! certificate it showed on its mutual-TLS link ([`Role::common_name`]). Under
//! [`LabAcl::access_control`]:
//!
//! - rig `R` publishes only `R/samples` and `R/status`, declares only its own liveliness
//!   token `R/alive` and queryables `R/info|lease|reset` (and answers on them), and
//!   receives only `R/command` and the queries on its own queryables;
//! - servers alone publish commands and send queries to the rigs' `info`, `lease` and
//!   `reset`; they subscribe to every rig's samples, status and presence;
//! - observers (dashboards) subscribe to samples, status and presence, and may read a
//!   rig's `info` (what its sensors are); nothing else.
//!
//! A link whose certificate matches no subject (or a plain TCP link, which has none) gets
//! nothing through at all.

use serde_json::{json, Value};

use super::topics::{self, BadName, RigTopics};

/// What a certificate is for; its common name is `{role}:{name}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Role {
    /// A rig agent (`pamrc rig sim`, a hardware agent): its name is the rig id.
    Rig,
    /// A `pamrc serve` server: commands rigs and holds their leases.
    Server,
    /// A dashboard or any read-only subscriber.
    Observer,
    /// A zenoh router: the listening side of the links (its certificate carries the names
    /// and addresses the nodes connect to).
    Router,
}

impl Role {
    /// Every role, in a fixed order.
    pub const ALL: [Role; 4] = [Role::Rig, Role::Server, Role::Observer, Role::Router];

    /// The role's name, as in common names and `pamrc certs issue --role`.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Rig => "rig",
            Role::Server => "server",
            Role::Observer => "observer",
            Role::Router => "router",
        }
    }

    /// The certificate common name of `name` in this role: `rig:rig-a`, `server:lab-server`.
    /// The role is part of the name, so a server called like a rig is never taken for it.
    pub fn common_name(self, name: &str) -> String {
        format!("{}:{name}", self.as_str())
    }

    /// The role and name of a common name written by [`Role::common_name`].
    pub fn parse_common_name(cn: &str) -> Option<(Role, &str)> {
        let (role, name) = cn.split_once(':')?;
        let role = Role::ALL.into_iter().find(|r| r.as_str() == role)?;
        topics::check_name(name).ok()?;
        Some((role, name))
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Who is on a lab's rig network.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct LabAcl {
    /// Key prefix of the rig protocol.
    pub prefix: String,
    /// Rig ids (each with a `rig:` certificate).
    pub rigs: Vec<String>,
    /// Server names (each with a `server:` certificate).
    pub servers: Vec<String>,
    /// Observer names (each with an `observer:` certificate).
    pub observers: Vec<String>,
}

/// One rule: `messages` on `key_exprs`, in the direction(s) `flows`, allowed.
fn rule(id: &str, flows: &[&str], messages: &[&str], key_exprs: &[String]) -> Value {
    json!({
        "id": id,
        "messages": messages,
        "flows": flows,
        "permission": "allow",
        "key_exprs": key_exprs,
    })
}

const INGRESS: &[&str] = &["ingress"];
const EGRESS: &[&str] = &["egress"];

/// The keys of one rig certificate: its rig id's and its members' (`ID/*/samples`, ...),
/// two key expressions each.
struct Own(RigTopics);

impl Own {
    fn both(k: String) -> [String; 2] {
        let member = match k.rsplit_once('/') {
            Some((head, last)) => format!("{head}/*/{last}"),
            None => k.clone(),
        };
        [k, member]
    }
    fn samples(&self) -> [String; 2] {
        Self::both(self.0.samples())
    }
    fn status(&self) -> [String; 2] {
        Self::both(self.0.status())
    }
    fn alive(&self) -> [String; 2] {
        Self::both(self.0.alive())
    }
    fn info(&self) -> [String; 2] {
        Self::both(self.0.info())
    }
    fn lease(&self) -> [String; 2] {
        Self::both(self.0.lease())
    }
    fn reset(&self) -> [String; 2] {
        Self::both(self.0.reset())
    }
    fn command(&self) -> [String; 2] {
        Self::both(self.0.command())
    }
}

/// The key expressions of several [`Own`] pairs, flat.
fn keys<const N: usize>(pairs: [[String; 2]; N]) -> Vec<String> {
    pairs.into_iter().flatten().collect()
}

impl LabAcl {
    /// The `access_control` block (enabled, default deny) for these nodes, as JSON that
    /// zenoh's configuration accepts under `access_control`.
    pub fn access_control(&self) -> Result<Value, BadName> {
        let mut rules = Vec::new();
        let mut subjects = Vec::new();
        let mut policies = Vec::new();

        for rig in &self.rigs {
            // One chunk: the id is also the certificate's common name (`rig:rig-a`). Its
            // rules cover the members under it too: an arm served as `arm-1` (one process,
            // one certificate) runs its muscles `arm-1/flexor` and `arm-1/extensor`.
            topics::check_name(rig)?;
            let t = Own(RigTopics::new(&self.prefix, rig)?);
            let id = |what: &str| format!("rig/{rig}/{what}");
            let mine = [
                // Its telemetry: what every controller and dashboard reads.
                rule(&id("publish"), INGRESS, &["put"], &keys([t.samples(), t.status()])),
                // Its presence: a rig can only say that it itself is alive.
                rule(&id("presence"), INGRESS, &["liveliness_token"], &keys([t.alive()])),
                // Its queryables, and its answers on them.
                rule(
                    &id("serve"),
                    INGRESS,
                    &["declare_queryable", "reply"],
                    &keys([t.info(), t.lease(), t.reset()]),
                ),
                // Its command subscription, and the commands themselves on the way to it.
                rule(&id("listen"), INGRESS, &["declare_subscriber"], &keys([t.command()])),
                rule(&id("commanded"), EGRESS, &["put"], &keys([t.command()])),
                // The queries on its own queryables reach it.
                rule(
                    &id("queried"),
                    EGRESS,
                    &["query"],
                    &keys([t.info(), t.lease(), t.reset()]),
                ),
                // Its publishers learn who subscribes to its samples and status (zenoh
                // sends a publication only where a subscriber is declared).
                rule(
                    &id("matching"),
                    EGRESS,
                    &["declare_subscriber"],
                    &keys([t.samples(), t.status()]),
                ),
            ];
            policies.push(json!({
                "id": format!("rig/{rig}"),
                "rules": mine.iter().map(|r| r["id"].clone()).collect::<Vec<_>>(),
                "subjects": [format!("rig/{rig}")],
            }));
            rules.extend(mine);
            subjects.push(json!({
                "id": format!("rig/{rig}"),
                "cert_common_names": [Role::Rig.common_name(rig)],
            }));
        }

        let any = RigTopics::any(&self.prefix)?;
        let queryables = [any.info(), any.lease(), any.reset()];
        // Shared by servers and observers: telemetry and presence of every rig.
        let watch = [
            rule(
                "telemetry/subscribe",
                INGRESS,
                &["declare_subscriber"],
                &[any.samples(), any.status()],
            ),
            rule("telemetry/deliver", EGRESS, &["put"], &[any.samples(), any.status()]),
            rule(
                "presence/watch",
                INGRESS,
                &["declare_liveliness_subscriber", "liveliness_query"],
                &[any.alive()],
            ),
            rule("presence/deliver", EGRESS, &["liveliness_token"], &[any.alive()]),
        ];
        let watch_ids: Vec<Value> = watch.iter().map(|r| r["id"].clone()).collect();
        let (has_servers, has_observers) = (!self.servers.is_empty(), !self.observers.is_empty());
        if has_servers || has_observers {
            rules.extend(watch);
        }

        if has_servers {
            for name in &self.servers {
                topics::check_name(name)?;
            }
            let control = [
                // Commands to any rig: the rig still checks the lease in each one.
                rule("server/command", INGRESS, &["put"], &[any.command()]),
                // Info, lease and reset queries to any rig, and their answers.
                rule("server/query", INGRESS, &["query"], &queryables),
                rule("server/replies", EGRESS, &["reply"], &queryables),
                // The server's command publishers learn which rigs subscribe, and its
                // queries which rigs serve.
                rule("server/matching", EGRESS, &["declare_subscriber"], &[any.command()]),
                rule("server/queryables", EGRESS, &["declare_queryable"], &queryables),
            ];
            let mut ids: Vec<Value> = control.iter().map(|r| r["id"].clone()).collect();
            ids.extend(watch_ids.iter().cloned());
            rules.extend(control);
            subjects.push(json!({
                "id": "servers",
                "cert_common_names": self.servers.iter().map(|s| Role::Server.common_name(s)).collect::<Vec<_>>(),
            }));
            policies.push(json!({ "id": "servers", "rules": ids, "subjects": ["servers"] }));
        }

        if has_observers {
            for name in &self.observers {
                topics::check_name(name)?;
            }
            // A dashboard may read what a rig's sensors are; not its lease, not reset it.
            let read = [
                rule("observer/info", INGRESS, &["query"], &[any.info()]),
                rule(
                    "observer/info-replies",
                    EGRESS,
                    &["reply", "declare_queryable"],
                    &[any.info()],
                ),
            ];
            let mut ids: Vec<Value> = read.iter().map(|r| r["id"].clone()).collect();
            ids.extend(watch_ids);
            rules.extend(read);
            subjects.push(json!({
                "id": "observers",
                "cert_common_names": self.observers.iter().map(|s| Role::Observer.common_name(s)).collect::<Vec<_>>(),
            }));
            policies.push(json!({ "id": "observers", "rules": ids, "subjects": ["observers"] }));
        }

        Ok(json!({
            "enabled": true,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lab() -> LabAcl {
        LabAcl {
            prefix: "pamrc".into(),
            rigs: vec!["rig-a".into(), "rig-b".into()],
            servers: vec!["lab-server".into()],
            observers: vec!["dashboard".into()],
        }
    }

    fn rules_of<'a>(acl: &'a Value, policy: &str) -> Vec<&'a Value> {
        let ids: Vec<&Value> = acl["policies"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["id"] == policy)
            .unwrap()["rules"]
            .as_array()
            .unwrap()
            .iter()
            .collect();
        acl["rules"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| ids.contains(&&r["id"]))
            .collect()
    }

    /// (flow, message, key) triples a policy allows.
    fn allowed(acl: &Value, policy: &str) -> Vec<(String, String, String)> {
        let mut out = Vec::new();
        for r in rules_of(acl, policy) {
            for f in r["flows"].as_array().unwrap() {
                for m in r["messages"].as_array().unwrap() {
                    for k in r["key_exprs"].as_array().unwrap() {
                        out.push((
                            f.as_str().unwrap().into(),
                            m.as_str().unwrap().into(),
                            k.as_str().unwrap().into(),
                        ));
                    }
                }
            }
        }
        out
    }

    fn has(v: &[(String, String, String)], f: &str, m: &str, k: &str) -> bool {
        v.iter().any(|(a, b, c)| a == f && b == m && c == k)
    }

    #[test]
    fn a_rig_may_publish_and_receive_only_its_own_keys() {
        let acl = lab().access_control().unwrap();
        let a = allowed(&acl, "rig/rig-a");
        assert!(has(&a, "ingress", "put", "pamrc/rigs/rig-a/samples"));
        assert!(has(&a, "ingress", "liveliness_token", "pamrc/rigs/rig-a/alive"));
        assert!(has(&a, "egress", "put", "pamrc/rigs/rig-a/command"));
        assert!(has(&a, "egress", "query", "pamrc/rigs/rig-a/lease"));
        assert!(
            !has(&a, "ingress", "put", "pamrc/rigs/rig-a/command"),
            "a rig does not command"
        );
        assert!(
            !has(&a, "ingress", "query", "pamrc/rigs/rig-a/lease"),
            "nor ask for leases"
        );
        for (_, _, key) in &a {
            assert!(key.starts_with("pamrc/rigs/rig-a/"), "{key} is not rig-a's");
        }
        let subject = acl["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["id"] == "rig/rig-a")
            .unwrap();
        assert_eq!(subject["cert_common_names"], json!(["rig:rig-a"]));
    }

    #[test]
    fn only_servers_command_and_observers_only_watch() {
        let acl = lab().access_control().unwrap();
        let s = allowed(&acl, "servers");
        assert!(has(&s, "ingress", "put", "pamrc/rigs/**/command"));
        assert!(has(&s, "ingress", "query", "pamrc/rigs/**/lease"));
        assert!(has(
            &s,
            "ingress",
            "declare_liveliness_subscriber",
            "pamrc/rigs/**/alive"
        ));
        let o = allowed(&acl, "observers");
        assert!(has(&o, "ingress", "declare_subscriber", "pamrc/rigs/**/samples"));
        assert!(has(&o, "ingress", "query", "pamrc/rigs/**/info"));
        for (flow, message, key) in &o {
            if flow == "ingress" {
                assert!(
                    message.starts_with("declare_") || message == "liveliness_query" || key.ends_with("/info"),
                    "an observer may not send {message} on {key}"
                );
                assert_ne!(message, "put");
            }
        }
        assert_eq!(acl["default_permission"], "deny");
        assert_eq!(acl["enabled"], true);
    }

    #[test]
    fn a_rig_certificate_covers_the_members_under_its_id_and_nobody_else_s() {
        let l = LabAcl {
            prefix: "pamrc".into(),
            rigs: vec!["arm-1".into(), "rig-a".into()],
            servers: vec!["s".into()],
            observers: vec![],
        };
        let acl = l.access_control().unwrap();
        let arm = allowed(&acl, "rig/arm-1");
        // The arm's process (certificate rig:arm-1) publishes and serves for its muscles.
        assert!(has(&arm, "ingress", "put", "pamrc/rigs/arm-1/*/samples"));
        assert!(has(&arm, "ingress", "liveliness_token", "pamrc/rigs/arm-1/*/alive"));
        assert!(has(&arm, "egress", "put", "pamrc/rigs/arm-1/*/command"));
        assert!(has(&arm, "ingress", "put", "pamrc/rigs/arm-1/samples"));
        // Nothing of another rig, nor of a rig whose id merely starts alike.
        assert!(
            arm.iter().all(|(_, _, k)| k.starts_with("pamrc/rigs/arm-1/")),
            "{arm:?}"
        );
        let a = allowed(&acl, "rig/rig-a");
        assert!(a.iter().all(|(_, _, k)| k.starts_with("pamrc/rigs/rig-a/")), "{a:?}");
    }

    #[test]
    fn bad_names_and_common_names_are_refused() {
        let mut l = lab();
        l.rigs.push("a/b".into());
        assert!(l.access_control().is_err());
        let mut l = lab();
        l.servers.push("x*".into());
        assert!(l.access_control().is_err());
        assert_eq!(Role::parse_common_name("rig:rig-a"), Some((Role::Rig, "rig-a")));
        assert_eq!(Role::parse_common_name("server:s1"), Some((Role::Server, "s1")));
        assert_eq!(Role::parse_common_name("admin:x"), None);
        assert_eq!(Role::parse_common_name("rig:"), None);
        assert_eq!(Role::parse_common_name("rig-a"), None);
    }

    #[test]
    fn zenoh_accepts_the_block() {
        let acl = lab().access_control().unwrap();
        let mut config = zenoh::Config::default();
        config.insert_json5("access_control", &acl.to_string()).unwrap();
        assert_eq!(config.get_json("access_control/enabled").unwrap(), "true");
    }
}
