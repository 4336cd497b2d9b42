from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class RigProtocolVersion(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    RIG_PROTOCOL_VERSION_UNSPECIFIED: _ClassVar[RigProtocolVersion]
    RIG_PROTOCOL_VERSION_1: _ClassVar[RigProtocolVersion]

class RigKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    RIG_KIND_UNSPECIFIED: _ClassVar[RigKind]
    RIG_KIND_SIMULATED: _ClassVar[RigKind]
    RIG_KIND_HARDWARE: _ClassVar[RigKind]

class TimingMode(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    TIMING_MODE_UNSPECIFIED: _ClassVar[TimingMode]
    TIMING_MODE_LOCKSTEP: _ClassVar[TimingMode]
    TIMING_MODE_REALTIME: _ClassVar[TimingMode]

class LeaseAction(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    LEASE_ACTION_UNSPECIFIED: _ClassVar[LeaseAction]
    LEASE_ACTION_ACQUIRE: _ClassVar[LeaseAction]
    LEASE_ACTION_RENEW: _ClassVar[LeaseAction]
    LEASE_ACTION_RELEASE: _ClassVar[LeaseAction]

class ResetOutcome(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    RESET_OUTCOME_UNSPECIFIED: _ClassVar[ResetOutcome]
    RESET_OUTCOME_DONE: _ClassVar[ResetOutcome]
    RESET_OUTCOME_REJECTED: _ClassVar[ResetOutcome]
    RESET_OUTCOME_UNSUPPORTED: _ClassVar[ResetOutcome]
    RESET_OUTCOME_NOT_LEASED: _ClassVar[ResetOutcome]

class RigEvent(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    RIG_EVENT_UNSPECIFIED: _ClassVar[RigEvent]
    RIG_EVENT_HEARTBEAT: _ClassVar[RigEvent]
    RIG_EVENT_LEASE_ACQUIRED: _ClassVar[RigEvent]
    RIG_EVENT_LEASE_RELEASED: _ClassVar[RigEvent]
    RIG_EVENT_LEASE_EXPIRED: _ClassVar[RigEvent]
    RIG_EVENT_COMMAND_REJECTED: _ClassVar[RigEvent]
    RIG_EVENT_COMMAND_UNLEASED: _ClassVar[RigEvent]
    RIG_EVENT_COMMAND_LATE: _ClassVar[RigEvent]
    RIG_EVENT_WATCHDOG_TRIPPED: _ClassVar[RigEvent]
    RIG_EVENT_WATCHDOG_CLEARED: _ClassVar[RigEvent]
    RIG_EVENT_RESET: _ClassVar[RigEvent]
    RIG_EVENT_FAULT: _ClassVar[RigEvent]
RIG_PROTOCOL_VERSION_UNSPECIFIED: RigProtocolVersion
RIG_PROTOCOL_VERSION_1: RigProtocolVersion
RIG_KIND_UNSPECIFIED: RigKind
RIG_KIND_SIMULATED: RigKind
RIG_KIND_HARDWARE: RigKind
TIMING_MODE_UNSPECIFIED: TimingMode
TIMING_MODE_LOCKSTEP: TimingMode
TIMING_MODE_REALTIME: TimingMode
LEASE_ACTION_UNSPECIFIED: LeaseAction
LEASE_ACTION_ACQUIRE: LeaseAction
LEASE_ACTION_RENEW: LeaseAction
LEASE_ACTION_RELEASE: LeaseAction
RESET_OUTCOME_UNSPECIFIED: ResetOutcome
RESET_OUTCOME_DONE: ResetOutcome
RESET_OUTCOME_REJECTED: ResetOutcome
RESET_OUTCOME_UNSUPPORTED: ResetOutcome
RESET_OUTCOME_NOT_LEASED: ResetOutcome
RIG_EVENT_UNSPECIFIED: RigEvent
RIG_EVENT_HEARTBEAT: RigEvent
RIG_EVENT_LEASE_ACQUIRED: RigEvent
RIG_EVENT_LEASE_RELEASED: RigEvent
RIG_EVENT_LEASE_EXPIRED: RigEvent
RIG_EVENT_COMMAND_REJECTED: RigEvent
RIG_EVENT_COMMAND_UNLEASED: RigEvent
RIG_EVENT_COMMAND_LATE: RigEvent
RIG_EVENT_WATCHDOG_TRIPPED: RigEvent
RIG_EVENT_WATCHDOG_CLEARED: RigEvent
RIG_EVENT_RESET: RigEvent
RIG_EVENT_FAULT: RigEvent

class SensorInfo(_message.Message):
    __slots__ = ("name", "unit")
    NAME_FIELD_NUMBER: _ClassVar[int]
    UNIT_FIELD_NUMBER: _ClassVar[int]
    name: str
    unit: str
    def __init__(self, name: _Optional[str] = ..., unit: _Optional[str] = ...) -> None: ...

class RigInfo(_message.Message):
    __slots__ = ("id", "kind", "sensors", "tau_s", "subsamples", "pressure_min_mpa", "pressure_max_mpa", "load_min_n", "load_max_n", "timing", "safe_pressure_mpa", "watchdog_steps", "protocol_version", "reset_supported", "lease_holder", "lease_remaining_ms")
    ID_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    SENSORS_FIELD_NUMBER: _ClassVar[int]
    TAU_S_FIELD_NUMBER: _ClassVar[int]
    SUBSAMPLES_FIELD_NUMBER: _ClassVar[int]
    PRESSURE_MIN_MPA_FIELD_NUMBER: _ClassVar[int]
    PRESSURE_MAX_MPA_FIELD_NUMBER: _ClassVar[int]
    LOAD_MIN_N_FIELD_NUMBER: _ClassVar[int]
    LOAD_MAX_N_FIELD_NUMBER: _ClassVar[int]
    TIMING_FIELD_NUMBER: _ClassVar[int]
    SAFE_PRESSURE_MPA_FIELD_NUMBER: _ClassVar[int]
    WATCHDOG_STEPS_FIELD_NUMBER: _ClassVar[int]
    PROTOCOL_VERSION_FIELD_NUMBER: _ClassVar[int]
    RESET_SUPPORTED_FIELD_NUMBER: _ClassVar[int]
    LEASE_HOLDER_FIELD_NUMBER: _ClassVar[int]
    LEASE_REMAINING_MS_FIELD_NUMBER: _ClassVar[int]
    id: str
    kind: RigKind
    sensors: _containers.RepeatedCompositeFieldContainer[SensorInfo]
    tau_s: float
    subsamples: int
    pressure_min_mpa: float
    pressure_max_mpa: float
    load_min_n: float
    load_max_n: float
    timing: TimingMode
    safe_pressure_mpa: float
    watchdog_steps: int
    protocol_version: RigProtocolVersion
    reset_supported: bool
    lease_holder: str
    lease_remaining_ms: int
    def __init__(self, id: _Optional[str] = ..., kind: _Optional[_Union[RigKind, str]] = ..., sensors: _Optional[_Iterable[_Union[SensorInfo, _Mapping]]] = ..., tau_s: _Optional[float] = ..., subsamples: _Optional[int] = ..., pressure_min_mpa: _Optional[float] = ..., pressure_max_mpa: _Optional[float] = ..., load_min_n: _Optional[float] = ..., load_max_n: _Optional[float] = ..., timing: _Optional[_Union[TimingMode, str]] = ..., safe_pressure_mpa: _Optional[float] = ..., watchdog_steps: _Optional[int] = ..., protocol_version: _Optional[_Union[RigProtocolVersion, str]] = ..., reset_supported: _Optional[bool] = ..., lease_holder: _Optional[str] = ..., lease_remaining_ms: _Optional[int] = ...) -> None: ...

class Command(_message.Message):
    __slots__ = ("seq", "pressure_mpa", "load_n", "lease_id")
    SEQ_FIELD_NUMBER: _ClassVar[int]
    PRESSURE_MPA_FIELD_NUMBER: _ClassVar[int]
    LOAD_N_FIELD_NUMBER: _ClassVar[int]
    LEASE_ID_FIELD_NUMBER: _ClassVar[int]
    seq: int
    pressure_mpa: float
    load_n: float
    lease_id: int
    def __init__(self, seq: _Optional[int] = ..., pressure_mpa: _Optional[float] = ..., load_n: _Optional[float] = ..., lease_id: _Optional[int] = ...) -> None: ...

class StepSamples(_message.Message):
    __slots__ = ("seq", "t_s", "applied_pressure_mpa", "load_n", "sensors", "subsamples", "values", "clamped", "late", "epoch", "slack", "joint", "start_unix_ns")
    SEQ_FIELD_NUMBER: _ClassVar[int]
    T_S_FIELD_NUMBER: _ClassVar[int]
    APPLIED_PRESSURE_MPA_FIELD_NUMBER: _ClassVar[int]
    LOAD_N_FIELD_NUMBER: _ClassVar[int]
    SENSORS_FIELD_NUMBER: _ClassVar[int]
    SUBSAMPLES_FIELD_NUMBER: _ClassVar[int]
    VALUES_FIELD_NUMBER: _ClassVar[int]
    CLAMPED_FIELD_NUMBER: _ClassVar[int]
    LATE_FIELD_NUMBER: _ClassVar[int]
    EPOCH_FIELD_NUMBER: _ClassVar[int]
    SLACK_FIELD_NUMBER: _ClassVar[int]
    JOINT_FIELD_NUMBER: _ClassVar[int]
    START_UNIX_NS_FIELD_NUMBER: _ClassVar[int]
    seq: int
    t_s: float
    applied_pressure_mpa: float
    load_n: float
    sensors: int
    subsamples: int
    values: _containers.RepeatedScalarFieldContainer[float]
    clamped: bool
    late: bool
    epoch: int
    slack: bool
    joint: JointSamples
    start_unix_ns: int
    def __init__(self, seq: _Optional[int] = ..., t_s: _Optional[float] = ..., applied_pressure_mpa: _Optional[float] = ..., load_n: _Optional[float] = ..., sensors: _Optional[int] = ..., subsamples: _Optional[int] = ..., values: _Optional[_Iterable[float]] = ..., clamped: _Optional[bool] = ..., late: _Optional[bool] = ..., epoch: _Optional[int] = ..., slack: _Optional[bool] = ..., joint: _Optional[_Union[JointSamples, _Mapping]] = ..., start_unix_ns: _Optional[int] = ...) -> None: ...

class JointSamples(_message.Message):
    __slots__ = ("angle_rad", "velocity_rad_per_s")
    ANGLE_RAD_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_RAD_PER_S_FIELD_NUMBER: _ClassVar[int]
    angle_rad: _containers.RepeatedScalarFieldContainer[float]
    velocity_rad_per_s: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, angle_rad: _Optional[_Iterable[float]] = ..., velocity_rad_per_s: _Optional[_Iterable[float]] = ...) -> None: ...

class LeaseRequest(_message.Message):
    __slots__ = ("action", "holder", "lease_id", "ttl_ms")
    ACTION_FIELD_NUMBER: _ClassVar[int]
    HOLDER_FIELD_NUMBER: _ClassVar[int]
    LEASE_ID_FIELD_NUMBER: _ClassVar[int]
    TTL_MS_FIELD_NUMBER: _ClassVar[int]
    action: LeaseAction
    holder: str
    lease_id: int
    ttl_ms: int
    def __init__(self, action: _Optional[_Union[LeaseAction, str]] = ..., holder: _Optional[str] = ..., lease_id: _Optional[int] = ..., ttl_ms: _Optional[int] = ...) -> None: ...

class LeaseReply(_message.Message):
    __slots__ = ("granted", "lease_id", "holder", "ttl_ms", "next_seq", "reason", "epoch")
    GRANTED_FIELD_NUMBER: _ClassVar[int]
    LEASE_ID_FIELD_NUMBER: _ClassVar[int]
    HOLDER_FIELD_NUMBER: _ClassVar[int]
    TTL_MS_FIELD_NUMBER: _ClassVar[int]
    NEXT_SEQ_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    EPOCH_FIELD_NUMBER: _ClassVar[int]
    granted: bool
    lease_id: int
    holder: str
    ttl_ms: int
    next_seq: int
    reason: str
    epoch: int
    def __init__(self, granted: _Optional[bool] = ..., lease_id: _Optional[int] = ..., holder: _Optional[str] = ..., ttl_ms: _Optional[int] = ..., next_seq: _Optional[int] = ..., reason: _Optional[str] = ..., epoch: _Optional[int] = ...) -> None: ...

class ResetRequest(_message.Message):
    __slots__ = ("lease_id", "seed", "tau_s", "load_n")
    LEASE_ID_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    TAU_S_FIELD_NUMBER: _ClassVar[int]
    LOAD_N_FIELD_NUMBER: _ClassVar[int]
    lease_id: int
    seed: int
    tau_s: float
    load_n: float
    def __init__(self, lease_id: _Optional[int] = ..., seed: _Optional[int] = ..., tau_s: _Optional[float] = ..., load_n: _Optional[float] = ...) -> None: ...

class ResetReply(_message.Message):
    __slots__ = ("outcome", "reason", "info", "next_seq", "epoch")
    OUTCOME_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    INFO_FIELD_NUMBER: _ClassVar[int]
    NEXT_SEQ_FIELD_NUMBER: _ClassVar[int]
    EPOCH_FIELD_NUMBER: _ClassVar[int]
    outcome: ResetOutcome
    reason: str
    info: RigInfo
    next_seq: int
    epoch: int
    def __init__(self, outcome: _Optional[_Union[ResetOutcome, str]] = ..., reason: _Optional[str] = ..., info: _Optional[_Union[RigInfo, _Mapping]] = ..., next_seq: _Optional[int] = ..., epoch: _Optional[int] = ...) -> None: ...

class RigCounters(_message.Message):
    __slots__ = ("steps", "clamped", "rejected", "unleased", "late_commands", "late_steps", "watchdog_trips", "faults")
    STEPS_FIELD_NUMBER: _ClassVar[int]
    CLAMPED_FIELD_NUMBER: _ClassVar[int]
    REJECTED_FIELD_NUMBER: _ClassVar[int]
    UNLEASED_FIELD_NUMBER: _ClassVar[int]
    LATE_COMMANDS_FIELD_NUMBER: _ClassVar[int]
    LATE_STEPS_FIELD_NUMBER: _ClassVar[int]
    WATCHDOG_TRIPS_FIELD_NUMBER: _ClassVar[int]
    FAULTS_FIELD_NUMBER: _ClassVar[int]
    steps: int
    clamped: int
    rejected: int
    unleased: int
    late_commands: int
    late_steps: int
    watchdog_trips: int
    faults: int
    def __init__(self, steps: _Optional[int] = ..., clamped: _Optional[int] = ..., rejected: _Optional[int] = ..., unleased: _Optional[int] = ..., late_commands: _Optional[int] = ..., late_steps: _Optional[int] = ..., watchdog_trips: _Optional[int] = ..., faults: _Optional[int] = ...) -> None: ...

class RigStatus(_message.Message):
    __slots__ = ("event", "event_seq", "detail", "lease_holder", "next_seq", "watchdog_tripped", "pressure_mpa", "uptime_s", "counters", "event_lease_id")
    EVENT_FIELD_NUMBER: _ClassVar[int]
    EVENT_SEQ_FIELD_NUMBER: _ClassVar[int]
    DETAIL_FIELD_NUMBER: _ClassVar[int]
    LEASE_HOLDER_FIELD_NUMBER: _ClassVar[int]
    NEXT_SEQ_FIELD_NUMBER: _ClassVar[int]
    WATCHDOG_TRIPPED_FIELD_NUMBER: _ClassVar[int]
    PRESSURE_MPA_FIELD_NUMBER: _ClassVar[int]
    UPTIME_S_FIELD_NUMBER: _ClassVar[int]
    COUNTERS_FIELD_NUMBER: _ClassVar[int]
    EVENT_LEASE_ID_FIELD_NUMBER: _ClassVar[int]
    event: RigEvent
    event_seq: int
    detail: str
    lease_holder: str
    next_seq: int
    watchdog_tripped: bool
    pressure_mpa: float
    uptime_s: float
    counters: RigCounters
    event_lease_id: int
    def __init__(self, event: _Optional[_Union[RigEvent, str]] = ..., event_seq: _Optional[int] = ..., detail: _Optional[str] = ..., lease_holder: _Optional[str] = ..., next_seq: _Optional[int] = ..., watchdog_tripped: _Optional[bool] = ..., pressure_mpa: _Optional[float] = ..., uptime_s: _Optional[float] = ..., counters: _Optional[_Union[RigCounters, _Mapping]] = ..., event_lease_id: _Optional[int] = ...) -> None: ...
