"""Bookings of ``pamrc serve`` (``pamrc.v1.Bookings``): a principal reserves a rig, or every
rig of a pool, for a window ``[start, end)``. ``client.bookings`` is a :class:`Bookings`::

    from datetime import datetime, timedelta, timezone

    start = datetime(2026, 12, 25, 14, 0, tzinfo=timezone.utc)
    b = client.bookings.add("pool:std", start, start + timedelta(hours=2), note="class")
    print(b.booking_id, b.rig_ids, b.state)        # b1 ('sim-0', 'sim-1') approved
    for b in client.bookings.list(rig_id="sim-0"):
        print(b.start, b.end, b.principal)
    client.bookings.cancel(b.booking_id, reason="moved")

Times are :class:`datetime.datetime` values (aware ones in any zone; a naive one is UTC) or
Unix times in milliseconds (``int``); the answers carry aware UTC datetimes.

The server's rules (``pamrc serve --booking-max-hours-per-week``, ``--booking-horizon-days``,
``--booking-approval``, ``--booking-warn-s``) come with every listing
(:attr:`BookingList.rules`). Under ``--booking-approval admin`` a booking of a non-admin is
``"pending"`` until an admin approves it (:meth:`Bookings.approve`); an admin's own booking
(with an admin key) is approved at once. On a server without keys the callers book as their
client ids, bound by the rules like operators. During an approved booking only its principal (and admins) may use its
rigs: another principal's session, grant or step there is
:class:`pamrc.errors.FailedPrecondition` naming the booking, and a session of another
principal still on one of them is warned (``notice`` of :class:`pamrc.StepEvent`,
:class:`pamrc.SessionInfo`, and a :class:`pamrc.Notice` event of a protocol run) and ended
at the booking's start (its streams end with :class:`pamrc.errors.Aborted` naming it).

Refusals: an overlap with another booking of one of its rigs is ``FailedPrecondition``; a
window in the past, beyond the horizon or ending before it begins is ``InvalidArgument``;
more hours in a week than the rules allow is ``ResourceExhausted``; an unknown rig or
booking is ``NotFound``. Each message says what to fix.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from datetime import datetime, timedelta, timezone
from typing import Any, Iterator, Optional, Tuple, Union

from pamrc.errors import InvalidArgument
from pamrc.transport import Transport
from pamrc.v1 import bookings_pb2 as bpb

__all__ = [
    "Booking",
    "BookingList",
    "BookingRules",
    "Bookings",
    "TimeLike",
    "BOOKING_STATES",
    "unix_ms",
    "utc_of_ms",
]

#: What a booking's window takes: a datetime (naive = UTC) or Unix milliseconds.
TimeLike = Union[datetime, int]

#: The states of a booking, by ``pamrc.v1.BookingState`` number, as :attr:`Booking.state`
#: spells them (as the server's messages and the dashboard do).
BOOKING_STATES = {
    bpb.BOOKING_STATE_UNSPECIFIED: "unspecified",
    bpb.BOOKING_STATE_PENDING: "pending",
    bpb.BOOKING_STATE_APPROVED: "approved",
    bpb.BOOKING_STATE_CANCELLED: "cancelled",
    bpb.BOOKING_STATE_REJECTED: "rejected",
}

_EPOCH = datetime(1970, 1, 1, tzinfo=timezone.utc)
_MS = timedelta(milliseconds=1)


def unix_ms(name: str, value: TimeLike) -> int:
    """Unix milliseconds of ``value``: a :class:`datetime.datetime` (a naive one is UTC;
    sub-millisecond parts are dropped) or a whole number of milliseconds.
    :class:`pamrc.errors.InvalidArgument` naming ``name`` for anything else."""
    if isinstance(value, datetime):
        aware = (
            value if value.tzinfo is not None and value.utcoffset() is not None else value.replace(tzinfo=timezone.utc)
        )
        return (aware - _EPOCH) // _MS
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        return int(value)
    raise InvalidArgument(
        f"{name} must be a datetime (naive = UTC) or Unix milliseconds (int), got {value!r} ({type(value).__name__})"
    )


def utc_of_ms(ms: int) -> datetime:
    """The aware UTC datetime of Unix milliseconds ``ms``."""
    return _EPOCH + timedelta(milliseconds=int(ms))


def _id(booking: Union[str, Booking]) -> str:
    return booking.booking_id if isinstance(booking, Booking) else str(booking)


@dataclass(frozen=True)
class Booking:
    """A booking (``pamrc.v1.Booking``): who reserved what, for which window, in which
    state."""

    #: ``b<N>``, unique for the server's data directory.
    booking_id: str
    #: Who booked.
    principal: str
    #: What was booked: a rig id, or ``pool:NAME`` (every rig of the pool).
    target: str
    #: The rigs it covers.
    rig_ids: Tuple[str, ...]
    #: Its window ``[start, end)``, aware UTC datetimes.
    start: datetime
    end: datetime
    #: ``"pending"``, ``"approved"``, ``"cancelled"`` or ``"rejected"``.
    state: str
    #: Free text of the booker (e.g. the class).
    note: str
    #: When it was made (``None`` if the server did not say).
    created: Optional[datetime]
    #: Who approved, rejected or cancelled it (``"auto"`` when the rule approved it).
    decided_by: str
    #: Why it was rejected or cancelled.
    reason: str

    @property
    def start_unix_ms(self) -> int:
        """The start, Unix milliseconds."""
        return (self.start - _EPOCH) // _MS

    @property
    def end_unix_ms(self) -> int:
        """The end, Unix milliseconds."""
        return (self.end - _EPOCH) // _MS

    @property
    def duration(self) -> timedelta:
        """``end - start``."""
        return self.end - self.start

    @property
    def live(self) -> bool:
        """Whether it still holds its window (pending or approved)."""
        return self.state in ("pending", "approved")

    @classmethod
    def from_proto(cls, m: bpb.Booking) -> Booking:
        """From ``pamrc.v1.Booking``."""
        return cls(
            booking_id=m.booking_id,
            principal=m.principal,
            target=m.target,
            rig_ids=tuple(m.rig_ids),
            start=utc_of_ms(m.start_unix_ms),
            end=utc_of_ms(m.end_unix_ms),
            state=BOOKING_STATES.get(m.state, "unspecified"),
            note=m.note,
            created=utc_of_ms(m.created_unix_ms) if m.created_unix_ms > 0 else None,
            decided_by=m.decided_by,
            reason=m.reason,
        )


@dataclass(frozen=True)
class BookingRules:
    """The server's booking rules (``pamrc.v1.BookingRules``)."""

    #: Hours one principal may book per calendar week (Monday 00:00 UTC on); admins are
    #: not bound.
    max_hours_per_week: float
    #: How far ahead a booking may begin, days.
    horizon_days: float
    #: ``"auto"`` (approved at once) or ``"admin"`` (pending until an admin decides).
    approval: str
    #: How long before a booking's start other principals' sessions on its rigs are
    #: warned, s.
    warn_before_s: float

    @classmethod
    def from_proto(cls, m: bpb.BookingRules) -> BookingRules:
        """From ``pamrc.v1.BookingRules``."""
        return cls(
            max_hours_per_week=m.max_hours_per_week,
            horizon_days=m.horizon_days,
            approval=m.approval,
            warn_before_s=m.warn_before_s,
        )


@dataclass(frozen=True)
class BookingList:
    """What :meth:`Bookings.list` answers (``pamrc.v1.ListBookingsResponse``): the bookings
    in start order, and the server's rules. Iterating it, ``len()`` and indexing go over the
    bookings."""

    bookings: Tuple[Booking, ...]
    rules: BookingRules

    def __iter__(self) -> Iterator[Booking]:
        return iter(self.bookings)

    def __len__(self) -> int:
        return len(self.bookings)

    def __getitem__(self, i: int) -> Booking:
        return self.bookings[i]

    def get(self, booking_id: str) -> Booking:
        """The booking ``booking_id`` of this listing; ``KeyError`` if it is not in it."""
        for b in self.bookings:
            if b.booking_id == booking_id:
                return b
        raise KeyError(f"no booking {booking_id!r} in this listing; it has {[b.booking_id for b in self.bookings]}")

    @classmethod
    def from_proto(cls, m: bpb.ListBookingsResponse) -> BookingList:
        """From ``pamrc.v1.ListBookingsResponse``."""
        return cls(tuple(Booking.from_proto(b) for b in m.bookings), BookingRules.from_proto(m.rules))


class Bookings:
    """The bookings of one server (``client.bookings``)."""

    def __init__(self, transport: Transport) -> None:
        #: The connection.
        self.transport = transport

    def _call(self, name: str, request: Any, timeout_s: Optional[float]) -> Any:
        return self.transport.unary("Bookings", name, request, timeout_s=timeout_s)

    def add(
        self,
        target: str,
        start: TimeLike,
        end: TimeLike,
        note: str = "",
        *,
        timeout_s: Optional[float] = None,
    ) -> Booking:
        """Books ``target`` (a rig id, or ``pool:NAME`` for every rig of the pool) for
        ``[start, end)`` (``Bookings.AddBooking``; operator). ``start`` and ``end`` are
        datetimes (naive = UTC) or Unix milliseconds. Approved at once, or pending under
        ``--booking-approval admin`` (for non-admins). Refused, saying what to fix, when
        it overlaps another booking of one of its rigs (``FailedPrecondition``), lies in
        the past or beyond the horizon, or ends before it begins (``InvalidArgument``), or
        goes over the principal's weekly hours (``ResourceExhausted``)."""
        req = bpb.AddBookingRequest(
            target=target, start_unix_ms=unix_ms("start", start), end_unix_ms=unix_ms("end", end), note=note
        )
        return Booking.from_proto(self._call("AddBooking", req, timeout_s))

    def list(
        self,
        frm: Optional[TimeLike] = None,
        to: Optional[TimeLike] = None,
        principal: str = "",
        rig_id: str = "",
        include_closed: bool = False,
        *,
        timeout_s: Optional[float] = None,
    ) -> BookingList:
        """The bookings that end after ``frm`` and begin before ``to`` (default: from 7
        days ago to the horizon), in start order, with the server's rules
        (``Bookings.ListBookings``; observer). ``principal`` and ``rig_id`` filter (empty:
        any); ``include_closed`` adds cancelled and rejected ones."""
        req = bpb.ListBookingsRequest(
            from_unix_ms=unix_ms("frm", frm) if frm is not None else 0,
            to_unix_ms=unix_ms("to", to) if to is not None else 0,
            principal=principal,
            rig_id=rig_id,
            include_closed=bool(include_closed),
        )
        return BookingList.from_proto(self._call("ListBookings", req, timeout_s))

    def cancel(
        self, booking_id: Union[str, Booking], reason: str = "", *, timeout_s: Optional[float] = None
    ) -> Booking:
        """Cancels a pending or approved booking that is not over yet
        (``Bookings.CancelBooking``): one's own, or (an admin, saying why in ``reason``)
        anyone's. ``booking_id`` is ``b<N>`` or the :class:`Booking`."""
        req = bpb.CancelBookingRequest(booking_id=_id(booking_id), reason=reason)
        return Booking.from_proto(self._call("CancelBooking", req, timeout_s))

    def approve(self, booking_id: Union[str, Booking], *, timeout_s: Optional[float] = None) -> Booking:
        """Approves a pending booking (``Bookings.DecideBooking``; admin)."""
        req = bpb.DecideBookingRequest(booking_id=_id(booking_id), approve=True)
        return Booking.from_proto(self._call("DecideBooking", req, timeout_s))

    def reject(self, booking_id: Union[str, Booking], reason: str, *, timeout_s: Optional[float] = None) -> Booking:
        """Rejects a pending booking, saying why: the booker reads ``reason``
        (``Bookings.DecideBooking``; admin)."""
        req = bpb.DecideBookingRequest(booking_id=_id(booking_id), approve=False, reason=reason)
        return Booking.from_proto(self._call("DecideBooking", req, timeout_s))
