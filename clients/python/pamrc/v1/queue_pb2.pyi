from pamrc.v1 import service_pb2 as _service_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class QueueItemState(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    QUEUE_ITEM_STATE_UNSPECIFIED: _ClassVar[QueueItemState]
    QUEUE_ITEM_STATE_QUEUED: _ClassVar[QueueItemState]
    QUEUE_ITEM_STATE_RUNNING: _ClassVar[QueueItemState]
    QUEUE_ITEM_STATE_DONE: _ClassVar[QueueItemState]
    QUEUE_ITEM_STATE_FAILED: _ClassVar[QueueItemState]
    QUEUE_ITEM_STATE_CANCELLED: _ClassVar[QueueItemState]
    QUEUE_ITEM_STATE_INTERRUPTED: _ClassVar[QueueItemState]
QUEUE_ITEM_STATE_UNSPECIFIED: QueueItemState
QUEUE_ITEM_STATE_QUEUED: QueueItemState
QUEUE_ITEM_STATE_RUNNING: QueueItemState
QUEUE_ITEM_STATE_DONE: QueueItemState
QUEUE_ITEM_STATE_FAILED: QueueItemState
QUEUE_ITEM_STATE_CANCELLED: QueueItemState
QUEUE_ITEM_STATE_INTERRUPTED: QueueItemState

class Protocol(_message.Message):
    __slots__ = ("session", "phases", "label", "description")
    SESSION_FIELD_NUMBER: _ClassVar[int]
    PHASES_FIELD_NUMBER: _ClassVar[int]
    LABEL_FIELD_NUMBER: _ClassVar[int]
    DESCRIPTION_FIELD_NUMBER: _ClassVar[int]
    session: _service_pb2.CreateSessionRequest
    phases: _containers.RepeatedCompositeFieldContainer[_service_pb2.Phase]
    label: str
    description: str
    def __init__(self, session: _Optional[_Union[_service_pb2.CreateSessionRequest, _Mapping]] = ..., phases: _Optional[_Iterable[_Union[_service_pb2.Phase, _Mapping]]] = ..., label: _Optional[str] = ..., description: _Optional[str] = ...) -> None: ...

class SubmitRequest(_message.Message):
    __slots__ = ("protocol", "rig_ids", "label")
    PROTOCOL_FIELD_NUMBER: _ClassVar[int]
    RIG_IDS_FIELD_NUMBER: _ClassVar[int]
    LABEL_FIELD_NUMBER: _ClassVar[int]
    protocol: Protocol
    rig_ids: _containers.RepeatedScalarFieldContainer[str]
    label: str
    def __init__(self, protocol: _Optional[_Union[Protocol, _Mapping]] = ..., rig_ids: _Optional[_Iterable[str]] = ..., label: _Optional[str] = ...) -> None: ...

class SubmitResponse(_message.Message):
    __slots__ = ("item", "position")
    ITEM_FIELD_NUMBER: _ClassVar[int]
    POSITION_FIELD_NUMBER: _ClassVar[int]
    item: QueueItem
    position: int
    def __init__(self, item: _Optional[_Union[QueueItem, _Mapping]] = ..., position: _Optional[int] = ...) -> None: ...

class QueueItem(_message.Message):
    __slots__ = ("item_id", "owner", "rig_ids", "label", "state", "position", "submitted_unix_ms", "started_unix_ms", "finished_unix_ms", "session_id", "recording_id", "results", "error", "total_steps", "done_steps", "protocol", "cancelled_by", "requested_rig_ids")
    ITEM_ID_FIELD_NUMBER: _ClassVar[int]
    OWNER_FIELD_NUMBER: _ClassVar[int]
    RIG_IDS_FIELD_NUMBER: _ClassVar[int]
    LABEL_FIELD_NUMBER: _ClassVar[int]
    STATE_FIELD_NUMBER: _ClassVar[int]
    POSITION_FIELD_NUMBER: _ClassVar[int]
    SUBMITTED_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    STARTED_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    FINISHED_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    RECORDING_ID_FIELD_NUMBER: _ClassVar[int]
    RESULTS_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    TOTAL_STEPS_FIELD_NUMBER: _ClassVar[int]
    DONE_STEPS_FIELD_NUMBER: _ClassVar[int]
    PROTOCOL_FIELD_NUMBER: _ClassVar[int]
    CANCELLED_BY_FIELD_NUMBER: _ClassVar[int]
    REQUESTED_RIG_IDS_FIELD_NUMBER: _ClassVar[int]
    item_id: str
    owner: str
    rig_ids: _containers.RepeatedScalarFieldContainer[str]
    label: str
    state: QueueItemState
    position: int
    submitted_unix_ms: int
    started_unix_ms: int
    finished_unix_ms: int
    session_id: str
    recording_id: str
    results: _containers.RepeatedCompositeFieldContainer[_service_pb2.PhaseResult]
    error: str
    total_steps: int
    done_steps: int
    protocol: Protocol
    cancelled_by: str
    requested_rig_ids: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, item_id: _Optional[str] = ..., owner: _Optional[str] = ..., rig_ids: _Optional[_Iterable[str]] = ..., label: _Optional[str] = ..., state: _Optional[_Union[QueueItemState, str]] = ..., position: _Optional[int] = ..., submitted_unix_ms: _Optional[int] = ..., started_unix_ms: _Optional[int] = ..., finished_unix_ms: _Optional[int] = ..., session_id: _Optional[str] = ..., recording_id: _Optional[str] = ..., results: _Optional[_Iterable[_Union[_service_pb2.PhaseResult, _Mapping]]] = ..., error: _Optional[str] = ..., total_steps: _Optional[int] = ..., done_steps: _Optional[int] = ..., protocol: _Optional[_Union[Protocol, _Mapping]] = ..., cancelled_by: _Optional[str] = ..., requested_rig_ids: _Optional[_Iterable[str]] = ...) -> None: ...

class ListQueueRequest(_message.Message):
    __slots__ = ("states", "rig_id", "owner", "limit", "before_item_id")
    STATES_FIELD_NUMBER: _ClassVar[int]
    RIG_ID_FIELD_NUMBER: _ClassVar[int]
    OWNER_FIELD_NUMBER: _ClassVar[int]
    LIMIT_FIELD_NUMBER: _ClassVar[int]
    BEFORE_ITEM_ID_FIELD_NUMBER: _ClassVar[int]
    states: _containers.RepeatedScalarFieldContainer[QueueItemState]
    rig_id: str
    owner: str
    limit: int
    before_item_id: str
    def __init__(self, states: _Optional[_Iterable[_Union[QueueItemState, str]]] = ..., rig_id: _Optional[str] = ..., owner: _Optional[str] = ..., limit: _Optional[int] = ..., before_item_id: _Optional[str] = ...) -> None: ...

class ListQueueResponse(_message.Message):
    __slots__ = ("items", "rigs")
    ITEMS_FIELD_NUMBER: _ClassVar[int]
    RIGS_FIELD_NUMBER: _ClassVar[int]
    items: _containers.RepeatedCompositeFieldContainer[QueueItem]
    rigs: _containers.RepeatedCompositeFieldContainer[QueueRig]
    def __init__(self, items: _Optional[_Iterable[_Union[QueueItem, _Mapping]]] = ..., rigs: _Optional[_Iterable[_Union[QueueRig, _Mapping]]] = ...) -> None: ...

class QueueRig(_message.Message):
    __slots__ = ("rig_id", "paused", "running_item_id", "queued", "blocked_by", "paused_by")
    RIG_ID_FIELD_NUMBER: _ClassVar[int]
    PAUSED_FIELD_NUMBER: _ClassVar[int]
    RUNNING_ITEM_ID_FIELD_NUMBER: _ClassVar[int]
    QUEUED_FIELD_NUMBER: _ClassVar[int]
    BLOCKED_BY_FIELD_NUMBER: _ClassVar[int]
    PAUSED_BY_FIELD_NUMBER: _ClassVar[int]
    rig_id: str
    paused: bool
    running_item_id: str
    queued: int
    blocked_by: str
    paused_by: str
    def __init__(self, rig_id: _Optional[str] = ..., paused: _Optional[bool] = ..., running_item_id: _Optional[str] = ..., queued: _Optional[int] = ..., blocked_by: _Optional[str] = ..., paused_by: _Optional[str] = ...) -> None: ...

class GetQueueItemRequest(_message.Message):
    __slots__ = ("item_id",)
    ITEM_ID_FIELD_NUMBER: _ClassVar[int]
    item_id: str
    def __init__(self, item_id: _Optional[str] = ...) -> None: ...

class CancelQueueItemRequest(_message.Message):
    __slots__ = ("item_id", "reason")
    ITEM_ID_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    item_id: str
    reason: str
    def __init__(self, item_id: _Optional[str] = ..., reason: _Optional[str] = ...) -> None: ...

class MoveQueueItemRequest(_message.Message):
    __slots__ = ("item_id", "position")
    ITEM_ID_FIELD_NUMBER: _ClassVar[int]
    POSITION_FIELD_NUMBER: _ClassVar[int]
    item_id: str
    position: int
    def __init__(self, item_id: _Optional[str] = ..., position: _Optional[int] = ...) -> None: ...

class PauseQueueRequest(_message.Message):
    __slots__ = ("rig_id", "reason")
    RIG_ID_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    rig_id: str
    reason: str
    def __init__(self, rig_id: _Optional[str] = ..., reason: _Optional[str] = ...) -> None: ...

class ResumeQueueRequest(_message.Message):
    __slots__ = ("rig_id",)
    RIG_ID_FIELD_NUMBER: _ClassVar[int]
    rig_id: str
    def __init__(self, rig_id: _Optional[str] = ...) -> None: ...

class WatchQueueRequest(_message.Message):
    __slots__ = ("after_seq",)
    AFTER_SEQ_FIELD_NUMBER: _ClassVar[int]
    after_seq: int
    def __init__(self, after_seq: _Optional[int] = ...) -> None: ...

class QueueTransition(_message.Message):
    __slots__ = ("seq", "item_id", "to", "time_unix_ms", "reason", "item")
    SEQ_FIELD_NUMBER: _ClassVar[int]
    ITEM_ID_FIELD_NUMBER: _ClassVar[int]
    FROM_FIELD_NUMBER: _ClassVar[int]
    TO_FIELD_NUMBER: _ClassVar[int]
    TIME_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    ITEM_FIELD_NUMBER: _ClassVar[int]
    seq: int
    item_id: str
    to: QueueItemState
    time_unix_ms: int
    reason: str
    item: QueueItem
    def __init__(self, seq: _Optional[int] = ..., item_id: _Optional[str] = ..., to: _Optional[_Union[QueueItemState, str]] = ..., time_unix_ms: _Optional[int] = ..., reason: _Optional[str] = ..., item: _Optional[_Union[QueueItem, _Mapping]] = ..., **kwargs) -> None: ...

class QueueSnapshot(_message.Message):
    __slots__ = ("items", "rigs", "seq")
    ITEMS_FIELD_NUMBER: _ClassVar[int]
    RIGS_FIELD_NUMBER: _ClassVar[int]
    SEQ_FIELD_NUMBER: _ClassVar[int]
    items: _containers.RepeatedCompositeFieldContainer[QueueItem]
    rigs: _containers.RepeatedCompositeFieldContainer[QueueRig]
    seq: int
    def __init__(self, items: _Optional[_Iterable[_Union[QueueItem, _Mapping]]] = ..., rigs: _Optional[_Iterable[_Union[QueueRig, _Mapping]]] = ..., seq: _Optional[int] = ...) -> None: ...

class QueueProgress(_message.Message):
    __slots__ = ("item_id", "progress", "done_steps", "total_steps")
    ITEM_ID_FIELD_NUMBER: _ClassVar[int]
    PROGRESS_FIELD_NUMBER: _ClassVar[int]
    DONE_STEPS_FIELD_NUMBER: _ClassVar[int]
    TOTAL_STEPS_FIELD_NUMBER: _ClassVar[int]
    item_id: str
    progress: _service_pb2.Progress
    done_steps: int
    total_steps: int
    def __init__(self, item_id: _Optional[str] = ..., progress: _Optional[_Union[_service_pb2.Progress, _Mapping]] = ..., done_steps: _Optional[int] = ..., total_steps: _Optional[int] = ...) -> None: ...

class QueueEvent(_message.Message):
    __slots__ = ("snapshot", "transition", "progress", "rig", "reordered")
    SNAPSHOT_FIELD_NUMBER: _ClassVar[int]
    TRANSITION_FIELD_NUMBER: _ClassVar[int]
    PROGRESS_FIELD_NUMBER: _ClassVar[int]
    RIG_FIELD_NUMBER: _ClassVar[int]
    REORDERED_FIELD_NUMBER: _ClassVar[int]
    snapshot: QueueSnapshot
    transition: QueueTransition
    progress: QueueProgress
    rig: QueueRig
    reordered: QueueSnapshot
    def __init__(self, snapshot: _Optional[_Union[QueueSnapshot, _Mapping]] = ..., transition: _Optional[_Union[QueueTransition, _Mapping]] = ..., progress: _Optional[_Union[QueueProgress, _Mapping]] = ..., rig: _Optional[_Union[QueueRig, _Mapping]] = ..., reordered: _Optional[_Union[QueueSnapshot, _Mapping]] = ...) -> None: ...
