"""Recordings: every step of a session, as one Parquet file on the server (one row per
step: n, t, phase, load, u, y_hat, target, every sensor sub-sample), with a JSON manifest.

``Recordings.ExportRecording`` streams the file in chunks; :class:`Recording` checks that
the chunks are contiguous and complete, then hands the bytes to pyarrow::

    df = client.recording(session.recording_id).to_pandas()
    df.plot(x="n", y="u_mpa")

The calls go through a :class:`pamrc.transport.Transport`; a :class:`Recording` is a
handle (no call until one of its methods).
"""

from __future__ import annotations

import io
import os
from typing import Any, Iterator, List, Optional, Union

from pamrc import analysis_service
from pamrc.errors import ProtocolError
from pamrc.models import Bifurcation, BifurcationKind, IpcResult, RecordingInfo, Visibility, visibility_of
from pamrc.transport import Transport
from pamrc.v1 import service_pb2 as pb

__all__ = ["Recording", "list_recordings", "set_recording_visibility"]

_EXPORT = Transport.method("Recordings", "ExportRecording")


def list_recordings(transport: Transport, *, timeout_s: Optional[float] = None) -> List[RecordingInfo]:
    """Every recording on the server the caller may see (``Recordings.ListRecordings``)."""
    resp = transport.unary("Recordings", "ListRecordings", pb.ListRecordingsRequest(), timeout_s=timeout_s)
    return [RecordingInfo.from_proto(r) for r in resp.recordings]


def set_recording_visibility(
    transport: Transport, recording_id: str, visibility: Union[str, Visibility], *, timeout_s: Optional[float] = None
) -> RecordingInfo:
    """Shares a recording with the lab (``"lab"``) or makes it private again
    (``Recordings.SetRecordingVisibility``)."""
    v = f"VISIBILITY_{visibility_of(visibility).name}"
    req = pb.SetRecordingVisibilityRequest(recording_id=recording_id, visibility=v)
    return RecordingInfo.from_proto(transport.unary("Recordings", "SetRecordingVisibility", req, timeout_s=timeout_s))


class Recording:
    """A recording on the server (see :meth:`pamrc.Client.recording`)."""

    def __init__(self, transport: Transport, recording_id: str) -> None:
        self._transport = transport
        #: The recording id.
        self.id = recording_id

    def __repr__(self) -> str:
        return f"Recording({self.id!r})"

    def info(self, *, timeout_s: Optional[float] = None) -> RecordingInfo:
        """Status, rows flushed, columns and manifest (``Recordings.DescribeRecording``)."""
        req = pb.DescribeRecordingRequest(recording_id=self.id)
        return RecordingInfo.from_proto(
            self._transport.unary("Recordings", "DescribeRecording", req, timeout_s=timeout_s)
        )

    def set_visibility(self, visibility: Union[str, Visibility], *, timeout_s: Optional[float] = None) -> RecordingInfo:
        """Shares the recording with the lab (``"lab"``) or makes it private
        (``Recordings.SetRecordingVisibility``)."""
        return set_recording_visibility(self._transport, self.id, visibility, timeout_s=timeout_s)

    def delete(self, *, timeout_s: Optional[float] = None) -> None:
        """Deletes the recording on the server: its owner (or an admin) only, and not while
        its session still writes it (``Recordings.DeleteRecording``)."""
        req = pb.DeleteRecordingRequest(recording_id=self.id)
        self._transport.unary("Recordings", "DeleteRecording", req, timeout_s=timeout_s)

    def chunks(self, *, idle_timeout_s: Optional[float] = None, timeout_s: Optional[float] = None) -> Iterator[bytes]:
        """The Parquet file's bytes in the server's chunks, checked to be contiguous and
        to add up to the announced total (``Recordings.ExportRecording``). Raises
        :class:`pamrc.errors.ProtocolError` on a gap or a short file."""
        t = self._transport
        stream = t.stream(
            "Recordings",
            "ExportRecording",
            pb.ExportRecordingRequest(recording_id=self.id),
            lambda m: m,
            timeout_s=t.timeout(timeout_s, wait=True),
            idle_timeout_s=t.timeout(idle_timeout_s),
            api="Recording.chunks",
        )
        with stream:
            expected = 0
            total: Optional[int] = None
            for chunk in stream:
                if chunk.offset != expected:
                    raise ProtocolError(
                        f"recording {self.id}: chunk at offset {chunk.offset}, expected {expected}", method=_EXPORT
                    )
                if total is None:
                    total = int(chunk.total)
                elif chunk.total != total:
                    raise ProtocolError(
                        f"recording {self.id}: total changed from {total} to {chunk.total} bytes", method=_EXPORT
                    )
                expected += len(chunk.data)
                if expected > total:
                    raise ProtocolError(
                        f"recording {self.id}: {expected} bytes received, more than the announced {total}",
                        method=_EXPORT,
                    )
                yield bytes(chunk.data)
            if total is None:
                raise ProtocolError(f"recording {self.id}: the export sent no chunk", method=_EXPORT)
            if expected != total:
                raise ProtocolError(f"recording {self.id}: export ended at {expected} of {total} bytes", method=_EXPORT)

    def to_bytes(self, **kwargs: Any) -> bytes:
        """The whole Parquet file (``timeout_s``/``idle_timeout_s`` as :meth:`chunks`)."""
        return b"".join(self.chunks(**kwargs))

    def save(self, path: Union[str, os.PathLike[str]], **kwargs: Any) -> int:
        """Writes the Parquet file to ``path`` (atomically: a partial export leaves no
        file); returns its size in bytes."""
        target = os.fspath(path)
        tmp = f"{target}.part"
        size = 0
        try:
            with open(tmp, "wb") as f:
                for chunk in self.chunks(**kwargs):
                    f.write(chunk)
                    size += len(chunk)
            os.replace(tmp, target)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        return size

    def to_arrow(self, **kwargs: Any) -> Any:
        """The recording as a ``pyarrow.Table``."""
        import pyarrow.parquet as pq

        return pq.read_table(io.BytesIO(self.to_bytes(**kwargs)))

    def to_pandas(self, **kwargs: Any) -> Any:
        """The recording as a ``pandas.DataFrame``, one row per step."""
        return self.to_arrow(**kwargs).to_pandas()

    def ipc(self, **kwargs: Any) -> IpcResult:
        """IPC of the recording's states (``Analysis.ComputeIpc``); arguments as
        :meth:`pamrc.Client.ipc`."""
        return analysis_service.ipc(self._transport, self.id, **kwargs)

    def bifurcation(self, kind: Union[str, BifurcationKind] = "extrema", **kwargs: Any) -> Bifurcation:
        """Bifurcation diagram of the recording (``Analysis.Bifurcation``); see
        :meth:`pamrc.Client.bifurcation`."""
        return analysis_service.bifurcation(self._transport, self.id, kind, **kwargs)
