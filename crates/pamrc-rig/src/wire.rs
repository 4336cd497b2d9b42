//! Validated conversions between the rig protocol's protobuf messages
//! ([`pamrc_proto::v1`]) and the domain types of [`pamrc_core::rig`]. Conversions happen at
//! the edge: a missing or bad field becomes a [`ProtoError`] that names the field and what
//! to fix.

use pamrc_core::rig::{JointSamples, RigInfo, RigKind, SensorInfo, StepCommand, StepFlags, StepSamples, TimingMode};
use pamrc_proto::v1;
pub use pamrc_proto::{decode, ProtoError};

fn invalid(message: &'static str, field: &'static str, reason: String) -> ProtoError {
    ProtoError::Invalid { message, field, reason }
}

fn finite(message: &'static str, field: &'static str, value: f64) -> Result<f64, ProtoError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(invalid(message, field, format!("must be a finite number, got {value}")))
    }
}

/// A rig as it advertises itself on `info`: the [`RigInfo`] every controller needs, plus the
/// agent's safety settings.
#[derive(Debug, Clone, PartialEq)]
pub struct RigDescriptor {
    /// What the rig is.
    pub info: RigInfo,
    /// Pressure the watchdog drops to, MPa.
    pub safe_pressure_mpa: f64,
    /// Realtime watchdog: steps without a fresh command before the safe pressure; 0 = off.
    pub watchdog_steps: u32,
    /// Whether the rig accepts resets.
    pub reset_supported: bool,
}

/// The wire form of a rig kind.
pub fn kind_to_proto(k: RigKind) -> v1::RigKind {
    match k {
        RigKind::Simulated => v1::RigKind::Simulated,
        RigKind::Hardware => v1::RigKind::Hardware,
    }
}

/// The wire form of a timing mode.
pub fn timing_to_proto(t: TimingMode) -> v1::TimingMode {
    match t {
        TimingMode::Lockstep => v1::TimingMode::Lockstep,
        TimingMode::Realtime => v1::TimingMode::Realtime,
    }
}

impl From<&RigDescriptor> for v1::RigInfo {
    fn from(d: &RigDescriptor) -> Self {
        let i = &d.info;
        v1::RigInfo {
            id: i.id.clone(),
            kind: kind_to_proto(i.kind) as i32,
            sensors: i
                .sensors
                .iter()
                .map(|s| v1::SensorInfo {
                    name: s.name.clone(),
                    unit: s.unit.clone(),
                })
                .collect(),
            tau_s: i.tau_s,
            subsamples: u32::try_from(i.subsamples).unwrap_or(u32::MAX),
            pressure_min_mpa: i.pressure_limits_mpa[0],
            pressure_max_mpa: i.pressure_limits_mpa[1],
            load_min_n: i.load_limits_n[0],
            load_max_n: i.load_limits_n[1],
            timing: timing_to_proto(i.timing) as i32,
            safe_pressure_mpa: d.safe_pressure_mpa,
            watchdog_steps: d.watchdog_steps,
            protocol_version: v1::RigProtocolVersion::RigProtocolVersion1 as i32,
            reset_supported: d.reset_supported,
            lease_holder: String::new(),
            lease_remaining_ms: 0,
        }
    }
}

impl TryFrom<v1::RigInfo> for RigDescriptor {
    type Error = ProtoError;

    fn try_from(m: v1::RigInfo) -> Result<Self, ProtoError> {
        const MSG: &str = "RigInfo";
        if m.id.is_empty() {
            return Err(ProtoError::Missing {
                message: MSG,
                field: "id",
                hint: "send the rig id",
            });
        }
        if m.protocol_version != v1::RigProtocolVersion::RigProtocolVersion1 as i32 {
            return Err(invalid(
                MSG,
                "protocol_version",
                format!("this controller speaks version 1, the rig sent {}", m.protocol_version),
            ));
        }
        let kind = match v1::RigKind::try_from(m.kind) {
            Ok(v1::RigKind::Simulated) => RigKind::Simulated,
            Ok(v1::RigKind::Hardware) => RigKind::Hardware,
            _ => {
                return Err(invalid(
                    MSG,
                    "kind",
                    format!("must be SIMULATED or HARDWARE, got {}", m.kind),
                ))
            }
        };
        let timing = match v1::TimingMode::try_from(m.timing) {
            Ok(v1::TimingMode::Lockstep) => TimingMode::Lockstep,
            Ok(v1::TimingMode::Realtime) => TimingMode::Realtime,
            _ => {
                return Err(invalid(
                    MSG,
                    "timing",
                    format!("must be LOCKSTEP or REALTIME, got {}", m.timing),
                ))
            }
        };
        if m.sensors.is_empty() {
            return Err(ProtoError::Missing {
                message: MSG,
                field: "sensors",
                hint: "list at least one sensor channel",
            });
        }
        if m.sensors.iter().any(|s| s.name.is_empty()) {
            return Err(invalid(MSG, "sensors", "every sensor needs a name".to_string()));
        }
        let tau_s = finite(MSG, "tau_s", m.tau_s)?;
        if tau_s <= 0.0 {
            return Err(invalid(MSG, "tau_s", format!("must be > 0 s, got {tau_s}")));
        }
        if m.subsamples == 0 {
            return Err(invalid(MSG, "subsamples", "L must be at least 1".to_string()));
        }
        let u_min = finite(MSG, "pressure_min_mpa", m.pressure_min_mpa)?;
        let u_max = finite(MSG, "pressure_max_mpa", m.pressure_max_mpa)?;
        if u_max <= u_min {
            return Err(invalid(
                MSG,
                "pressure_max_mpa",
                format!("must exceed pressure_min_mpa ({u_min}), got {u_max}"),
            ));
        }
        let f_min = finite(MSG, "load_min_n", m.load_min_n)?;
        let f_max = finite(MSG, "load_max_n", m.load_max_n)?;
        if f_max <= f_min {
            return Err(invalid(
                MSG,
                "load_max_n",
                format!("must exceed load_min_n ({f_min}), got {f_max}"),
            ));
        }
        let safe = finite(MSG, "safe_pressure_mpa", m.safe_pressure_mpa)?;
        if !(u_min..=u_max).contains(&safe) {
            return Err(invalid(
                MSG,
                "safe_pressure_mpa",
                format!("must lie within [{u_min}, {u_max}] MPa, got {safe}"),
            ));
        }
        Ok(RigDescriptor {
            info: RigInfo {
                id: m.id,
                kind,
                sensors: m
                    .sensors
                    .into_iter()
                    .map(|s| SensorInfo {
                        name: s.name,
                        unit: s.unit,
                    })
                    .collect(),
                tau_s,
                subsamples: m.subsamples as usize,
                pressure_limits_mpa: [u_min, u_max],
                load_limits_n: [f_min, f_max],
                timing,
            },
            safe_pressure_mpa: safe,
            watchdog_steps: m.watchdog_steps,
            reset_supported: m.reset_supported,
        })
    }
}

/// The wire form of a step command.
pub fn command_to_proto(seq: u64, lease_id: u64, command: &StepCommand) -> v1::Command {
    v1::Command {
        seq,
        pressure_mpa: command.pressure_mpa,
        load_n: command.load_n,
        lease_id,
    }
}

/// The step command of a wire command. Carries the values as sent: range checks and
/// clamping are the rig's safety layer (`PamTwin::validate_command`), which must see
/// non-finite values to reject them.
pub fn command_from_proto(m: &v1::Command) -> StepCommand {
    StepCommand {
        pressure_mpa: m.pressure_mpa,
        load_n: m.load_n,
    }
}

/// The wire form of a step's samples.
pub fn samples_to_proto(s: &StepSamples) -> v1::StepSamples {
    v1::StepSamples {
        seq: s.seq,
        t_s: s.t_s,
        applied_pressure_mpa: s.applied_pressure_mpa,
        load_n: s.load_n,
        sensors: u32::try_from(s.sensors).unwrap_or(u32::MAX),
        subsamples: u32::try_from(s.subsamples()).unwrap_or(u32::MAX),
        values: s.values.clone(),
        clamped: s.flags.clamped,
        late: s.flags.late,
        epoch: 0,
        // The agent's clock stamps it (the domain samples carry no wall-clock time).
        start_unix_ns: 0,
        slack: s.flags.slack,
        joint: s.joint.as_ref().map(|j| v1::JointSamples {
            angle_rad: j.angle_rad.clone(),
            velocity_rad_per_s: j.velocity_rad_per_s.clone(),
        }),
    }
}

/// A step's samples from the wire. Checks the shape (`len(values) == L * M`, M >= 1).
/// Sensor values are passed through bit for bit; a NaN reading is data, not a protocol error.
pub fn samples_from_proto(m: v1::StepSamples) -> Result<StepSamples, ProtoError> {
    const MSG: &str = "StepSamples";
    if m.sensors == 0 {
        return Err(ProtoError::Missing {
            message: MSG,
            field: "sensors",
            hint: "send M, the number of sensor channels",
        });
    }
    let expected = u64::from(m.sensors) * u64::from(m.subsamples);
    if m.values.len() as u64 != expected {
        return Err(invalid(
            MSG,
            "values",
            format!(
                "must hold subsamples x sensors = {} x {} = {expected} readings, got {}",
                m.subsamples,
                m.sensors,
                m.values.len()
            ),
        ));
    }
    if let Some(j) = &m.joint {
        let l = m.subsamples as usize;
        if j.angle_rad.len() != l || j.velocity_rad_per_s.len() != l {
            return Err(invalid(
                MSG,
                "joint",
                format!(
                    "must hold one angle and one velocity per sub-sample ({l}), got {} and {}",
                    j.angle_rad.len(),
                    j.velocity_rad_per_s.len()
                ),
            ));
        }
    }
    Ok(StepSamples {
        seq: m.seq,
        t_s: m.t_s,
        applied_pressure_mpa: m.applied_pressure_mpa,
        load_n: m.load_n,
        sensors: m.sensors as usize,
        values: m.values,
        flags: StepFlags {
            clamped: m.clamped,
            late: m.late,
            slack: m.slack,
        },
        joint: m.joint.map(|j| JointSamples {
            angle_rad: j.angle_rad,
            velocity_rad_per_s: j.velocity_rad_per_s,
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Rig;
    use pamrc_core::pam::PamTwin;
    use pamrc_proto::FILE_DESCRIPTOR_SET;
    use prost::Message;

    fn descriptor() -> RigDescriptor {
        RigDescriptor {
            info: PamTwin::with_defaults(1).info().clone(),
            safe_pressure_mpa: 0.0,
            watchdog_steps: 5,
            reset_supported: true,
        }
    }

    #[test]
    fn rig_info_round_trips() {
        let d = descriptor();
        let bytes = v1::RigInfo::from(&d).encode_to_vec();
        let back = RigDescriptor::try_from(decode::<v1::RigInfo>("RigInfo", &bytes).unwrap()).unwrap();
        assert_eq!(back, d);
    }

    #[test]
    fn rig_info_with_bad_fields_is_refused() {
        let good = v1::RigInfo::from(&descriptor());
        let cases: Vec<(&str, v1::RigInfo)> = vec![
            (
                "id",
                v1::RigInfo {
                    id: String::new(),
                    ..good.clone()
                },
            ),
            (
                "kind",
                v1::RigInfo {
                    kind: 0,
                    ..good.clone()
                },
            ),
            (
                "timing",
                v1::RigInfo {
                    timing: 7,
                    ..good.clone()
                },
            ),
            (
                "tau_s",
                v1::RigInfo {
                    tau_s: f64::NAN,
                    ..good.clone()
                },
            ),
            (
                "tau_s",
                v1::RigInfo {
                    tau_s: -1.0,
                    ..good.clone()
                },
            ),
            (
                "subsamples",
                v1::RigInfo {
                    subsamples: 0,
                    ..good.clone()
                },
            ),
            (
                "pressure_max_mpa",
                v1::RigInfo {
                    pressure_max_mpa: -1.0,
                    ..good.clone()
                },
            ),
            (
                "safe_pressure_mpa",
                v1::RigInfo {
                    safe_pressure_mpa: 9.0,
                    ..good.clone()
                },
            ),
            (
                "protocol_version",
                v1::RigInfo {
                    protocol_version: 0,
                    ..good.clone()
                },
            ),
            (
                "sensors",
                v1::RigInfo {
                    sensors: vec![],
                    ..good.clone()
                },
            ),
        ];
        for (field, m) in cases {
            let err = RigDescriptor::try_from(m).unwrap_err();
            assert!(err.to_string().contains(field), "{field}: {err}");
        }
    }

    #[test]
    fn samples_round_trip_bit_for_bit_and_shape_is_checked() {
        let mut twin = PamTwin::with_defaults(3);
        let s = twin.step(&StepCommand::pressure(0.7)).unwrap();
        let m = samples_to_proto(&s);
        let back = samples_from_proto(decode::<v1::StepSamples>("StepSamples", &m.encode_to_vec()).unwrap()).unwrap();
        assert_eq!(
            back.values.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            s.values.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        assert_eq!(back, s);
        let short = v1::StepSamples {
            values: vec![1.0; 3],
            ..m.clone()
        };
        assert!(samples_from_proto(short).is_err());
        let no_m = v1::StepSamples { sensors: 0, ..m };
        assert!(samples_from_proto(no_m).is_err());
    }

    #[test]
    fn arm_samples_round_trip_with_joint_and_slack() {
        use pamrc_core::pam::arm::{antagonistic, ArmParams};
        let [mut f, _e] = antagonistic("arm-1", ArmParams::default(), 3).unwrap();
        let mut s = f.step(&StepCommand::pressure(0.6)).unwrap();
        s.flags.slack = true;
        assert!(s.joint.is_some());
        let m = samples_to_proto(&s);
        let back = samples_from_proto(decode::<v1::StepSamples>("StepSamples", &m.encode_to_vec()).unwrap()).unwrap();
        assert_eq!(back, s);
        // A joint of the wrong length is refused; an old sender's samples (no joint) decode.
        let mut bad = m.clone();
        if let Some(j) = bad.joint.as_mut() {
            j.angle_rad.pop();
        }
        assert!(samples_from_proto(bad).unwrap_err().to_string().contains("joint"));
        let old = v1::StepSamples { joint: None, ..m };
        assert_eq!(samples_from_proto(old).unwrap().joint, None);
    }

    #[test]
    fn garbage_bytes_are_a_decode_error() {
        assert!(matches!(
            decode::<v1::Command>("Command", &[0xff, 0xff, 0xff]),
            Err(ProtoError::Decode { .. })
        ));
    }

    #[test]
    fn descriptor_set_holds_the_rig_protocol() {
        // File names are stored verbatim in the encoded FileDescriptorProto.
        let name = b"pamrc/v1/rig.proto";
        assert!(FILE_DESCRIPTOR_SET.windows(name.len()).any(|w| w == name));
    }
}
