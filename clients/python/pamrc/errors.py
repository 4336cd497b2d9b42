"""Exceptions of the pamrc client: one class per gRPC status code the server uses.

Every failed call raises a subclass of :class:`PamrcError`; its message (``str(e)``) is the
server's own, which says what to fix (e.g. ``unknown rig 'sim-9'; known rigs: sim-0, sim-1``).
The gRPC status code is on :attr:`PamrcError.code`, the RPC that failed on
:attr:`PamrcError.method`.

==========================  =============================================================
exception                   when the server uses it
==========================  =============================================================
:class:`InvalidArgument`    non-finite numbers, wrong sizes, out-of-range values, empty
                            protocols (also raised by the client before the call for
                            arguments out of range; a ``ValueError`` too)
:class:`NotFound`           unknown rig, session, recording, booking
:class:`FailedPrecondition` no readout yet, rig used by a session, nothing running, rig
                            booked by another principal now (the message names the
                            booking), a booking overlapping another
:class:`ResourceExhausted`  a server limit, e.g. a principal's booking hours of a week
:class:`Aborted`            a stream ended by the server: an admin stopped the session,
                            or another principal's booking of its rig began (the message
                            names the booking)
:class:`Unavailable`        rig lost, server unreachable, no rig of a pool free
:class:`DeadlineExceeded`   a call or a stream ran past its timeout
:class:`PermissionDenied`   a rig, session or result of another principal, or a call
                            above the key's role (then :attr:`PermissionDenied.needed_role`
                            and :attr:`PermissionDenied.held_role` name both)
:class:`Unauthenticated`    no API key, or an unknown, expired or revoked one (the message
                            says how to get a key)
==========================  =============================================================
"""

from __future__ import annotations

from typing import Dict, Optional, Type

import grpc

__all__ = [
    "PamrcError",
    "Cancelled",
    "UnknownError",
    "InvalidArgument",
    "DeadlineExceeded",
    "NotFound",
    "AlreadyExists",
    "PermissionDenied",
    "ResourceExhausted",
    "FailedPrecondition",
    "Aborted",
    "OutOfRange",
    "Unimplemented",
    "Internal",
    "Unavailable",
    "DataLoss",
    "Unauthenticated",
    "ProtocolError",
    "error_from_rpc",
    "error_class",
]


class PamrcError(Exception):
    """Base of every error the client raises for a failed call (and of
    :class:`InvalidArgument` for an argument refused before the call).

    Attributes:
        code: the gRPC status code (``None`` for errors found by the client itself, e.g. a
            malformed stream).
        message: the server's message (also ``str(error)``).
        method: the full RPC name, e.g. ``/pamrc.v1.Rigs/AcquireRig`` (empty if unknown,
            or if no call was made).
    """

    code: Optional[grpc.StatusCode] = None

    def __init__(self, message: str, *, method: str = "", code: Optional[grpc.StatusCode] = None) -> None:
        super().__init__(message)
        self.message = message
        self.method = method
        if code is not None:
            self.code = code

    def __repr__(self) -> str:
        code = self.code.name if self.code is not None else "-"
        return f"{type(self).__name__}(code={code}, method={self.method!r}, message={self.message!r})"


class Cancelled(PamrcError):
    """The call was cancelled (usually by the client closing a stream)."""

    code = grpc.StatusCode.CANCELLED


class UnknownError(PamrcError):
    """The server failed without saying how (gRPC ``UNKNOWN``)."""

    code = grpc.StatusCode.UNKNOWN


class InvalidArgument(PamrcError, ValueError):
    """A request field is malformed: non-finite, wrong size, out of range, missing.

    Also a ``ValueError``. The client raises it itself, before any call (then
    :attr:`method` is empty), for an argument the request cannot carry at all, e.g. a
    negative step count or a grant ttl out of range; the message names the argument, its
    value and the range."""

    code = grpc.StatusCode.INVALID_ARGUMENT


class DeadlineExceeded(PamrcError, TimeoutError):
    """The call (or the wait for a stream's next message) ran past its timeout."""

    code = grpc.StatusCode.DEADLINE_EXCEEDED


class NotFound(PamrcError, LookupError):
    """Unknown rig, session or recording."""

    code = grpc.StatusCode.NOT_FOUND


class AlreadyExists(PamrcError):
    """The thing to create exists already."""

    code = grpc.StatusCode.ALREADY_EXISTS


class PermissionDenied(PamrcError):
    """The caller may not do this: command a session another principal owns, read a result
    it did not share, or call a method above its key's role. For a role, the message names
    the role needed and the one held, and so do :attr:`needed_role` and :attr:`held_role`
    (empty for the other refusals)."""

    code = grpc.StatusCode.PERMISSION_DENIED

    def __init__(
        self,
        message: str,
        *,
        method: str = "",
        code: Optional[grpc.StatusCode] = None,
        needed_role: str = "",
        held_role: str = "",
    ) -> None:
        super().__init__(message, method=method, code=code)
        #: The role the method needs (``observer``, ``operator``, ``admin``), if that was why.
        self.needed_role = needed_role
        #: The role the caller's key holds, if that was why.
        self.held_role = held_role


class ResourceExhausted(PamrcError):
    """A server limit was hit (connections, sessions, message size)."""

    code = grpc.StatusCode.RESOURCE_EXHAUSTED


class FailedPrecondition(PamrcError):
    """The request is well formed but the state does not allow it: no readout yet, rig
    held by someone else, session busy."""

    code = grpc.StatusCode.FAILED_PRECONDITION


class Aborted(PamrcError):
    """The operation was aborted (e.g. a concurrent change)."""

    code = grpc.StatusCode.ABORTED


class OutOfRange(PamrcError):
    """A value is past the end of a valid range."""

    code = grpc.StatusCode.OUT_OF_RANGE


class Unimplemented(PamrcError):
    """The server does not implement this RPC (an older or newer server)."""

    code = grpc.StatusCode.UNIMPLEMENTED


class Internal(PamrcError):
    """The server hit an internal error (a bug: please report the message)."""

    code = grpc.StatusCode.INTERNAL


class Unavailable(PamrcError, ConnectionError):
    """The server cannot be reached, or a rig was lost."""

    code = grpc.StatusCode.UNAVAILABLE


class DataLoss(PamrcError):
    """Unrecoverable data loss or corruption (e.g. a damaged recording)."""

    code = grpc.StatusCode.DATA_LOSS


class Unauthenticated(PamrcError):
    """The call carried no valid API key (none, unknown, expired or revoked); the message
    says how to get one (``pamrc keys add``) and how to pass it (``api_key=`` or
    ``PAMRC_API_KEY``)."""

    code = grpc.StatusCode.UNAUTHENTICATED


class ProtocolError(PamrcError):
    """The server's answer broke the protocol (e.g. a recording export with a gap); the
    client found it, not the server."""


_BY_CODE: Dict[grpc.StatusCode, Type[PamrcError]] = {
    cls.code: cls
    for cls in (
        Cancelled,
        UnknownError,
        InvalidArgument,
        DeadlineExceeded,
        NotFound,
        AlreadyExists,
        PermissionDenied,
        ResourceExhausted,
        FailedPrecondition,
        Aborted,
        OutOfRange,
        Unimplemented,
        Internal,
        Unavailable,
        DataLoss,
        Unauthenticated,
    )
    if cls.code is not None
}


def error_class(code: grpc.StatusCode) -> Type[PamrcError]:
    """The exception class raised for status ``code`` (:class:`PamrcError` for codes
    without their own class, e.g. ``OK``)."""
    return _BY_CODE.get(code, PamrcError)


#: What a tonic server answers (as CANCELLED) when a request's deadline passes there.
TONIC_TIMEOUT_DETAILS = "Timeout expired"


def error_from_rpc(err: grpc.RpcError, method: str = "") -> PamrcError:
    """Converts a ``grpc.RpcError`` (as raised by a stub or a stream) into the matching
    :class:`PamrcError`, keeping the server's message."""
    code_fn = getattr(err, "code", None)
    details_fn = getattr(err, "details", None)
    code = code_fn() if callable(code_fn) else grpc.StatusCode.UNKNOWN
    details = details_fn() if callable(details_fn) else None
    message = details if details else str(err)
    if code == grpc.StatusCode.CANCELLED and details == TONIC_TIMEOUT_DETAILS:
        # The deadline passed and the server (tonic) noticed first: it reports that as
        # CANCELLED, where the client's own clock says DEADLINE_EXCEEDED. Same event.
        code = grpc.StatusCode.DEADLINE_EXCEEDED
    cls = error_class(code)
    if cls is PermissionDenied:
        roles = _trailing(err)
        return PermissionDenied(
            message,
            method=method,
            code=code,
            needed_role=roles.get(ROLE_NEEDED_METADATA, ""),
            held_role=roles.get(ROLE_HELD_METADATA, ""),
        )
    out = cls(message, method=method, code=code)
    return out


#: Trailing metadata of a PERMISSION_DENIED for a role: the role needed, and the one held.
ROLE_NEEDED_METADATA = "pamrc-role-needed"
ROLE_HELD_METADATA = "pamrc-role-held"


def _trailing(err: grpc.RpcError) -> Dict[str, str]:
    fn = getattr(err, "trailing_metadata", None)
    try:
        md = fn() if callable(fn) else None
    except Exception:  # noqa: BLE001 - a call object without metadata
        md = None
    out: Dict[str, str] = {}
    for item in md or ():
        key, value = item[0], item[1]
        if isinstance(value, bytes):
            value = value.decode("utf-8", "replace")
        out[str(key)] = str(value)
    return out
