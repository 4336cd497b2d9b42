//! Pools of equivalent rigs (`pamrc serve --pool pam-std=sim-0,sim-1,lab/rig-3`): rigs with
//! the same sensors, L, τ, timing, pressure and load limits, so that a session, a protocol
//! or a queue item may ask for `pool:NAME` in its rig ids (one entry per rig it wants) and
//! run on whichever members are free first.
//!
//! The pool's reference is its first member as the server saw it at start
//! ([`Pools::check_at_start`]: every member must be online by then and equal to it, or the
//! server does not start, naming what differs). A member that later shows another
//! description (a reset to another τ, a replaced agent) is left out of the pool until it
//! matches again; [`Pools::view`] says why.

use std::collections::BTreeMap;
use std::sync::{Mutex, PoisonError};
use std::time::Duration;

use super::RigHub;
use crate::base::error::{ApiError, ApiResult};
use pamrc_proto::v1;
use pamrc_rig::RigInfo;

/// The prefix of a rig id entry that asks for a pool's rig.
pub const POOL_PREFIX: &str = "pool:";

/// The pool named by a rig id entry (`pool:pam-std` → `pam-std`), if it names one.
pub fn pool_name(entry: &str) -> Option<&str> {
    entry.strip_prefix(POOL_PREFIX)
}

/// A pool as configured.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PoolSpec {
    /// Its name.
    pub name: String,
    /// Its rigs, in the order they are tried.
    pub members: Vec<String>,
}

impl PoolSpec {
    /// Parses `NAME=RIG,RIG,...` (the `--pool` flag).
    pub fn parse(s: &str) -> Result<Self, String> {
        let (name, members) = s
            .split_once('=')
            .ok_or_else(|| format!("pool `{s}` is not NAME=RIG,RIG,... (e.g. pam-std=sim-0,sim-1)"))?;
        let name = name.trim();
        let ok_name = name.chars().next().is_some_and(|c| c.is_ascii_alphanumeric())
            && name.chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c));
        if !ok_name {
            return Err(format!(
                "pool name `{name}` must begin with a letter or digit and hold only letters, digits, '.', '_' and '-'"
            ));
        }
        let members: Vec<String> = members
            .split(',')
            .map(str::trim)
            .filter(|m| !m.is_empty())
            .map(str::to_string)
            .collect();
        if members.is_empty() {
            return Err(format!("pool `{name}` names no rigs: give NAME=RIG,RIG,..."));
        }
        if let Some(m) = members.iter().find(|m| m.starts_with(POOL_PREFIX)) {
            return Err(format!(
                "pool `{name}` names `{m}`: a pool's members are rigs, not pools"
            ));
        }
        for (i, m) in members.iter().enumerate() {
            if members[..i].contains(m) {
                return Err(format!("pool `{name}` names rig {m} twice"));
            }
        }
        Ok(Self {
            name: name.to_string(),
            members,
        })
    }
}

/// What differs between two rigs' descriptions (empty: equivalent): sensors, L, τ, timing,
/// pressure and load limits.
pub fn differences(reference: &RigInfo, other: &RigInfo) -> Vec<String> {
    let mut out = Vec::new();
    let names = |i: &RigInfo| {
        i.sensors
            .iter()
            .map(|s| format!("{} [{}]", s.name, s.unit))
            .collect::<Vec<_>>()
            .join(", ")
    };
    if reference.sensors != other.sensors {
        out.push(format!("sensors {} vs {}", names(other), names(reference)));
    }
    if reference.subsamples != other.subsamples {
        out.push(format!("L {} vs {}", other.subsamples, reference.subsamples));
    }
    if reference.tau_s != other.tau_s {
        out.push(format!("tau {} s vs {} s", other.tau_s, reference.tau_s));
    }
    if reference.timing != other.timing {
        out.push(format!("timing {:?} vs {:?}", other.timing, reference.timing));
    }
    if reference.pressure_limits_mpa != other.pressure_limits_mpa {
        out.push(format!(
            "pressure limits {:?} MPa vs {:?} MPa",
            other.pressure_limits_mpa, reference.pressure_limits_mpa
        ));
    }
    if reference.load_limits_n != other.load_limits_n {
        out.push(format!(
            "load limits {:?} N vs {:?} N",
            other.load_limits_n, reference.load_limits_n
        ));
    }
    out
}

/// The server's pools and their reference descriptions.
#[derive(Debug, Default)]
pub struct Pools {
    specs: Vec<PoolSpec>,
    /// Each pool's reference (its first member at start), by pool name.
    reference: Mutex<BTreeMap<String, RigInfo>>,
}

impl Pools {
    /// Pools `specs` (names must differ); no reference yet ([`Pools::check_at_start`]).
    pub fn new(specs: Vec<PoolSpec>) -> Result<Self, String> {
        for (i, p) in specs.iter().enumerate() {
            if specs[..i].iter().any(|q| q.name == p.name) {
                return Err(format!("pool `{}` is configured twice", p.name));
            }
        }
        Ok(Self {
            specs,
            reference: Mutex::new(BTreeMap::new()),
        })
    }

    /// The configured pools.
    pub fn specs(&self) -> &[PoolSpec] {
        &self.specs
    }

    fn spec(&self, name: &str) -> ApiResult<&PoolSpec> {
        self.specs.iter().find(|p| p.name == name).ok_or_else(|| {
            let known: Vec<&str> = self.specs.iter().map(|p| p.name.as_str()).collect();
            ApiError::NotFound(if known.is_empty() {
                format!("no pool `{name}`: this server has no pools (pamrc serve --pool NAME=RIG,RIG)")
            } else {
                format!("no pool `{name}`; the pools are {} (Rigs.ListRigs)", known.join(", "))
            })
        })
    }

    /// Waits up to `wait` for every member of every pool, then checks each against its
    /// pool's first member: the message of a refusal names the unknown rigs or what differs.
    /// Blocking.
    pub fn check_at_start(&self, hub: &RigHub, wait: Duration) -> Result<(), String> {
        let mut all: Vec<String> = self.specs.iter().flat_map(|p| p.members.clone()).collect();
        all.sort();
        all.dedup();
        let missing = hub.wait_for(&all, wait);
        let mut problems = Vec::new();
        for p in &self.specs {
            let unknown: Vec<&String> = p.members.iter().filter(|m| missing.contains(m)).collect();
            if !unknown.is_empty() {
                let mut seen = hub.ids();
                seen.sort();
                problems.push(format!(
                    "pool `{}`: rig(s) {} not seen within {} s (rigs seen: {}): check the names or start their agents first (--pool-wait-s waits longer)",
                    p.name,
                    unknown.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", "),
                    wait.as_secs_f64(),
                    if seen.is_empty() { "none".to_string() } else { seen.join(", ") }
                ));
                continue;
            }
            let infos: Vec<RigInfo> = match p.members.iter().map(|m| hub.info(m)).collect::<ApiResult<_>>() {
                Ok(i) => i,
                Err(e) => {
                    problems.push(format!("pool `{}`: {}", p.name, e.message()));
                    continue;
                }
            };
            for (m, info) in p.members.iter().zip(&infos).skip(1) {
                let d = differences(&infos[0], info);
                if !d.is_empty() {
                    problems.push(format!(
                        "pool `{}`: rig {m} is not equivalent to {}: {} (a pool's rigs must have the same sensors, L, tau, timing and limits)",
                        p.name,
                        p.members[0],
                        d.join("; ")
                    ));
                }
            }
            self.reference
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .insert(p.name.clone(), infos[0].clone());
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(problems.join("\n"))
        }
    }

    fn reference_of(&self, name: &str) -> Option<RigInfo> {
        self.reference
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .get(name)
            .cloned()
    }

    /// Why member `rig` of pool `name` is left out now (empty: it is in).
    fn excluded(&self, hub: &RigHub, name: &str, rig: &str, online: bool) -> String {
        if !online {
            return format!("rig {rig} is offline");
        }
        match (self.reference_of(name), hub.info(rig)) {
            (_, Err(_)) => format!("rig {rig} was never seen"),
            (None, Ok(_)) => String::new(),
            (Some(r), Ok(i)) => {
                let d = differences(&r, &i);
                if d.is_empty() {
                    String::new()
                } else {
                    format!("not equivalent to the pool: {}", d.join("; "))
                }
            }
        }
    }

    /// The members of pool `name` that may serve it now (online and equivalent), in order.
    pub fn members(&self, hub: &RigHub, name: &str) -> ApiResult<Vec<String>> {
        let spec = self.spec(name)?;
        let online: BTreeMap<String, bool> = hub
            .list()
            .into_iter()
            .filter_map(|r| r.info.map(|i| (i.id, r.online)))
            .collect();
        Ok(spec
            .members
            .iter()
            .filter(|m| {
                let on = online.get(m.as_str()).copied().unwrap_or(false);
                self.excluded(hub, name, m, on).is_empty()
            })
            .cloned()
            .collect())
    }

    /// Every configured member of pool `name` (in or out of it now).
    pub fn all_members(&self, name: &str) -> ApiResult<&[String]> {
        Ok(&self.spec(name)?.members)
    }

    /// The description a `pool:NAME` entry stands for (the pool's reference), for checks
    /// made before a rig is chosen (Queue.Submit).
    pub fn info(&self, name: &str) -> ApiResult<RigInfo> {
        self.spec(name)?;
        self.reference_of(name).ok_or_else(|| {
            ApiError::Unavailable(format!(
                "pool `{name}` has not been checked yet: the server is starting"
            ))
        })
    }

    /// The pools as `Rigs.ListRigs` shows them.
    pub fn view(&self, hub: &RigHub) -> Vec<v1::RigPool> {
        let states: BTreeMap<String, v1::RigState> = hub
            .list()
            .into_iter()
            .filter_map(|r| r.info.as_ref().map(|i| i.id.clone()).map(|id| (id, r)))
            .collect();
        self.specs
            .iter()
            .map(|p| {
                let members: Vec<v1::PoolMember> = p
                    .members
                    .iter()
                    .map(|m| {
                        let online = states.get(m).is_some_and(|s| s.online);
                        let excluded = self.excluded(hub, &p.name, m, online);
                        v1::PoolMember {
                            rig_id: m.clone(),
                            online,
                            compatible: excluded.is_empty(),
                            excluded,
                        }
                    })
                    .collect();
                let free = members
                    .iter()
                    .filter(|m| m.compatible)
                    .filter(|m| {
                        states
                            .get(&m.rig_id)
                            .is_some_and(|s| s.holder.is_empty() && s.session_id.is_empty())
                    })
                    .count() as u32;
                v1::RigPool {
                    name: p.name.clone(),
                    members,
                    free,
                }
            })
            .collect()
    }

    /// Replaces every `pool:NAME` entry of `wanted` by a member of that pool that
    /// `usable` accepts and no other entry names, in the pool's order; named rigs stay.
    /// UNAVAILABLE naming the pool when it has no such member now.
    pub fn resolve(&self, hub: &RigHub, wanted: &[String], usable: impl Fn(&str) -> bool) -> ApiResult<Vec<String>> {
        let mut out: Vec<String> = Vec::with_capacity(wanted.len());
        for entry in wanted {
            let Some(name) = pool_name(entry) else {
                out.push(entry.clone());
                continue;
            };
            let members = self.members(hub, name)?;
            let pick = members
                .iter()
                .find(|m| !wanted.contains(m) && !out.contains(m) && usable(m))
                .ok_or_else(|| {
                    ApiError::Unavailable(format!(
                        "no rig of pool `{name}` is free now (members {}): wait, or queue the work (Queue.Submit with pool:{name}), which runs it on the first to be free",
                        self.all_members(name).map(|m| m.join(", ")).unwrap_or_default()
                    ))
                })?;
            out.push(pick.clone());
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pamrc_rig::{RigKind, SensorInfo, TimingMode};

    fn info(id: &str, tau_s: f64) -> RigInfo {
        RigInfo {
            id: id.into(),
            kind: RigKind::Simulated,
            sensors: vec![SensorInfo::new("pressure", "MPa"), SensorInfo::new("length", "mm")],
            tau_s,
            subsamples: 5,
            pressure_limits_mpa: [0.0, 0.5],
            load_limits_n: [0.0, 300.0],
            timing: TimingMode::Lockstep,
        }
    }

    #[test]
    fn a_pool_flag_is_parsed_or_refused_with_what_to_fix() {
        let p = PoolSpec::parse("pam-std=sim-0, sim-1,lab/rig-3").unwrap();
        assert_eq!(p.name, "pam-std");
        assert_eq!(p.members, ["sim-0", "sim-1", "lab/rig-3"]);
        for (bad, says) in [
            ("pam-std", "NAME=RIG"),
            ("=sim-0", "must begin with a letter"),
            ("p q=sim-0", "only letters"),
            ("p=", "names no rigs"),
            ("p=sim-0,sim-0", "twice"),
            ("p=pool:q", "not pools"),
        ] {
            let e = PoolSpec::parse(bad).unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
        let twice = vec![PoolSpec::parse("p=a").unwrap(), PoolSpec::parse("p=b").unwrap()];
        assert!(Pools::new(twice).unwrap_err().contains("configured twice"));
    }

    #[test]
    fn differences_name_each_field_that_differs_and_nothing_else() {
        assert!(differences(&info("a", 0.1), &info("b", 0.1)).is_empty());
        let mut other = info("b", 0.05);
        other.load_limits_n = [0.0, 250.0];
        let d = differences(&info("a", 0.1), &other);
        assert_eq!(d.len(), 2, "{d:?}");
        assert!(d[0].contains("tau 0.05 s vs 0.1 s"), "{d:?}");
        assert!(d[1].contains("load limits [0.0, 250.0] N vs [0.0, 300.0] N"), "{d:?}");
        other = info("b", 0.1);
        other.sensors.pop();
        assert!(differences(&info("a", 0.1), &other)[0].starts_with("sensors pressure [MPa] vs"));
    }

    #[test]
    fn pool_entries_are_recognised() {
        assert_eq!(pool_name("pool:pam-std"), Some("pam-std"));
        assert_eq!(pool_name("sim-0"), None);
    }
}
