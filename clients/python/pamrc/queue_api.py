"""The experiment queue of ``pamrc serve`` (``pamrc.v1.Queue``): a shared rig runs one
protocol at a time, in order, across restarts. ``client.queue`` is a :class:`Queue`::

    item = client.queue.submit("examples/protocols/protocol-a.json", rigs=["sim-0"])
    item.wait()                      # until done, failed, cancelled or interrupted
    print(item.results())            # phase results (train NMSE, ...), kept by the server
    df = item.recording().to_pandas()

A protocol is the JSON document of ``pamrc.v1.Protocol`` (session settings and phases; the
proto3 JSON mapping, the same files ``pamrc queue submit`` takes; schema and examples in
``examples/protocols/``), given as a path, JSON text, a ``dict`` or the message itself. A
malformed one raises :class:`ProtocolFileError` naming the field.
"""

from __future__ import annotations

import json
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, List, Mapping, Optional, Tuple, Union

from google.protobuf import json_format, message_factory

from pamrc._stream import Stream
from pamrc.errors import DeadlineExceeded, InvalidArgument
from pamrc.models import PhaseResult, _enum, _NamedIntEnum
from pamrc.recording import Recording
from pamrc.transport import Transport
from pamrc.v1 import queue_pb2 as qpb

__all__ = [
    "ProtocolFileError",
    "ProtocolLike",
    "Queue",
    "QueueEvent",
    "QueueItem",
    "QueueItemState",
    "QueueRig",
    "load_protocol",
]

#: What :meth:`Queue.submit` takes as a protocol.
ProtocolLike = Union[str, "os.PathLike[str]", Mapping[str, Any], qpb.Protocol]

#: Longest protocol file read, bytes (as the Rust client).
MAX_PROTOCOL_FILE_BYTES = 64 << 20


class QueueItemState(_NamedIntEnum):
    """State of a queue item (``pamrc.v1.QueueItemState``)."""

    UNSPECIFIED = 0
    QUEUED = 1
    RUNNING = 2
    DONE = 3
    FAILED = 4
    CANCELLED = 5
    INTERRUPTED = 6

    @property
    def finished(self) -> bool:
        """Whether it will not change again."""
        return self in (
            QueueItemState.DONE,
            QueueItemState.FAILED,
            QueueItemState.CANCELLED,
            QueueItemState.INTERRUPTED,
        )


class ProtocolFileError(InvalidArgument):
    """A protocol document that does not fit ``pamrc.v1.Protocol``; the message is one line
    naming the field."""


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _reason(e: Exception) -> str:
    return _one_line(re.sub(r"Failed to parse \w+ field: ", "", str(e)))


def _locate(doc: Any, cls: Any, path: List[str]) -> Tuple[List[str], str]:
    """The path of the field of ``doc`` that fails to parse into ``cls``, and why: each
    part is parsed alone, and the failing one descended into."""
    if not isinstance(doc, Mapping):
        return path, "not a JSON object"
    by_json = {f.json_name: f for f in cls.DESCRIPTOR.fields}
    for key, value in doc.items():
        try:
            json_format.ParseDict({key: value}, cls())
            continue
        except json_format.ParseError as e:
            why = _reason(e)
        field = cls.DESCRIPTOR.fields_by_name.get(key) or by_json.get(key)
        if field is None or field.message_type is None:
            return path + [key], why
        sub = message_factory.GetMessageClass(field.message_type)
        repeated = bool(getattr(field, "is_repeated", False))
        if repeated and isinstance(value, list):
            for i, v in enumerate(value):
                try:
                    json_format.ParseDict(v, sub())
                except json_format.ParseError as e:
                    if isinstance(v, Mapping):
                        return _locate(v, sub, path + [f"{key}[{i}]"])
                    return path + [f"{key}[{i}]"], _reason(e)
        if isinstance(value, Mapping):
            return _locate(value, sub, path + [key])
        return path + [key], why
    return path, "does not fit pamrc.v1.Protocol"


def _dotted(path: List[str]) -> str:
    return ".".join(path).replace(".[", "[") if path else "(top level)"


def load_protocol(protocol: ProtocolLike) -> qpb.Protocol:
    """The ``pamrc.v1.Protocol`` of a path, JSON text, ``dict`` or message."""
    if isinstance(protocol, qpb.Protocol):
        return protocol
    source = "(protocol)"
    doc: Any
    if isinstance(protocol, Mapping):
        doc = dict(protocol)
    else:
        text = os.fspath(protocol)
        path = Path(text)
        if not text.lstrip().startswith("{"):
            source = str(path)
            try:
                size = path.stat().st_size
                if size > MAX_PROTOCOL_FILE_BYTES:
                    raise ProtocolFileError(f"{source}: {size} bytes is more than a protocol file may have")
                text = path.read_text()
            except OSError as e:
                raise ProtocolFileError(f"{source}: {e.strerror or e}") from None
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as e:
            raise ProtocolFileError(
                f"{source}: field `(top level)`: not JSON: {e.msg} at line {e.lineno} column {e.colno}"
            ) from None
    out = qpb.Protocol()
    try:
        json_format.ParseDict(doc, out)
    except json_format.ParseError:
        where, why = _locate(doc, qpb.Protocol, [])
        raise ProtocolFileError(f"{source}: field `{_dotted(where)}`: {why}") from None
    if not out.phases:
        raise ProtocolFileError(f"{source}: field `phases`: no phases: a protocol needs at least one")
    for i, ph in enumerate(out.phases):
        if ph.kind == 0:
            raise ProtocolFileError(f"{source}: field `phases[{i}].kind`: missing")
        if ph.kind != 3 and ph.steps == 0:  # not TRAIN
            raise ProtocolFileError(f"{source}: field `phases[{i}].steps`: missing or 0")
    return out


def _ms(v: int) -> Optional[float]:
    return v / 1000.0 if v > 0 else None


@dataclass(frozen=True)
class QueueRig:
    """A rig as the queue sees it (``pamrc.v1.QueueRig``)."""

    rig_id: str
    paused: bool
    running_item_id: str
    queued: int
    #: What keeps it from starting its next item ("" = nothing).
    blocked_by: str
    paused_by: str

    @classmethod
    def from_proto(cls, m: qpb.QueueRig) -> QueueRig:
        """From ``pamrc.v1.QueueRig``."""
        return cls(m.rig_id, m.paused, m.running_item_id, m.queued, m.blocked_by, m.paused_by)


@dataclass(frozen=True)
class QueueEvent:
    """One event of :meth:`Queue.watch`: ``kind`` is ``"snapshot"`` (``items``, ``rigs``,
    ``seq``), ``"transition"`` (``seq``, ``item_id``, ``from_state``, ``to_state``,
    ``reason``, ``item``), ``"progress"`` (``item_id``, ``done_steps``, ``total_steps``),
    ``"rig"`` (``rigs``) or ``"reordered"`` (``items``)."""

    kind: str
    seq: int = 0
    item_id: str = ""
    from_state: QueueItemState = QueueItemState.UNSPECIFIED
    to_state: QueueItemState = QueueItemState.UNSPECIFIED
    reason: str = ""
    item: Optional[QueueItem] = None
    items: Tuple[QueueItem, ...] = ()
    rigs: Tuple[QueueRig, ...] = ()
    done_steps: int = 0
    total_steps: int = 0


class QueueItem:
    """A queue item (``pamrc.v1.QueueItem``) as last seen; :meth:`refresh` reads it again."""

    def __init__(self, queue: Queue, m: qpb.QueueItem) -> None:
        self._queue = queue
        self._set(m)

    def _set(self, m: qpb.QueueItem) -> None:
        #: ``q12``.
        self.item_id: str = m.item_id
        self.owner: str = m.owner
        #: The rigs it runs or ran on once started (while queued, the same as
        #: :attr:`requested_rig_ids`).
        self.rig_ids: Tuple[str, ...] = tuple(m.rig_ids)
        #: The rigs as submitted, with ``pool:NAME`` entries (one per rig wanted from the
        #: pool); empty from a server that predates pools.
        self.requested_rig_ids: Tuple[str, ...] = tuple(m.requested_rig_ids)
        self.label: str = m.label
        self.state: QueueItemState = _enum(QueueItemState, m.state)
        #: Queued: 1 + the queued items ahead of it on its rigs.
        self.position: int = m.position
        #: Unix times, s (None: not yet).
        self.submitted_s: Optional[float] = _ms(m.submitted_unix_ms)
        self.started_s: Optional[float] = _ms(m.started_unix_ms)
        self.finished_s: Optional[float] = _ms(m.finished_unix_ms)
        self.session_id: str = m.session_id
        self.recording_id: str = m.recording_id
        self.error: str = m.error
        self.total_steps: int = m.total_steps
        self.done_steps: int = m.done_steps
        self.cancelled_by: str = m.cancelled_by
        self._results: List[PhaseResult] = [PhaseResult.from_proto(r) for r in m.results]
        #: The raw message.
        self.proto: qpb.QueueItem = m

    def __repr__(self) -> str:
        return f"QueueItem({self.item_id}, {self.state.name}, owner={self.owner!r}, rigs={list(self.rig_ids)})"

    def refresh(self, *, timeout_s: Optional[float] = None) -> QueueItem:
        """Reads the item again (``Queue.Get``)."""
        self._set(self._queue._get(self.item_id, timeout_s))
        return self

    def wait(self, timeout_s: Optional[float] = None, *, poll_s: float = 0.2) -> QueueItem:
        """Waits until the item is done, failed, cancelled or interrupted (``Queue.Get``
        polled every ``poll_s``); raises :class:`pamrc.errors.DeadlineExceeded` after
        ``timeout_s`` (default the client's ``wait_timeout_s``)."""
        limit = self._queue.transport.timeout(timeout_s, wait=True)
        deadline = time.monotonic() + limit
        while True:
            self.refresh()
            if self.state.finished:
                return self
            if time.monotonic() >= deadline:
                raise DeadlineExceeded(f"{self.item_id} did not finish within {limit} s (it is {self.state.name})")
            time.sleep(poll_s)

    def results(self) -> List[PhaseResult]:
        """Its phase results (train reports, NMSE), as the server keeps them after the
        item's session ended (``Queue.Get``)."""
        self.refresh()
        return list(self._results)

    def recording(self) -> Recording:
        """Its recording (``Queue.Get``; read it with ``to_pandas()``, ``save()``, ...)."""
        self.refresh()
        if not self.recording_id:
            raise InvalidArgument(f"{self.item_id} has no recording yet: it has not started")
        return Recording(self._queue.transport, self.recording_id)

    def cancel(self, reason: str = "") -> QueueItem:
        """Cancels it (``Queue.Cancel``)."""
        return self._queue.cancel(self.item_id, reason=reason)


class Queue:
    """The experiment queue of one server (``client.queue``)."""

    def __init__(self, transport: Transport) -> None:
        #: The connection.
        self.transport = transport

    def _call(self, name: str, request: Any, timeout_s: Optional[float]) -> Any:
        return self.transport.unary("Queue", name, request, timeout_s=timeout_s)

    def _get(self, item_id: str, timeout_s: Optional[float]) -> qpb.QueueItem:
        item: qpb.QueueItem = self._call("Get", qpb.GetQueueItemRequest(item_id=item_id), timeout_s)
        return item

    def submit(
        self,
        protocol: ProtocolLike,
        rigs: Iterable[str] = (),
        *,
        label: str = "",
        timeout_s: Optional[float] = None,
    ) -> QueueItem:
        """Queues ``protocol`` (a path, JSON text, dict or ``pamrc.v1.Protocol``) on
        ``rigs`` (default: the protocol's own) (``Queue.Submit``); returns the item, whose
        ``position`` says how many are ahead of it. An entry ``pool:NAME`` of ``rigs`` asks
        for one rig of pool NAME: the item runs on the first members to be free, FIFO per
        pool (:attr:`QueueItem.requested_rig_ids` keeps the entries,
        :attr:`QueueItem.rig_ids` names the rigs once it started)."""
        if isinstance(rigs, str):
            rigs = [rigs]
        req = qpb.SubmitRequest(protocol=load_protocol(protocol), rig_ids=list(rigs), label=label)
        resp = self._call("Submit", req, timeout_s)
        return QueueItem(self, resp.item)

    def list(
        self,
        *,
        states: Iterable[Union[str, QueueItemState]] = (),
        rig_id: str = "",
        owner: str = "",
        limit: int = 0,
        before_item_id: str = "",
        timeout_s: Optional[float] = None,
    ) -> List[QueueItem]:
        """Queued and running items in queue order, then the newest finished ones (at most
        ``limit``, default 100) (``Queue.List``)."""
        # The enum's values (the stubs type the field by its names, the message takes both).
        codes: List[Any] = [int(QueueItemState[s.upper()] if isinstance(s, str) else s) for s in states]
        req = qpb.ListQueueRequest(states=codes, rig_id=rig_id, owner=owner, limit=limit, before_item_id=before_item_id)
        resp = self._call("List", req, timeout_s)
        return [QueueItem(self, m) for m in resp.items]

    def rigs(self, *, timeout_s: Optional[float] = None) -> List[QueueRig]:
        """Every rig with its queue: paused, running item, queued count, what blocks it
        (``Queue.List``)."""
        resp = self._call("List", qpb.ListQueueRequest(limit=1), timeout_s)
        return [QueueRig.from_proto(r) for r in resp.rigs]

    def get(self, item_id: str, *, timeout_s: Optional[float] = None) -> QueueItem:
        """Item ``item_id`` (``Queue.Get``)."""
        return QueueItem(self, self._get(item_id, timeout_s))

    def cancel(self, item_id: str, *, reason: str = "", timeout_s: Optional[float] = None) -> QueueItem:
        """Cancels a queued or running item: one's own, or (an admin) anyone's
        (``Queue.Cancel``)."""
        return QueueItem(
            self, self._call("Cancel", qpb.CancelQueueItemRequest(item_id=item_id, reason=reason), timeout_s)
        )

    def move(self, item_id: str, position: int, *, timeout_s: Optional[float] = None) -> QueueItem:
        """Moves a queued item to ``position`` among the queued items, 0 = the front
        (``Queue.Move``; admin)."""
        return QueueItem(
            self, self._call("Move", qpb.MoveQueueItemRequest(item_id=item_id, position=position), timeout_s)
        )

    def pause(self, rig_id: str, *, reason: str = "", timeout_s: Optional[float] = None) -> QueueRig:
        """Stops starting items on ``rig_id`` (``Queue.Pause``; admin)."""
        return QueueRig.from_proto(self._call("Pause", qpb.PauseQueueRequest(rig_id=rig_id, reason=reason), timeout_s))

    def resume(self, rig_id: str, *, timeout_s: Optional[float] = None) -> QueueRig:
        """Starts items on ``rig_id`` again (``Queue.Resume``; admin)."""
        return QueueRig.from_proto(self._call("Resume", qpb.ResumeQueueRequest(rig_id=rig_id), timeout_s))

    def watch(
        self,
        *,
        after_seq: int = 0,
        idle_timeout_s: Optional[float] = None,
        timeout_s: Optional[float] = None,
    ) -> Stream[QueueEvent]:
        """The queue now (a ``"snapshot"`` event), then every transition exactly once, moves,
        pauses and progress (``Queue.Watch``); ``after_seq`` also replays the stored
        transitions after it (resume after a disconnect or a server restart)."""

        def convert(m: qpb.QueueEvent) -> Optional[QueueEvent]:
            which = m.WhichOneof("event")
            if which == "snapshot" or which == "reordered":
                s = m.snapshot if which == "snapshot" else m.reordered
                return QueueEvent(
                    kind=which,
                    seq=s.seq,
                    items=tuple(QueueItem(self, i) for i in s.items),
                    rigs=tuple(QueueRig.from_proto(r) for r in s.rigs),
                )
            if which == "transition":
                t = m.transition
                return QueueEvent(
                    kind="transition",
                    seq=t.seq,
                    item_id=t.item_id,
                    from_state=_enum(QueueItemState, getattr(t, "from")),
                    to_state=_enum(QueueItemState, t.to),
                    reason=t.reason,
                    item=QueueItem(self, t.item),
                )
            if which == "progress":
                p = m.progress
                return QueueEvent(
                    kind="progress", item_id=p.item_id, done_steps=p.done_steps, total_steps=p.total_steps
                )
            if which == "rig":
                return QueueEvent(kind="rig", rigs=(QueueRig.from_proto(m.rig),))
            return None

        return self.transport.stream(
            "Queue",
            "Watch",
            qpb.WatchQueueRequest(after_seq=after_seq),
            convert,
            timeout_s=timeout_s,
            idle_timeout_s=idle_timeout_s,
            api="Queue.watch",
        )


def protocol_json(protocol: qpb.Protocol) -> str:
    """The protocol as JSON text (snake_case field names, as the shipped files)."""
    return json_format.MessageToJson(protocol, preserving_proto_field_name=True)
