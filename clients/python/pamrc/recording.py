"""Recordings: every step of a session, as one Parquet file on the server (one row per
step: n, t, phase, load, u, y_hat, target, every sensor sub-sample), with a JSON manifest.

``Recordings.ExportRecording`` streams the file in chunks; :class:`Recording` checks that
the chunks are contiguous and complete, then hands the bytes to pyarrow::

    df = client.recording(session.recording_id).to_pandas()
    df.plot(x="n", y="u_mpa")
"""

from __future__ import annotations

import io
import os
from typing import TYPE_CHECKING, Any, Iterator, Optional, Union

from pamrc.errors import ProtocolError
from pamrc.models import IpcResult, RecordingInfo, Visibility
from pamrc.v1 import service_pb2 as pb

if TYPE_CHECKING:
    from pamrc.client import Client
    from pamrc.models import Bifurcation, BifurcationKind

__all__ = ["Recording"]

_EXPORT = "/pamrc.v1.Recordings/ExportRecording"


class Recording:
    """A recording on the server (see :meth:`pamrc.Client.recording`)."""

    def __init__(self, client: Client, recording_id: str) -> None:
        self._client = client
        #: The recording id.
        self.id = recording_id

    def __repr__(self) -> str:
        return f"Recording({self.id!r})"

    def info(self, *, timeout_s: Optional[float] = None) -> RecordingInfo:
        """Status, rows flushed, columns and manifest (``Recordings.DescribeRecording``)."""
        c = self._client
        resp = c._unary(
            "Recordings",
            "DescribeRecording",
            c._recordings.DescribeRecording,
            pb.DescribeRecordingRequest(recording_id=self.id),
            timeout_s,
        )
        return RecordingInfo.from_proto(resp)

    def set_visibility(self, visibility: Union[str, Visibility], *, timeout_s: Optional[float] = None) -> RecordingInfo:
        """Shares the recording with the lab (``"lab"``) or makes it private
        (``Recordings.SetRecordingVisibility``)."""
        return self._client.set_recording_visibility(self.id, visibility, timeout_s=timeout_s)

    def chunks(self, *, idle_timeout_s: Optional[float] = None, timeout_s: Optional[float] = None) -> Iterator[bytes]:
        """The Parquet file's bytes in the server's chunks, checked to be contiguous and
        to add up to the announced total (``Recordings.ExportRecording``). Raises
        :class:`pamrc.errors.ProtocolError` on a gap or a short file."""
        c = self._client
        idle = c.timeout_s if idle_timeout_s is None else idle_timeout_s
        total_t = c.wait_timeout_s if timeout_s is None else timeout_s
        stream = c._stream(
            "Recordings",
            "ExportRecording",
            c._recordings.ExportRecording,
            pb.ExportRecordingRequest(recording_id=self.id),
            lambda m: m,
            total_t,
            idle,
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
        """IPC of the recording's states; arguments as :meth:`pamrc.Client.ipc`."""
        return self._client.ipc(self.id, **kwargs)

    def bifurcation(self, kind: Union[str, BifurcationKind] = "extrema", **kwargs: Any) -> Bifurcation:
        """Bifurcation diagram of the recording; see :meth:`pamrc.Client.bifurcation`."""
        return self._client.bifurcation(self.id, kind, **kwargs)
