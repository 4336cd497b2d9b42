from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class BookingState(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    BOOKING_STATE_UNSPECIFIED: _ClassVar[BookingState]
    BOOKING_STATE_PENDING: _ClassVar[BookingState]
    BOOKING_STATE_APPROVED: _ClassVar[BookingState]
    BOOKING_STATE_CANCELLED: _ClassVar[BookingState]
    BOOKING_STATE_REJECTED: _ClassVar[BookingState]
BOOKING_STATE_UNSPECIFIED: BookingState
BOOKING_STATE_PENDING: BookingState
BOOKING_STATE_APPROVED: BookingState
BOOKING_STATE_CANCELLED: BookingState
BOOKING_STATE_REJECTED: BookingState

class Booking(_message.Message):
    __slots__ = ("booking_id", "principal", "target", "rig_ids", "start_unix_ms", "end_unix_ms", "state", "note", "created_unix_ms", "decided_by", "reason")
    BOOKING_ID_FIELD_NUMBER: _ClassVar[int]
    PRINCIPAL_FIELD_NUMBER: _ClassVar[int]
    TARGET_FIELD_NUMBER: _ClassVar[int]
    RIG_IDS_FIELD_NUMBER: _ClassVar[int]
    START_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    END_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    STATE_FIELD_NUMBER: _ClassVar[int]
    NOTE_FIELD_NUMBER: _ClassVar[int]
    CREATED_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    DECIDED_BY_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    booking_id: str
    principal: str
    target: str
    rig_ids: _containers.RepeatedScalarFieldContainer[str]
    start_unix_ms: int
    end_unix_ms: int
    state: BookingState
    note: str
    created_unix_ms: int
    decided_by: str
    reason: str
    def __init__(self, booking_id: _Optional[str] = ..., principal: _Optional[str] = ..., target: _Optional[str] = ..., rig_ids: _Optional[_Iterable[str]] = ..., start_unix_ms: _Optional[int] = ..., end_unix_ms: _Optional[int] = ..., state: _Optional[_Union[BookingState, str]] = ..., note: _Optional[str] = ..., created_unix_ms: _Optional[int] = ..., decided_by: _Optional[str] = ..., reason: _Optional[str] = ...) -> None: ...

class AddBookingRequest(_message.Message):
    __slots__ = ("target", "start_unix_ms", "end_unix_ms", "note")
    TARGET_FIELD_NUMBER: _ClassVar[int]
    START_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    END_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    NOTE_FIELD_NUMBER: _ClassVar[int]
    target: str
    start_unix_ms: int
    end_unix_ms: int
    note: str
    def __init__(self, target: _Optional[str] = ..., start_unix_ms: _Optional[int] = ..., end_unix_ms: _Optional[int] = ..., note: _Optional[str] = ...) -> None: ...

class ListBookingsRequest(_message.Message):
    __slots__ = ("from_unix_ms", "to_unix_ms", "principal", "rig_id", "include_closed")
    FROM_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    TO_UNIX_MS_FIELD_NUMBER: _ClassVar[int]
    PRINCIPAL_FIELD_NUMBER: _ClassVar[int]
    RIG_ID_FIELD_NUMBER: _ClassVar[int]
    INCLUDE_CLOSED_FIELD_NUMBER: _ClassVar[int]
    from_unix_ms: int
    to_unix_ms: int
    principal: str
    rig_id: str
    include_closed: bool
    def __init__(self, from_unix_ms: _Optional[int] = ..., to_unix_ms: _Optional[int] = ..., principal: _Optional[str] = ..., rig_id: _Optional[str] = ..., include_closed: _Optional[bool] = ...) -> None: ...

class ListBookingsResponse(_message.Message):
    __slots__ = ("bookings", "rules")
    BOOKINGS_FIELD_NUMBER: _ClassVar[int]
    RULES_FIELD_NUMBER: _ClassVar[int]
    bookings: _containers.RepeatedCompositeFieldContainer[Booking]
    rules: BookingRules
    def __init__(self, bookings: _Optional[_Iterable[_Union[Booking, _Mapping]]] = ..., rules: _Optional[_Union[BookingRules, _Mapping]] = ...) -> None: ...

class BookingRules(_message.Message):
    __slots__ = ("max_hours_per_week", "horizon_days", "approval", "warn_before_s")
    MAX_HOURS_PER_WEEK_FIELD_NUMBER: _ClassVar[int]
    HORIZON_DAYS_FIELD_NUMBER: _ClassVar[int]
    APPROVAL_FIELD_NUMBER: _ClassVar[int]
    WARN_BEFORE_S_FIELD_NUMBER: _ClassVar[int]
    max_hours_per_week: float
    horizon_days: float
    approval: str
    warn_before_s: float
    def __init__(self, max_hours_per_week: _Optional[float] = ..., horizon_days: _Optional[float] = ..., approval: _Optional[str] = ..., warn_before_s: _Optional[float] = ...) -> None: ...

class CancelBookingRequest(_message.Message):
    __slots__ = ("booking_id", "reason")
    BOOKING_ID_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    booking_id: str
    reason: str
    def __init__(self, booking_id: _Optional[str] = ..., reason: _Optional[str] = ...) -> None: ...

class DecideBookingRequest(_message.Message):
    __slots__ = ("booking_id", "approve", "reason")
    BOOKING_ID_FIELD_NUMBER: _ClassVar[int]
    APPROVE_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    booking_id: str
    approve: bool
    reason: str
    def __init__(self, booking_id: _Optional[str] = ..., approve: _Optional[bool] = ..., reason: _Optional[str] = ...) -> None: ...
