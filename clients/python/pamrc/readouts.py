"""The Readouts service over a :class:`pamrc.transport.Transport`: a session's trained
readout as a document (get, put) and who may see it. :class:`pamrc.Session` and
:class:`pamrc.Client` call these (``session.readout()``, ``client.put_readout(...)``)."""

from __future__ import annotations

import json
from typing import Any, Mapping, Optional, Union

from pamrc._check import whole
from pamrc.models import Readout, Visibility, visibility_of
from pamrc.transport import Transport
from pamrc.v1 import service_pb2 as pb

__all__ = ["ReadoutLike", "get_readout", "put_readout", "set_readout_visibility"]

#: A readout document: a :class:`pamrc.Readout`, its JSON text, or the parsed dict.
ReadoutLike = Union[Readout, str, Mapping[str, Any]]


def get_readout(
    transport: Transport, session_id: str, *, version: Optional[int] = None, timeout_s: Optional[float] = None
) -> Readout:
    """The readout of a session (``Readouts.GetReadout``): the current one, or with
    ``version`` a kept snapshot (:attr:`pamrc.Readout.kept_versions` lists them; another
    version is :class:`pamrc.errors.NotFound`, naming the versions kept)."""
    req = pb.GetReadoutRequest(session_id=session_id)
    if version is not None:
        req.version = whole("version", version, 0, note="a version of Readout.kept_versions")
    return Readout.from_proto(transport.unary("Readouts", "GetReadout", req, timeout_s=timeout_s))


def put_readout(
    transport: Transport, session_id: str, readout: ReadoutLike, *, timeout_s: Optional[float] = None
) -> Readout:
    """Sets a session's readout from a document of :func:`get_readout`
    (``Readouts.PutReadout``); a snapshot's document restores it. Returns the document
    as set, with its new :attr:`pamrc.Readout.version`."""
    if isinstance(readout, Readout):
        text = readout.json
    elif isinstance(readout, str):
        text = readout
    else:
        text = json.dumps(dict(readout))
    req = pb.PutReadoutRequest(session_id=session_id, json=text)
    return Readout.from_proto(transport.unary("Readouts", "PutReadout", req, timeout_s=timeout_s))


def set_readout_visibility(
    transport: Transport, session_id: str, visibility: Union[str, Visibility], *, timeout_s: Optional[float] = None
) -> Visibility:
    """Shares a session's readout with the lab or makes it private again
    (``Readouts.SetReadoutVisibility``)."""
    v = f"VISIBILITY_{visibility_of(visibility).name}"
    req = pb.SetReadoutVisibilityRequest(session_id=session_id, visibility=v)
    resp = transport.unary("Readouts", "SetReadoutVisibility", req, timeout_s=timeout_s)
    return Visibility(resp.visibility)
