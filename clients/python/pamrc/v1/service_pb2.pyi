from pamrc.v1 import rig_pb2 as _rig_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class RigChangeKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    RIG_CHANGE_KIND_UNSPECIFIED: _ClassVar[RigChangeKind]
    RIG_CHANGE_KIND_PRESENT: _ClassVar[RigChangeKind]
    RIG_CHANGE_KIND_APPEARED: _ClassVar[RigChangeKind]
    RIG_CHANGE_KIND_DISAPPEARED: _ClassVar[RigChangeKind]
    RIG_CHANGE_KIND_GRANTED: _ClassVar[RigChangeKind]
    RIG_CHANGE_KIND_RELEASED: _ClassVar[RigChangeKind]

class PhaseKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    PHASE_KIND_UNSPECIFIED: _ClassVar[PhaseKind]
    PHASE_KIND_WASHOUT: _ClassVar[PhaseKind]
    PHASE_KIND_COLLECT: _ClassVar[PhaseKind]
    PHASE_KIND_TRAIN: _ClassVar[PhaseKind]
    PHASE_KIND_OPEN: _ClassVar[PhaseKind]
    PHASE_KIND_CLOSED: _ClassVar[PhaseKind]

class TargetKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    TARGET_KIND_UNSPECIFIED: _ClassVar[TargetKind]
    TARGET_KIND_NEXT_INPUT: _ClassVar[TargetKind]
    TARGET_KIND_SENSOR: _ClassVar[TargetKind]

class OnlineLearnerKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    ONLINE_LEARNER_KIND_UNSPECIFIED: _ClassVar[OnlineLearnerKind]
    ONLINE_LEARNER_KIND_RLS: _ClassVar[OnlineLearnerKind]
    ONLINE_LEARNER_KIND_LMS: _ClassVar[OnlineLearnerKind]
    ONLINE_LEARNER_KIND_FORCE: _ClassVar[OnlineLearnerKind]

class OnlineIntercept(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    ONLINE_INTERCEPT_UNSPECIFIED: _ClassVar[OnlineIntercept]
    ONLINE_INTERCEPT_JOINT: _ClassVar[OnlineIntercept]
    ONLINE_INTERCEPT_ERROR_MEAN: _ClassVar[OnlineIntercept]
    ONLINE_INTERCEPT_FIXED: _ClassVar[OnlineIntercept]

class Visibility(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    VISIBILITY_UNSPECIFIED: _ClassVar[Visibility]
    VISIBILITY_PRIVATE: _ClassVar[Visibility]
    VISIBILITY_LAB: _ClassVar[Visibility]

class SessionStateKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    SESSION_STATE_KIND_UNSPECIFIED: _ClassVar[SessionStateKind]
    SESSION_STATE_KIND_IDLE: _ClassVar[SessionStateKind]
    SESSION_STATE_KIND_RUNNING: _ClassVar[SessionStateKind]
    SESSION_STATE_KIND_FAILED: _ClassVar[SessionStateKind]
    SESSION_STATE_KIND_DELETED: _ClassVar[SessionStateKind]
    SESSION_STATE_KIND_EXPIRED: _ClassVar[SessionStateKind]

class SessionChangeKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    SESSION_CHANGE_KIND_UNSPECIFIED: _ClassVar[SessionChangeKind]
    SESSION_CHANGE_KIND_PRESENT: _ClassVar[SessionChangeKind]
    SESSION_CHANGE_KIND_CREATED: _ClassVar[SessionChangeKind]
    SESSION_CHANGE_KIND_PHASE_STARTED: _ClassVar[SessionChangeKind]
    SESSION_CHANGE_KIND_PHASE_ENDED: _ClassVar[SessionChangeKind]
    SESSION_CHANGE_KIND_MODE_SWITCHED: _ClassVar[SessionChangeKind]
    SESSION_CHANGE_KIND_STOPPED: _ClassVar[SessionChangeKind]
    SESSION_CHANGE_KIND_FAILED: _ClassVar[SessionChangeKind]
    SESSION_CHANGE_KIND_DELETED: _ClassVar[SessionChangeKind]

class BifurcationKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    BIFURCATION_KIND_UNSPECIFIED: _ClassVar[BifurcationKind]
    BIFURCATION_KIND_MINIMA: _ClassVar[BifurcationKind]
    BIFURCATION_KIND_EXTREMA: _ClassVar[BifurcationKind]
    BIFURCATION_KIND_VALUES: _ClassVar[BifurcationKind]

class RecordingStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    RECORDING_STATUS_UNSPECIFIED: _ClassVar[RecordingStatus]
    RECORDING_STATUS_RECORDING: _ClassVar[RecordingStatus]
    RECORDING_STATUS_COMPLETE: _ClassVar[RecordingStatus]
    RECORDING_STATUS_INTERRUPTED: _ClassVar[RecordingStatus]
RIG_CHANGE_KIND_UNSPECIFIED: RigChangeKind
RIG_CHANGE_KIND_PRESENT: RigChangeKind
RIG_CHANGE_KIND_APPEARED: RigChangeKind
RIG_CHANGE_KIND_DISAPPEARED: RigChangeKind
RIG_CHANGE_KIND_GRANTED: RigChangeKind
RIG_CHANGE_KIND_RELEASED: RigChangeKind
PHASE_KIND_UNSPECIFIED: PhaseKind
PHASE_KIND_WASHOUT: PhaseKind
PHASE_KIND_COLLECT: PhaseKind
PHASE_KIND_TRAIN: PhaseKind
PHASE_KIND_OPEN: PhaseKind
PHASE_KIND_CLOSED: PhaseKind
TARGET_KIND_UNSPECIFIED: TargetKind
TARGET_KIND_NEXT_INPUT: TargetKind
TARGET_KIND_SENSOR: TargetKind
ONLINE_LEARNER_KIND_UNSPECIFIED: OnlineLearnerKind
ONLINE_LEARNER_KIND_RLS: OnlineLearnerKind
ONLINE_LEARNER_KIND_LMS: OnlineLearnerKind
ONLINE_LEARNER_KIND_FORCE: OnlineLearnerKind
ONLINE_INTERCEPT_UNSPECIFIED: OnlineIntercept
ONLINE_INTERCEPT_JOINT: OnlineIntercept
ONLINE_INTERCEPT_ERROR_MEAN: OnlineIntercept
ONLINE_INTERCEPT_FIXED: OnlineIntercept
VISIBILITY_UNSPECIFIED: Visibility
VISIBILITY_PRIVATE: Visibility
VISIBILITY_LAB: Visibility
SESSION_STATE_KIND_UNSPECIFIED: SessionStateKind
SESSION_STATE_KIND_IDLE: SessionStateKind
SESSION_STATE_KIND_RUNNING: SessionStateKind
SESSION_STATE_KIND_FAILED: SessionStateKind
SESSION_STATE_KIND_DELETED: SessionStateKind
SESSION_STATE_KIND_EXPIRED: SessionStateKind
SESSION_CHANGE_KIND_UNSPECIFIED: SessionChangeKind
SESSION_CHANGE_KIND_PRESENT: SessionChangeKind
SESSION_CHANGE_KIND_CREATED: SessionChangeKind
SESSION_CHANGE_KIND_PHASE_STARTED: SessionChangeKind
SESSION_CHANGE_KIND_PHASE_ENDED: SessionChangeKind
SESSION_CHANGE_KIND_MODE_SWITCHED: SessionChangeKind
SESSION_CHANGE_KIND_STOPPED: SessionChangeKind
SESSION_CHANGE_KIND_FAILED: SessionChangeKind
SESSION_CHANGE_KIND_DELETED: SessionChangeKind
BIFURCATION_KIND_UNSPECIFIED: BifurcationKind
BIFURCATION_KIND_MINIMA: BifurcationKind
BIFURCATION_KIND_EXTREMA: BifurcationKind
BIFURCATION_KIND_VALUES: BifurcationKind
RECORDING_STATUS_UNSPECIFIED: RecordingStatus
RECORDING_STATUS_RECORDING: RecordingStatus
RECORDING_STATUS_COMPLETE: RecordingStatus
RECORDING_STATUS_INTERRUPTED: RecordingStatus

class RigState(_message.Message):
    __slots__ = ("info", "online", "load_n", "holder", "session_id", "steps_seen", "controller", "late_steps", "watchdog_trips", "watchdog_tripped")
    INFO_FIELD_NUMBER: _ClassVar[int]
    ONLINE_FIELD_NUMBER: _ClassVar[int]
    LOAD_N_FIELD_NUMBER: _ClassVar[int]
    HOLDER_FIELD_NUMBER: _ClassVar[int]
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    STEPS_SEEN_FIELD_NUMBER: _ClassVar[int]
    CONTROLLER_FIELD_NUMBER: _ClassVar[int]
    LATE_STEPS_FIELD_NUMBER: _ClassVar[int]
    WATCHDOG_TRIPS_FIELD_NUMBER: _ClassVar[int]
    WATCHDOG_TRIPPED_FIELD_NUMBER: _ClassVar[int]
    info: _rig_pb2.RigInfo
    online: bool
    load_n: float
    holder: str
    session_id: str
    steps_seen: int
    controller: str
    late_steps: int
    watchdog_trips: int
    watchdog_tripped: bool
    def __init__(self, info: _Optional[_Union[_rig_pb2.RigInfo, _Mapping]] = ..., online: _Optional[bool] = ..., load_n: _Optional[float] = ..., holder: _Optional[str] = ..., session_id: _Optional[str] = ..., steps_seen: _Optional[int] = ..., controller: _Optional[str] = ..., late_steps: _Optional[int] = ..., watchdog_trips: _Optional[int] = ..., watchdog_tripped: _Optional[bool] = ...) -> None: ...

class ListRigsRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class ListRigsResponse(_message.Message):
    __slots__ = ("rigs", "pools")
    RIGS_FIELD_NUMBER: _ClassVar[int]
    POOLS_FIELD_NUMBER: _ClassVar[int]
    rigs: _containers.RepeatedCompositeFieldContainer[RigState]
    pools: _containers.RepeatedCompositeFieldContainer[RigPool]
    def __init__(self, rigs: _Optional[_Iterable[_Union[RigState, _Mapping]]] = ..., pools: _Optional[_Iterable[_Union[RigPool, _Mapping]]] = ...) -> None: ...

class RigPool(_message.Message):
    __slots__ = ("name", "members", "free")
    NAME_FIELD_NUMBER: _ClassVar[int]
    MEMBERS_FIELD_NUMBER: _ClassVar[int]
    FREE_FIELD_NUMBER: _ClassVar[int]
    name: str
    members: _containers.RepeatedCompositeFieldContainer[PoolMember]
    free: int
    def __init__(self, name: _Optional[str] = ..., members: _Optional[_Iterable[_Union[PoolMember, _Mapping]]] = ..., free: _Optional[int] = ...) -> None: ...

class PoolMember(_message.Message):
    __slots__ = ("rig_id", "online", "compatible", "excluded")
    RIG_ID_FIELD_NUMBER: _ClassVar[int]
    ONLINE_FIELD_NUMBER: _ClassVar[int]
    COMPATIBLE_FIELD_NUMBER: _ClassVar[int]
    EXCLUDED_FIELD_NUMBER: _ClassVar[int]
    rig_id: str
    online: bool
    compatible: bool
    excluded: str
    def __init__(self, rig_id: _Optional[str] = ..., online: _Optional[bool] = ..., compatible: _Optional[bool] = ..., excluded: _Optional[str] = ...) -> None: ...

class WatchRigsRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class RigChange(_message.Message):
    __slots__ = ("kind", "rig", "reason")
    KIND_FIELD_NUMBER: _ClassVar[int]
    RIG_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    kind: RigChangeKind
    rig: RigState
    reason: str
    def __init__(self, kind: _Optional[_Union[RigChangeKind, str]] = ..., rig: _Optional[_Union[RigState, _Mapping]] = ..., reason: _Optional[str] = ...) -> None: ...

class StreamSamplesRequest(_message.Message):
    __slots__ = ("rig_ids", "max_rate_hz")
    RIG_IDS_FIELD_NUMBER: _ClassVar[int]
    MAX_RATE_HZ_FIELD_NUMBER: _ClassVar[int]
    rig_ids: _containers.RepeatedScalarFieldContainer[str]
    max_rate_hz: float
    def __init__(self, rig_ids: _Optional[_Iterable[str]] = ..., max_rate_hz: _Optional[float] = ...) -> None: ...

class RigSamples(_message.Message):
    __slots__ = ("rig_id", "samples", "skipped", "server_time_unix_ns", "decimated")
    RIG_ID_FIELD_NUMBER: _ClassVar[int]
    SAMPLES_FIELD_NUMBER: _ClassVar[int]
    SKIPPED_FIELD_NUMBER: _ClassVar[int]
    SERVER_TIME_UNIX_NS_FIELD_NUMBER: _ClassVar[int]
    DECIMATED_FIELD_NUMBER: _ClassVar[int]
    rig_id: str
    samples: _rig_pb2.StepSamples
    skipped: int
    server_time_unix_ns: int
    decimated: int
    def __init__(self, rig_id: _Optional[str] = ..., samples: _Optional[_Union[_rig_pb2.StepSamples, _Mapping]] = ..., skipped: _Optional[int] = ..., server_time_unix_ns: _Optional[int] = ..., decimated: _Optional[int] = ...) -> None: ...

class SetLoadRequest(_message.Message):
    __slots__ = ("rig_id", "load_n")
    RIG_ID_FIELD_NUMBER: _ClassVar[int]
    LOAD_N_FIELD_NUMBER: _ClassVar[int]
    rig_id: str
    load_n: float
    def __init__(self, rig_id: _Optional[str] = ..., load_n: _Optional[float] = ...) -> None: ...

class SetLoadResponse(_message.Message):
    __slots__ = ("from_seq",)
    FROM_SEQ_FIELD_NUMBER: _ClassVar[int]
    from_seq: int
    def __init__(self, from_seq: _Optional[int] = ...) -> None: ...

class AcquireRigRequest(_message.Message):
    __slots__ = ("rig_id", "ttl_ms")
    RIG_ID_FIELD_NUMBER: _ClassVar[int]
    TTL_MS_FIELD_NUMBER: _ClassVar[int]
    rig_id: str
    ttl_ms: int
    def __init__(self, rig_id: _Optional[str] = ..., ttl_ms: _Optional[int] = ...) -> None: ...

class RigGrant(_message.Message):
    __slots__ = ("rig_id", "holder", "ttl_ms")
    RIG_ID_FIELD_NUMBER: _ClassVar[int]
    HOLDER_FIELD_NUMBER: _ClassVar[int]
    TTL_MS_FIELD_NUMBER: _ClassVar[int]
    rig_id: str
    holder: str
    ttl_ms: int
    def __init__(self, rig_id: _Optional[str] = ..., holder: _Optional[str] = ..., ttl_ms: _Optional[int] = ...) -> None: ...

class RenewRigRequest(_message.Message):
    __slots__ = ("rig_id", "ttl_ms")
    RIG_ID_FIELD_NUMBER: _ClassVar[int]
    TTL_MS_FIELD_NUMBER: _ClassVar[int]
    rig_id: str
    ttl_ms: int
    def __init__(self, rig_id: _Optional[str] = ..., ttl_ms: _Optional[int] = ...) -> None: ...

class ReleaseRigRequest(_message.Message):
    __slots__ = ("rig_id", "reason")
    RIG_ID_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    rig_id: str
    reason: str
    def __init__(self, rig_id: _Optional[str] = ..., reason: _Optional[str] = ...) -> None: ...

class ReleaseRigResponse(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class ResetRigRequest(_message.Message):
    __slots__ = ("rig_id", "seed", "tau_s", "load_n")
    RIG_ID_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    TAU_S_FIELD_NUMBER: _ClassVar[int]
    LOAD_N_FIELD_NUMBER: _ClassVar[int]
    rig_id: str
    seed: int
    tau_s: float
    load_n: float
    def __init__(self, rig_id: _Optional[str] = ..., seed: _Optional[int] = ..., tau_s: _Optional[float] = ..., load_n: _Optional[float] = ...) -> None: ...

class ResetRigResponse(_message.Message):
    __slots__ = ("info",)
    INFO_FIELD_NUMBER: _ClassVar[int]
    info: _rig_pb2.RigInfo
    def __init__(self, info: _Optional[_Union[_rig_pb2.RigInfo, _Mapping]] = ...) -> None: ...

class StepRigRequest(_message.Message):
    __slots__ = ("rig_id", "pressure_mpa", "load_n")
    RIG_ID_FIELD_NUMBER: _ClassVar[int]
    PRESSURE_MPA_FIELD_NUMBER: _ClassVar[int]
    LOAD_N_FIELD_NUMBER: _ClassVar[int]
    rig_id: str
    pressure_mpa: float
    load_n: float
    def __init__(self, rig_id: _Optional[str] = ..., pressure_mpa: _Optional[float] = ..., load_n: _Optional[float] = ...) -> None: ...

class StepRigResponse(_message.Message):
    __slots__ = ("samples",)
    SAMPLES_FIELD_NUMBER: _ClassVar[int]
    samples: _rig_pb2.StepSamples
    def __init__(self, samples: _Optional[_Union[_rig_pb2.StepSamples, _Mapping]] = ...) -> None: ...

class SineSignal(_message.Message):
    __slots__ = ("amplitude_mpa", "offset_mpa", "period_s")
    AMPLITUDE_MPA_FIELD_NUMBER: _ClassVar[int]
    OFFSET_MPA_FIELD_NUMBER: _ClassVar[int]
    PERIOD_S_FIELD_NUMBER: _ClassVar[int]
    amplitude_mpa: float
    offset_mpa: float
    period_s: float
    def __init__(self, amplitude_mpa: _Optional[float] = ..., offset_mpa: _Optional[float] = ..., period_s: _Optional[float] = ...) -> None: ...

class UniformSignal(_message.Message):
    __slots__ = ("low_mpa", "high_mpa")
    LOW_MPA_FIELD_NUMBER: _ClassVar[int]
    HIGH_MPA_FIELD_NUMBER: _ClassVar[int]
    low_mpa: float
    high_mpa: float
    def __init__(self, low_mpa: _Optional[float] = ..., high_mpa: _Optional[float] = ...) -> None: ...

class LogisticSignal(_message.Message):
    __slots__ = ("a", "y0", "low_mpa", "high_mpa")
    A_FIELD_NUMBER: _ClassVar[int]
    Y0_FIELD_NUMBER: _ClassVar[int]
    LOW_MPA_FIELD_NUMBER: _ClassVar[int]
    HIGH_MPA_FIELD_NUMBER: _ClassVar[int]
    a: float
    y0: float
    low_mpa: float
    high_mpa: float
    def __init__(self, a: _Optional[float] = ..., y0: _Optional[float] = ..., low_mpa: _Optional[float] = ..., high_mpa: _Optional[float] = ...) -> None: ...

class RosslerSignal(_message.Message):
    __slots__ = ("a", "b", "c", "sample_interval", "low_mpa", "high_mpa")
    A_FIELD_NUMBER: _ClassVar[int]
    B_FIELD_NUMBER: _ClassVar[int]
    C_FIELD_NUMBER: _ClassVar[int]
    SAMPLE_INTERVAL_FIELD_NUMBER: _ClassVar[int]
    LOW_MPA_FIELD_NUMBER: _ClassVar[int]
    HIGH_MPA_FIELD_NUMBER: _ClassVar[int]
    a: float
    b: float
    c: float
    sample_interval: float
    low_mpa: float
    high_mpa: float
    def __init__(self, a: _Optional[float] = ..., b: _Optional[float] = ..., c: _Optional[float] = ..., sample_interval: _Optional[float] = ..., low_mpa: _Optional[float] = ..., high_mpa: _Optional[float] = ...) -> None: ...

class Narma2Signal(_message.Message):
    __slots__ = ("low_mpa", "high_mpa")
    LOW_MPA_FIELD_NUMBER: _ClassVar[int]
    HIGH_MPA_FIELD_NUMBER: _ClassVar[int]
    low_mpa: float
    high_mpa: float
    def __init__(self, low_mpa: _Optional[float] = ..., high_mpa: _Optional[float] = ...) -> None: ...

class SequenceSignal(_message.Message):
    __slots__ = ("values_mpa",)
    VALUES_MPA_FIELD_NUMBER: _ClassVar[int]
    values_mpa: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, values_mpa: _Optional[_Iterable[float]] = ...) -> None: ...

class ConstantSignal(_message.Message):
    __slots__ = ("pressure_mpa",)
    PRESSURE_MPA_FIELD_NUMBER: _ClassVar[int]
    pressure_mpa: float
    def __init__(self, pressure_mpa: _Optional[float] = ...) -> None: ...

class Signal(_message.Message):
    __slots__ = ("sine", "uniform", "logistic", "rossler", "narma2", "sequence", "constant", "seed")
    SINE_FIELD_NUMBER: _ClassVar[int]
    UNIFORM_FIELD_NUMBER: _ClassVar[int]
    LOGISTIC_FIELD_NUMBER: _ClassVar[int]
    ROSSLER_FIELD_NUMBER: _ClassVar[int]
    NARMA2_FIELD_NUMBER: _ClassVar[int]
    SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    CONSTANT_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    sine: SineSignal
    uniform: UniformSignal
    logistic: LogisticSignal
    rossler: RosslerSignal
    narma2: Narma2Signal
    sequence: SequenceSignal
    constant: ConstantSignal
    seed: int
    def __init__(self, sine: _Optional[_Union[SineSignal, _Mapping]] = ..., uniform: _Optional[_Union[UniformSignal, _Mapping]] = ..., logistic: _Optional[_Union[LogisticSignal, _Mapping]] = ..., rossler: _Optional[_Union[RosslerSignal, _Mapping]] = ..., narma2: _Optional[_Union[Narma2Signal, _Mapping]] = ..., sequence: _Optional[_Union[SequenceSignal, _Mapping]] = ..., constant: _Optional[_Union[ConstantSignal, _Mapping]] = ..., seed: _Optional[int] = ...) -> None: ...

class LoadSchedule(_message.Message):
    __slots__ = ("start_n", "stop_n", "step_n", "every_steps")
    START_N_FIELD_NUMBER: _ClassVar[int]
    STOP_N_FIELD_NUMBER: _ClassVar[int]
    STEP_N_FIELD_NUMBER: _ClassVar[int]
    EVERY_STEPS_FIELD_NUMBER: _ClassVar[int]
    start_n: float
    stop_n: float
    step_n: float
    every_steps: int
    def __init__(self, start_n: _Optional[float] = ..., stop_n: _Optional[float] = ..., step_n: _Optional[float] = ..., every_steps: _Optional[int] = ...) -> None: ...

class Target(_message.Message):
    __slots__ = ("kind", "sensor", "subsample")
    KIND_FIELD_NUMBER: _ClassVar[int]
    SENSOR_FIELD_NUMBER: _ClassVar[int]
    SUBSAMPLE_FIELD_NUMBER: _ClassVar[int]
    kind: TargetKind
    sensor: str
    subsample: int
    def __init__(self, kind: _Optional[_Union[TargetKind, str]] = ..., sensor: _Optional[str] = ..., subsample: _Optional[int] = ...) -> None: ...

class Phase(_message.Message):
    __slots__ = ("kind", "steps", "signals", "signal_offset", "load", "target", "label", "ridge", "new_training_set", "rig_loads", "online")
    KIND_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    SIGNALS_FIELD_NUMBER: _ClassVar[int]
    SIGNAL_OFFSET_FIELD_NUMBER: _ClassVar[int]
    LOAD_FIELD_NUMBER: _ClassVar[int]
    TARGET_FIELD_NUMBER: _ClassVar[int]
    LABEL_FIELD_NUMBER: _ClassVar[int]
    RIDGE_FIELD_NUMBER: _ClassVar[int]
    NEW_TRAINING_SET_FIELD_NUMBER: _ClassVar[int]
    RIG_LOADS_FIELD_NUMBER: _ClassVar[int]
    ONLINE_FIELD_NUMBER: _ClassVar[int]
    kind: PhaseKind
    steps: int
    signals: _containers.RepeatedCompositeFieldContainer[Signal]
    signal_offset: int
    load: LoadSchedule
    target: Target
    label: str
    ridge: RidgeSettings
    new_training_set: bool
    rig_loads: _containers.RepeatedCompositeFieldContainer[RigLoad]
    online: OnlineLearning
    def __init__(self, kind: _Optional[_Union[PhaseKind, str]] = ..., steps: _Optional[int] = ..., signals: _Optional[_Iterable[_Union[Signal, _Mapping]]] = ..., signal_offset: _Optional[int] = ..., load: _Optional[_Union[LoadSchedule, _Mapping]] = ..., target: _Optional[_Union[Target, _Mapping]] = ..., label: _Optional[str] = ..., ridge: _Optional[_Union[RidgeSettings, _Mapping]] = ..., new_training_set: _Optional[bool] = ..., rig_loads: _Optional[_Iterable[_Union[RigLoad, _Mapping]]] = ..., online: _Optional[_Union[OnlineLearning, _Mapping]] = ...) -> None: ...

class OnlineLearning(_message.Message):
    __slots__ = ("learner", "forgetting_factor", "alpha", "intercept", "learning_rate", "normalised", "fit_intercept", "every_steps", "start_step", "stop_step", "resume", "standardise")
    LEARNER_FIELD_NUMBER: _ClassVar[int]
    FORGETTING_FACTOR_FIELD_NUMBER: _ClassVar[int]
    ALPHA_FIELD_NUMBER: _ClassVar[int]
    INTERCEPT_FIELD_NUMBER: _ClassVar[int]
    LEARNING_RATE_FIELD_NUMBER: _ClassVar[int]
    NORMALISED_FIELD_NUMBER: _ClassVar[int]
    FIT_INTERCEPT_FIELD_NUMBER: _ClassVar[int]
    EVERY_STEPS_FIELD_NUMBER: _ClassVar[int]
    START_STEP_FIELD_NUMBER: _ClassVar[int]
    STOP_STEP_FIELD_NUMBER: _ClassVar[int]
    RESUME_FIELD_NUMBER: _ClassVar[int]
    STANDARDISE_FIELD_NUMBER: _ClassVar[int]
    learner: OnlineLearnerKind
    forgetting_factor: float
    alpha: float
    intercept: OnlineIntercept
    learning_rate: float
    normalised: bool
    fit_intercept: bool
    every_steps: int
    start_step: int
    stop_step: int
    resume: bool
    standardise: bool
    def __init__(self, learner: _Optional[_Union[OnlineLearnerKind, str]] = ..., forgetting_factor: _Optional[float] = ..., alpha: _Optional[float] = ..., intercept: _Optional[_Union[OnlineIntercept, str]] = ..., learning_rate: _Optional[float] = ..., normalised: _Optional[bool] = ..., fit_intercept: _Optional[bool] = ..., every_steps: _Optional[int] = ..., start_step: _Optional[int] = ..., stop_step: _Optional[int] = ..., resume: _Optional[bool] = ..., standardise: _Optional[bool] = ...) -> None: ...

class RigLoad(_message.Message):
    __slots__ = ("rig_id", "schedule")
    RIG_ID_FIELD_NUMBER: _ClassVar[int]
    SCHEDULE_FIELD_NUMBER: _ClassVar[int]
    rig_id: str
    schedule: LoadSchedule
    def __init__(self, rig_id: _Optional[str] = ..., schedule: _Optional[_Union[LoadSchedule, _Mapping]] = ...) -> None: ...

class RidgeSettings(_message.Message):
    __slots__ = ("lambda_grid",)
    LAMBDA_FIELD_NUMBER: _ClassVar[int]
    LAMBDA_GRID_FIELD_NUMBER: _ClassVar[int]
    lambda_grid: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, lambda_grid: _Optional[_Iterable[float]] = ..., **kwargs) -> None: ...

class CreateSessionRequest(_message.Message):
    __slots__ = ("rig_ids", "sensors", "clamp_min_mpa", "clamp_max_mpa", "ridge", "record", "reset_seed", "tau_s", "load_n", "visibility", "rig_settings")
    RIG_IDS_FIELD_NUMBER: _ClassVar[int]
    SENSORS_FIELD_NUMBER: _ClassVar[int]
    CLAMP_MIN_MPA_FIELD_NUMBER: _ClassVar[int]
    CLAMP_MAX_MPA_FIELD_NUMBER: _ClassVar[int]
    RIDGE_FIELD_NUMBER: _ClassVar[int]
    RECORD_FIELD_NUMBER: _ClassVar[int]
    RESET_SEED_FIELD_NUMBER: _ClassVar[int]
    TAU_S_FIELD_NUMBER: _ClassVar[int]
    LOAD_N_FIELD_NUMBER: _ClassVar[int]
    VISIBILITY_FIELD_NUMBER: _ClassVar[int]
    RIG_SETTINGS_FIELD_NUMBER: _ClassVar[int]
    rig_ids: _containers.RepeatedScalarFieldContainer[str]
    sensors: _containers.RepeatedScalarFieldContainer[str]
    clamp_min_mpa: float
    clamp_max_mpa: float
    ridge: RidgeSettings
    record: bool
    reset_seed: int
    tau_s: float
    load_n: float
    visibility: Visibility
    rig_settings: _containers.RepeatedCompositeFieldContainer[RigSettings]
    def __init__(self, rig_ids: _Optional[_Iterable[str]] = ..., sensors: _Optional[_Iterable[str]] = ..., clamp_min_mpa: _Optional[float] = ..., clamp_max_mpa: _Optional[float] = ..., ridge: _Optional[_Union[RidgeSettings, _Mapping]] = ..., record: _Optional[bool] = ..., reset_seed: _Optional[int] = ..., tau_s: _Optional[float] = ..., load_n: _Optional[float] = ..., visibility: _Optional[_Union[Visibility, str]] = ..., rig_settings: _Optional[_Iterable[_Union[RigSettings, _Mapping]]] = ...) -> None: ...

class RigSettings(_message.Message):
    __slots__ = ("rig_id", "sensors", "clamp_min_mpa", "clamp_max_mpa")
    RIG_ID_FIELD_NUMBER: _ClassVar[int]
    SENSORS_FIELD_NUMBER: _ClassVar[int]
    CLAMP_MIN_MPA_FIELD_NUMBER: _ClassVar[int]
    CLAMP_MAX_MPA_FIELD_NUMBER: _ClassVar[int]
    rig_id: str
    sensors: _containers.RepeatedScalarFieldContainer[str]
    clamp_min_mpa: float
    clamp_max_mpa: float
    def __init__(self, rig_id: _Optional[str] = ..., sensors: _Optional[_Iterable[str]] = ..., clamp_min_mpa: _Optional[float] = ..., clamp_max_mpa: _Optional[float] = ...) -> None: ...

class SessionInfo(_message.Message):
    __slots__ = ("session_id", "owner", "rig_ids", "sensors", "state_dim", "outputs", "state", "steps", "collected", "has_readout", "closed_loop", "recording_id", "error", "queued_phases", "clamp_min_mpa", "clamp_max_mpa", "phase", "phase_kind", "last_train", "rig_settings", "control", "notice")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    OWNER_FIELD_NUMBER: _ClassVar[int]
    RIG_IDS_FIELD_NUMBER: _ClassVar[int]
    SENSORS_FIELD_NUMBER: _ClassVar[int]
    STATE_DIM_FIELD_NUMBER: _ClassVar[int]
    OUTPUTS_FIELD_NUMBER: _ClassVar[int]
    STATE_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    COLLECTED_FIELD_NUMBER: _ClassVar[int]
    HAS_READOUT_FIELD_NUMBER: _ClassVar[int]
    CLOSED_LOOP_FIELD_NUMBER: _ClassVar[int]
    RECORDING_ID_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    QUEUED_PHASES_FIELD_NUMBER: _ClassVar[int]
    CLAMP_MIN_MPA_FIELD_NUMBER: _ClassVar[int]
    CLAMP_MAX_MPA_FIELD_NUMBER: _ClassVar[int]
    PHASE_FIELD_NUMBER: _ClassVar[int]
    PHASE_KIND_FIELD_NUMBER: _ClassVar[int]
    LAST_TRAIN_FIELD_NUMBER: _ClassVar[int]
    RIG_SETTINGS_FIELD_NUMBER: _ClassVar[int]
    CONTROL_FIELD_NUMBER: _ClassVar[int]
    NOTICE_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    owner: str
    rig_ids: _containers.RepeatedScalarFieldContainer[str]
    sensors: _containers.RepeatedScalarFieldContainer[str]
    state_dim: int
    outputs: int
    state: SessionStateKind
    steps: int
    collected: int
    has_readout: bool
    closed_loop: bool
    recording_id: str
    error: str
    queued_phases: int
    clamp_min_mpa: float
    clamp_max_mpa: float
    phase: str
    phase_kind: PhaseKind
    last_train: TrainResponse
    rig_settings: _containers.RepeatedCompositeFieldContainer[RigSettings]
    control: ControlTiming
    notice: str
    def __init__(self, session_id: _Optional[str] = ..., owner: _Optional[str] = ..., rig_ids: _Optional[_Iterable[str]] = ..., sensors: _Optional[_Iterable[str]] = ..., state_dim: _Optional[int] = ..., outputs: _Optional[int] = ..., state: _Optional[_Union[SessionStateKind, str]] = ..., steps: _Optional[int] = ..., collected: _Optional[int] = ..., has_readout: _Optional[bool] = ..., closed_loop: _Optional[bool] = ..., recording_id: _Optional[str] = ..., error: _Optional[str] = ..., queued_phases: _Optional[int] = ..., clamp_min_mpa: _Optional[float] = ..., clamp_max_mpa: _Optional[float] = ..., phase: _Optional[str] = ..., phase_kind: _Optional[_Union[PhaseKind, str]] = ..., last_train: _Optional[_Union[TrainResponse, _Mapping]] = ..., rig_settings: _Optional[_Iterable[_Union[RigSettings, _Mapping]]] = ..., control: _Optional[_Union[ControlTiming, _Mapping]] = ..., notice: _Optional[str] = ...) -> None: ...

class ControlTiming(_message.Message):
    __slots__ = ("steps", "latency_p50_s", "latency_p99_s", "latency_p999_s", "latency_max_s", "start_spread_p50_s", "start_spread_p99_s", "start_spread_max_s", "late_steps", "late_steps_server")
    STEPS_FIELD_NUMBER: _ClassVar[int]
    LATENCY_P50_S_FIELD_NUMBER: _ClassVar[int]
    LATENCY_P99_S_FIELD_NUMBER: _ClassVar[int]
    LATENCY_P999_S_FIELD_NUMBER: _ClassVar[int]
    LATENCY_MAX_S_FIELD_NUMBER: _ClassVar[int]
    START_SPREAD_P50_S_FIELD_NUMBER: _ClassVar[int]
    START_SPREAD_P99_S_FIELD_NUMBER: _ClassVar[int]
    START_SPREAD_MAX_S_FIELD_NUMBER: _ClassVar[int]
    LATE_STEPS_FIELD_NUMBER: _ClassVar[int]
    LATE_STEPS_SERVER_FIELD_NUMBER: _ClassVar[int]
    steps: int
    latency_p50_s: float
    latency_p99_s: float
    latency_p999_s: float
    latency_max_s: float
    start_spread_p50_s: float
    start_spread_p99_s: float
    start_spread_max_s: float
    late_steps: int
    late_steps_server: int
    def __init__(self, steps: _Optional[int] = ..., latency_p50_s: _Optional[float] = ..., latency_p99_s: _Optional[float] = ..., latency_p999_s: _Optional[float] = ..., latency_max_s: _Optional[float] = ..., start_spread_p50_s: _Optional[float] = ..., start_spread_p99_s: _Optional[float] = ..., start_spread_max_s: _Optional[float] = ..., late_steps: _Optional[int] = ..., late_steps_server: _Optional[int] = ...) -> None: ...

class GetSessionRequest(_message.Message):
    __slots__ = ("session_id",)
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    def __init__(self, session_id: _Optional[str] = ...) -> None: ...

class ListSessionsRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class ListSessionsResponse(_message.Message):
    __slots__ = ("sessions",)
    SESSIONS_FIELD_NUMBER: _ClassVar[int]
    sessions: _containers.RepeatedCompositeFieldContainer[SessionInfo]
    def __init__(self, sessions: _Optional[_Iterable[_Union[SessionInfo, _Mapping]]] = ...) -> None: ...

class RunRequest(_message.Message):
    __slots__ = ("session_id", "phases", "wait")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    PHASES_FIELD_NUMBER: _ClassVar[int]
    WAIT_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    phases: _containers.RepeatedCompositeFieldContainer[Phase]
    wait: bool
    def __init__(self, session_id: _Optional[str] = ..., phases: _Optional[_Iterable[_Union[Phase, _Mapping]]] = ..., wait: _Optional[bool] = ...) -> None: ...

class RunResponse(_message.Message):
    __slots__ = ("first_step", "session", "results")
    FIRST_STEP_FIELD_NUMBER: _ClassVar[int]
    SESSION_FIELD_NUMBER: _ClassVar[int]
    RESULTS_FIELD_NUMBER: _ClassVar[int]
    first_step: int
    session: SessionInfo
    results: _containers.RepeatedCompositeFieldContainer[PhaseResult]
    def __init__(self, first_step: _Optional[int] = ..., session: _Optional[_Union[SessionInfo, _Mapping]] = ..., results: _Optional[_Iterable[_Union[PhaseResult, _Mapping]]] = ...) -> None: ...

class TrainRequest(_message.Message):
    __slots__ = ("session_id", "ridge")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    RIDGE_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    ridge: RidgeSettings
    def __init__(self, session_id: _Optional[str] = ..., ridge: _Optional[_Union[RidgeSettings, _Mapping]] = ...) -> None: ...

class TrainResponse(_message.Message):
    __slots__ = ("train_nmse", "validation_nmse", "rows")
    TRAIN_NMSE_FIELD_NUMBER: _ClassVar[int]
    VALIDATION_NMSE_FIELD_NUMBER: _ClassVar[int]
    LAMBDA_FIELD_NUMBER: _ClassVar[int]
    ROWS_FIELD_NUMBER: _ClassVar[int]
    train_nmse: _containers.RepeatedScalarFieldContainer[float]
    validation_nmse: float
    rows: int
    def __init__(self, train_nmse: _Optional[_Iterable[float]] = ..., validation_nmse: _Optional[float] = ..., rows: _Optional[int] = ..., **kwargs) -> None: ...

class SetModeRequest(_message.Message):
    __slots__ = ("session_id", "closed")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    CLOSED_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    closed: bool
    def __init__(self, session_id: _Optional[str] = ..., closed: _Optional[bool] = ...) -> None: ...

class SetModeResponse(_message.Message):
    __slots__ = ("from_step",)
    FROM_STEP_FIELD_NUMBER: _ClassVar[int]
    from_step: int
    def __init__(self, from_step: _Optional[int] = ...) -> None: ...

class SetSessionLoadRequest(_message.Message):
    __slots__ = ("session_id", "load_n", "schedule", "rig_loads")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    LOAD_N_FIELD_NUMBER: _ClassVar[int]
    SCHEDULE_FIELD_NUMBER: _ClassVar[int]
    RIG_LOADS_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    load_n: float
    schedule: LoadSchedule
    rig_loads: _containers.RepeatedCompositeFieldContainer[RigLoad]
    def __init__(self, session_id: _Optional[str] = ..., load_n: _Optional[float] = ..., schedule: _Optional[_Union[LoadSchedule, _Mapping]] = ..., rig_loads: _Optional[_Iterable[_Union[RigLoad, _Mapping]]] = ...) -> None: ...

class SetSessionLoadResponse(_message.Message):
    __slots__ = ("from_step",)
    FROM_STEP_FIELD_NUMBER: _ClassVar[int]
    from_step: int
    def __init__(self, from_step: _Optional[int] = ...) -> None: ...

class StreamStepsRequest(_message.Message):
    __slots__ = ("session_id", "include_state", "include_samples", "from_step", "max_rate_hz")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    INCLUDE_STATE_FIELD_NUMBER: _ClassVar[int]
    INCLUDE_SAMPLES_FIELD_NUMBER: _ClassVar[int]
    FROM_STEP_FIELD_NUMBER: _ClassVar[int]
    MAX_RATE_HZ_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    include_state: bool
    include_samples: bool
    from_step: int
    max_rate_hz: float
    def __init__(self, session_id: _Optional[str] = ..., include_state: _Optional[bool] = ..., include_samples: _Optional[bool] = ..., from_step: _Optional[int] = ..., max_rate_hz: _Optional[float] = ...) -> None: ...

class StepEvent(_message.Message):
    __slots__ = ("n", "phase", "phase_kind", "closed", "u_mpa", "y_hat", "target", "load_n", "state", "samples", "skipped", "server_time_unix_ns", "decimated", "replayed", "readout_version", "weight_change_norm", "notice")
    N_FIELD_NUMBER: _ClassVar[int]
    PHASE_FIELD_NUMBER: _ClassVar[int]
    PHASE_KIND_FIELD_NUMBER: _ClassVar[int]
    CLOSED_FIELD_NUMBER: _ClassVar[int]
    U_MPA_FIELD_NUMBER: _ClassVar[int]
    Y_HAT_FIELD_NUMBER: _ClassVar[int]
    TARGET_FIELD_NUMBER: _ClassVar[int]
    LOAD_N_FIELD_NUMBER: _ClassVar[int]
    STATE_FIELD_NUMBER: _ClassVar[int]
    SAMPLES_FIELD_NUMBER: _ClassVar[int]
    SKIPPED_FIELD_NUMBER: _ClassVar[int]
    SERVER_TIME_UNIX_NS_FIELD_NUMBER: _ClassVar[int]
    DECIMATED_FIELD_NUMBER: _ClassVar[int]
    REPLAYED_FIELD_NUMBER: _ClassVar[int]
    READOUT_VERSION_FIELD_NUMBER: _ClassVar[int]
    WEIGHT_CHANGE_NORM_FIELD_NUMBER: _ClassVar[int]
    NOTICE_FIELD_NUMBER: _ClassVar[int]
    n: int
    phase: str
    phase_kind: PhaseKind
    closed: bool
    u_mpa: _containers.RepeatedScalarFieldContainer[float]
    y_hat: _containers.RepeatedScalarFieldContainer[float]
    target: _containers.RepeatedScalarFieldContainer[float]
    load_n: _containers.RepeatedScalarFieldContainer[float]
    state: _containers.RepeatedScalarFieldContainer[float]
    samples: _containers.RepeatedCompositeFieldContainer[_rig_pb2.StepSamples]
    skipped: int
    server_time_unix_ns: int
    decimated: int
    replayed: bool
    readout_version: int
    weight_change_norm: float
    notice: str
    def __init__(self, n: _Optional[int] = ..., phase: _Optional[str] = ..., phase_kind: _Optional[_Union[PhaseKind, str]] = ..., closed: _Optional[bool] = ..., u_mpa: _Optional[_Iterable[float]] = ..., y_hat: _Optional[_Iterable[float]] = ..., target: _Optional[_Iterable[float]] = ..., load_n: _Optional[_Iterable[float]] = ..., state: _Optional[_Iterable[float]] = ..., samples: _Optional[_Iterable[_Union[_rig_pb2.StepSamples, _Mapping]]] = ..., skipped: _Optional[int] = ..., server_time_unix_ns: _Optional[int] = ..., decimated: _Optional[int] = ..., replayed: _Optional[bool] = ..., readout_version: _Optional[int] = ..., weight_change_norm: _Optional[float] = ..., notice: _Optional[str] = ...) -> None: ...

class WatchSessionsRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class SessionChange(_message.Message):
    __slots__ = ("kind", "session", "step", "result", "detail", "server_time_unix_ns")
    KIND_FIELD_NUMBER: _ClassVar[int]
    SESSION_FIELD_NUMBER: _ClassVar[int]
    STEP_FIELD_NUMBER: _ClassVar[int]
    RESULT_FIELD_NUMBER: _ClassVar[int]
    DETAIL_FIELD_NUMBER: _ClassVar[int]
    SERVER_TIME_UNIX_NS_FIELD_NUMBER: _ClassVar[int]
    kind: SessionChangeKind
    session: SessionInfo
    step: int
    result: PhaseResult
    detail: str
    server_time_unix_ns: int
    def __init__(self, kind: _Optional[_Union[SessionChangeKind, str]] = ..., session: _Optional[_Union[SessionInfo, _Mapping]] = ..., step: _Optional[int] = ..., result: _Optional[_Union[PhaseResult, _Mapping]] = ..., detail: _Optional[str] = ..., server_time_unix_ns: _Optional[int] = ...) -> None: ...

class RunProtocolRequest(_message.Message):
    __slots__ = ("session", "session_id", "phases", "stream_steps", "include_state")
    SESSION_FIELD_NUMBER: _ClassVar[int]
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    PHASES_FIELD_NUMBER: _ClassVar[int]
    STREAM_STEPS_FIELD_NUMBER: _ClassVar[int]
    INCLUDE_STATE_FIELD_NUMBER: _ClassVar[int]
    session: CreateSessionRequest
    session_id: str
    phases: _containers.RepeatedCompositeFieldContainer[Phase]
    stream_steps: bool
    include_state: bool
    def __init__(self, session: _Optional[_Union[CreateSessionRequest, _Mapping]] = ..., session_id: _Optional[str] = ..., phases: _Optional[_Iterable[_Union[Phase, _Mapping]]] = ..., stream_steps: _Optional[bool] = ..., include_state: _Optional[bool] = ...) -> None: ...

class PhaseResult(_message.Message):
    __slots__ = ("index", "label", "kind", "first_step", "steps", "train", "nmse", "output_nmse", "online_updates", "readout_version")
    INDEX_FIELD_NUMBER: _ClassVar[int]
    LABEL_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    FIRST_STEP_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    TRAIN_FIELD_NUMBER: _ClassVar[int]
    NMSE_FIELD_NUMBER: _ClassVar[int]
    OUTPUT_NMSE_FIELD_NUMBER: _ClassVar[int]
    ONLINE_UPDATES_FIELD_NUMBER: _ClassVar[int]
    READOUT_VERSION_FIELD_NUMBER: _ClassVar[int]
    index: int
    label: str
    kind: PhaseKind
    first_step: int
    steps: int
    train: TrainResponse
    nmse: float
    output_nmse: _containers.RepeatedScalarFieldContainer[float]
    online_updates: int
    readout_version: int
    def __init__(self, index: _Optional[int] = ..., label: _Optional[str] = ..., kind: _Optional[_Union[PhaseKind, str]] = ..., first_step: _Optional[int] = ..., steps: _Optional[int] = ..., train: _Optional[_Union[TrainResponse, _Mapping]] = ..., nmse: _Optional[float] = ..., output_nmse: _Optional[_Iterable[float]] = ..., online_updates: _Optional[int] = ..., readout_version: _Optional[int] = ...) -> None: ...

class Progress(_message.Message):
    __slots__ = ("phase_index", "label", "done_steps", "total_steps")
    PHASE_INDEX_FIELD_NUMBER: _ClassVar[int]
    LABEL_FIELD_NUMBER: _ClassVar[int]
    DONE_STEPS_FIELD_NUMBER: _ClassVar[int]
    TOTAL_STEPS_FIELD_NUMBER: _ClassVar[int]
    phase_index: int
    label: str
    done_steps: int
    total_steps: int
    def __init__(self, phase_index: _Optional[int] = ..., label: _Optional[str] = ..., done_steps: _Optional[int] = ..., total_steps: _Optional[int] = ...) -> None: ...

class ProtocolEvent(_message.Message):
    __slots__ = ("started", "progress", "phase_done", "step", "finished", "notice")
    STARTED_FIELD_NUMBER: _ClassVar[int]
    PROGRESS_FIELD_NUMBER: _ClassVar[int]
    PHASE_DONE_FIELD_NUMBER: _ClassVar[int]
    STEP_FIELD_NUMBER: _ClassVar[int]
    FINISHED_FIELD_NUMBER: _ClassVar[int]
    NOTICE_FIELD_NUMBER: _ClassVar[int]
    started: SessionInfo
    progress: Progress
    phase_done: PhaseResult
    step: StepEvent
    finished: SessionInfo
    notice: str
    def __init__(self, started: _Optional[_Union[SessionInfo, _Mapping]] = ..., progress: _Optional[_Union[Progress, _Mapping]] = ..., phase_done: _Optional[_Union[PhaseResult, _Mapping]] = ..., step: _Optional[_Union[StepEvent, _Mapping]] = ..., finished: _Optional[_Union[SessionInfo, _Mapping]] = ..., notice: _Optional[str] = ...) -> None: ...

class StopSessionRequest(_message.Message):
    __slots__ = ("session_id", "reason")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    reason: str
    def __init__(self, session_id: _Optional[str] = ..., reason: _Optional[str] = ...) -> None: ...

class DeleteSessionRequest(_message.Message):
    __slots__ = ("session_id", "reason")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    reason: str
    def __init__(self, session_id: _Optional[str] = ..., reason: _Optional[str] = ...) -> None: ...

class DeleteSessionResponse(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class SetReadoutVisibilityRequest(_message.Message):
    __slots__ = ("session_id", "visibility")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    VISIBILITY_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    visibility: Visibility
    def __init__(self, session_id: _Optional[str] = ..., visibility: _Optional[_Union[Visibility, str]] = ...) -> None: ...

class SetReadoutVisibilityResponse(_message.Message):
    __slots__ = ("visibility",)
    VISIBILITY_FIELD_NUMBER: _ClassVar[int]
    visibility: Visibility
    def __init__(self, visibility: _Optional[_Union[Visibility, str]] = ...) -> None: ...

class GetReadoutRequest(_message.Message):
    __slots__ = ("session_id", "version")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    version: int
    def __init__(self, session_id: _Optional[str] = ..., version: _Optional[int] = ...) -> None: ...

class PutReadoutRequest(_message.Message):
    __slots__ = ("session_id", "json")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    JSON_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    json: str
    def __init__(self, session_id: _Optional[str] = ..., json: _Optional[str] = ...) -> None: ...

class ReadoutDocument(_message.Message):
    __slots__ = ("json", "state_dim", "outputs", "owner", "visibility", "version", "step", "kept_versions")
    JSON_FIELD_NUMBER: _ClassVar[int]
    STATE_DIM_FIELD_NUMBER: _ClassVar[int]
    OUTPUTS_FIELD_NUMBER: _ClassVar[int]
    LAMBDA_FIELD_NUMBER: _ClassVar[int]
    OWNER_FIELD_NUMBER: _ClassVar[int]
    VISIBILITY_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    STEP_FIELD_NUMBER: _ClassVar[int]
    KEPT_VERSIONS_FIELD_NUMBER: _ClassVar[int]
    json: str
    state_dim: int
    outputs: int
    owner: str
    visibility: Visibility
    version: int
    step: int
    kept_versions: _containers.RepeatedScalarFieldContainer[int]
    def __init__(self, json: _Optional[str] = ..., state_dim: _Optional[int] = ..., outputs: _Optional[int] = ..., owner: _Optional[str] = ..., visibility: _Optional[_Union[Visibility, str]] = ..., version: _Optional[int] = ..., step: _Optional[int] = ..., kept_versions: _Optional[_Iterable[int]] = ..., **kwargs) -> None: ...

class Matrix(_message.Message):
    __slots__ = ("rows", "cols", "values")
    ROWS_FIELD_NUMBER: _ClassVar[int]
    COLS_FIELD_NUMBER: _ClassVar[int]
    VALUES_FIELD_NUMBER: _ClassVar[int]
    rows: int
    cols: int
    values: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, rows: _Optional[int] = ..., cols: _Optional[int] = ..., values: _Optional[_Iterable[float]] = ...) -> None: ...

class IpcRequest(_message.Message):
    __slots__ = ("recording_id", "states", "input", "washout", "max_degree", "max_delay", "surrogates", "distribution", "input_low", "input_high", "threshold", "seed")
    RECORDING_ID_FIELD_NUMBER: _ClassVar[int]
    STATES_FIELD_NUMBER: _ClassVar[int]
    INPUT_FIELD_NUMBER: _ClassVar[int]
    WASHOUT_FIELD_NUMBER: _ClassVar[int]
    MAX_DEGREE_FIELD_NUMBER: _ClassVar[int]
    MAX_DELAY_FIELD_NUMBER: _ClassVar[int]
    SURROGATES_FIELD_NUMBER: _ClassVar[int]
    DISTRIBUTION_FIELD_NUMBER: _ClassVar[int]
    INPUT_LOW_FIELD_NUMBER: _ClassVar[int]
    INPUT_HIGH_FIELD_NUMBER: _ClassVar[int]
    THRESHOLD_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    recording_id: str
    states: Matrix
    input: _containers.RepeatedScalarFieldContainer[float]
    washout: int
    max_degree: int
    max_delay: str
    surrogates: int
    distribution: str
    input_low: float
    input_high: float
    threshold: str
    seed: int
    def __init__(self, recording_id: _Optional[str] = ..., states: _Optional[_Union[Matrix, _Mapping]] = ..., input: _Optional[_Iterable[float]] = ..., washout: _Optional[int] = ..., max_degree: _Optional[int] = ..., max_delay: _Optional[str] = ..., surrogates: _Optional[int] = ..., distribution: _Optional[str] = ..., input_low: _Optional[float] = ..., input_high: _Optional[float] = ..., threshold: _Optional[str] = ..., seed: _Optional[int] = ...) -> None: ...

class IpcResponse(_message.Message):
    __slots__ = ("json", "total", "rank")
    JSON_FIELD_NUMBER: _ClassVar[int]
    TOTAL_FIELD_NUMBER: _ClassVar[int]
    RANK_FIELD_NUMBER: _ClassVar[int]
    json: str
    total: float
    rank: int
    def __init__(self, json: _Optional[str] = ..., total: _Optional[float] = ..., rank: _Optional[int] = ...) -> None: ...

class BifurcationRequest(_message.Message):
    __slots__ = ("recording_id", "kind", "sensor", "discard_steps", "last_steps", "switch_rule", "trained_amplitude_mpa")
    RECORDING_ID_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    SENSOR_FIELD_NUMBER: _ClassVar[int]
    DISCARD_STEPS_FIELD_NUMBER: _ClassVar[int]
    LAST_STEPS_FIELD_NUMBER: _ClassVar[int]
    SWITCH_RULE_FIELD_NUMBER: _ClassVar[int]
    TRAINED_AMPLITUDE_MPA_FIELD_NUMBER: _ClassVar[int]
    recording_id: str
    kind: BifurcationKind
    sensor: str
    discard_steps: int
    last_steps: int
    switch_rule: str
    trained_amplitude_mpa: float
    def __init__(self, recording_id: _Optional[str] = ..., kind: _Optional[_Union[BifurcationKind, str]] = ..., sensor: _Optional[str] = ..., discard_steps: _Optional[int] = ..., last_steps: _Optional[int] = ..., switch_rule: _Optional[str] = ..., trained_amplitude_mpa: _Optional[float] = ...) -> None: ...

class LoadBranches(_message.Message):
    __slots__ = ("load_n", "values", "regime", "dominant_period_s", "period_steps", "period_s", "amplitude_mpa", "rides_clamp", "clamp_share", "spectral_concentration")
    LOAD_N_FIELD_NUMBER: _ClassVar[int]
    VALUES_FIELD_NUMBER: _ClassVar[int]
    REGIME_FIELD_NUMBER: _ClassVar[int]
    DOMINANT_PERIOD_S_FIELD_NUMBER: _ClassVar[int]
    PERIOD_STEPS_FIELD_NUMBER: _ClassVar[int]
    PERIOD_S_FIELD_NUMBER: _ClassVar[int]
    AMPLITUDE_MPA_FIELD_NUMBER: _ClassVar[int]
    RIDES_CLAMP_FIELD_NUMBER: _ClassVar[int]
    CLAMP_SHARE_FIELD_NUMBER: _ClassVar[int]
    SPECTRAL_CONCENTRATION_FIELD_NUMBER: _ClassVar[int]
    load_n: float
    values: _containers.RepeatedScalarFieldContainer[float]
    regime: str
    dominant_period_s: float
    period_steps: float
    period_s: float
    amplitude_mpa: float
    rides_clamp: bool
    clamp_share: float
    spectral_concentration: float
    def __init__(self, load_n: _Optional[float] = ..., values: _Optional[_Iterable[float]] = ..., regime: _Optional[str] = ..., dominant_period_s: _Optional[float] = ..., period_steps: _Optional[float] = ..., period_s: _Optional[float] = ..., amplitude_mpa: _Optional[float] = ..., rides_clamp: _Optional[bool] = ..., clamp_share: _Optional[float] = ..., spectral_concentration: _Optional[float] = ...) -> None: ...

class BifurcationResponse(_message.Message):
    __slots__ = ("loads", "switch_load_n", "switch_change", "switch_rule", "switch_reason", "switch_detail_json")
    LOADS_FIELD_NUMBER: _ClassVar[int]
    SWITCH_LOAD_N_FIELD_NUMBER: _ClassVar[int]
    SWITCH_CHANGE_FIELD_NUMBER: _ClassVar[int]
    SWITCH_RULE_FIELD_NUMBER: _ClassVar[int]
    SWITCH_REASON_FIELD_NUMBER: _ClassVar[int]
    SWITCH_DETAIL_JSON_FIELD_NUMBER: _ClassVar[int]
    loads: _containers.RepeatedCompositeFieldContainer[LoadBranches]
    switch_load_n: float
    switch_change: str
    switch_rule: str
    switch_reason: str
    switch_detail_json: str
    def __init__(self, loads: _Optional[_Iterable[_Union[LoadBranches, _Mapping]]] = ..., switch_load_n: _Optional[float] = ..., switch_change: _Optional[str] = ..., switch_rule: _Optional[str] = ..., switch_reason: _Optional[str] = ..., switch_detail_json: _Optional[str] = ...) -> None: ...

class SetRecordingVisibilityRequest(_message.Message):
    __slots__ = ("recording_id", "visibility")
    RECORDING_ID_FIELD_NUMBER: _ClassVar[int]
    VISIBILITY_FIELD_NUMBER: _ClassVar[int]
    recording_id: str
    visibility: Visibility
    def __init__(self, recording_id: _Optional[str] = ..., visibility: _Optional[_Union[Visibility, str]] = ...) -> None: ...

class ListRecordingsRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class ListRecordingsResponse(_message.Message):
    __slots__ = ("recordings",)
    RECORDINGS_FIELD_NUMBER: _ClassVar[int]
    recordings: _containers.RepeatedCompositeFieldContainer[RecordingInfo]
    def __init__(self, recordings: _Optional[_Iterable[_Union[RecordingInfo, _Mapping]]] = ...) -> None: ...

class DescribeRecordingRequest(_message.Message):
    __slots__ = ("recording_id",)
    RECORDING_ID_FIELD_NUMBER: _ClassVar[int]
    recording_id: str
    def __init__(self, recording_id: _Optional[str] = ...) -> None: ...

class RecordingInfo(_message.Message):
    __slots__ = ("recording_id", "session_id", "status", "rows", "columns", "manifest_json", "path", "owner", "visibility", "reason", "bytes")
    RECORDING_ID_FIELD_NUMBER: _ClassVar[int]
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    ROWS_FIELD_NUMBER: _ClassVar[int]
    COLUMNS_FIELD_NUMBER: _ClassVar[int]
    MANIFEST_JSON_FIELD_NUMBER: _ClassVar[int]
    PATH_FIELD_NUMBER: _ClassVar[int]
    OWNER_FIELD_NUMBER: _ClassVar[int]
    VISIBILITY_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    BYTES_FIELD_NUMBER: _ClassVar[int]
    recording_id: str
    session_id: str
    status: RecordingStatus
    rows: int
    columns: _containers.RepeatedScalarFieldContainer[str]
    manifest_json: str
    path: str
    owner: str
    visibility: Visibility
    reason: str
    bytes: int
    def __init__(self, recording_id: _Optional[str] = ..., session_id: _Optional[str] = ..., status: _Optional[_Union[RecordingStatus, str]] = ..., rows: _Optional[int] = ..., columns: _Optional[_Iterable[str]] = ..., manifest_json: _Optional[str] = ..., path: _Optional[str] = ..., owner: _Optional[str] = ..., visibility: _Optional[_Union[Visibility, str]] = ..., reason: _Optional[str] = ..., bytes: _Optional[int] = ...) -> None: ...

class DeleteRecordingRequest(_message.Message):
    __slots__ = ("recording_id",)
    RECORDING_ID_FIELD_NUMBER: _ClassVar[int]
    recording_id: str
    def __init__(self, recording_id: _Optional[str] = ...) -> None: ...

class DeleteRecordingResponse(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class ExportRecordingRequest(_message.Message):
    __slots__ = ("recording_id",)
    RECORDING_ID_FIELD_NUMBER: _ClassVar[int]
    recording_id: str
    def __init__(self, recording_id: _Optional[str] = ...) -> None: ...

class RecordingChunk(_message.Message):
    __slots__ = ("data", "offset", "total")
    DATA_FIELD_NUMBER: _ClassVar[int]
    OFFSET_FIELD_NUMBER: _ClassVar[int]
    TOTAL_FIELD_NUMBER: _ClassVar[int]
    data: bytes
    offset: int
    total: int
    def __init__(self, data: _Optional[bytes] = ..., offset: _Optional[int] = ..., total: _Optional[int] = ...) -> None: ...
