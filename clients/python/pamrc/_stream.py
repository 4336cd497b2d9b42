"""Server streams with timeouts: :class:`Stream` wraps a gRPC response stream.

A gRPC iterator blocks in ``next()`` with no way to give up; here a reader thread moves
messages into a small bounded queue and the consumer waits on the queue with a timeout.
The queue is bounded (:data:`BUFFER_MESSAGES`), so a slow consumer slows the reader, and
the server sees a slow subscriber (telemetry streams then skip, and say so in
``skipped``); nothing piles up without bound in the client.
"""

from __future__ import annotations

import queue
import threading
from typing import Any, Callable, Generic, Iterator, Optional, TypeVar

import grpc

from pamrc.errors import DeadlineExceeded, error_from_rpc

__all__ = ["Stream", "BUFFER_MESSAGES"]

T = TypeVar("T")

#: Messages read ahead of the consumer.
BUFFER_MESSAGES = 256
#: How often a blocked reader re-checks whether the stream was closed, s.
_POLL_S = 0.1


class _End:
    """Marks the end of the stream."""


_END = _End()


class Stream(Generic[T], Iterator[T]):
    """An iterator over a server stream's messages, converted to Python values.

    - ``for item in stream`` waits at most ``idle_timeout_s`` for each message (``None``:
      as long as it takes) and raises :class:`pamrc.errors.DeadlineExceeded` past it; the
      whole stream ends at its deadline ``timeout_s`` (given when it was opened).
    - :meth:`poll` waits up to a timeout and returns ``None`` if nothing came, keeping the
      stream open (for dashboards and event loops).
    - :meth:`close` (or leaving a ``with`` block) cancels the call on the server.

    The client's methods return a stream only once the server has accepted it (its
    response headers arrived): a subscription is live, so a step or sample produced after
    the method returns is in the stream. A call the server refuses (unknown rig, ...)
    raises right there.

    Errors of the call are raised as :class:`pamrc.errors.PamrcError` subclasses with the
    server's message; the client's own messages (timeouts) name the Python method that
    opened the stream (``api``), the error's ``method`` the RPC.
    """

    def __init__(
        self,
        call: Any,
        convert: Callable[[Any], Optional[T]],
        method: str,
        idle_timeout_s: Optional[float] = None,
        ready_timeout_s: Optional[float] = None,
        api: str = "",
    ) -> None:
        self._call = call
        self._convert = convert
        #: The RPC, e.g. ``/pamrc.v1.Rigs/StreamSamples``.
        self.method = method
        #: The Python method that opened the stream, e.g. ``Client.stream_samples``
        #: (the RPC if not given).
        self.api = api or method
        self.idle_timeout_s = idle_timeout_s
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=BUFFER_MESSAGES)
        self._closed = threading.Event()
        self._ready = threading.Event()
        self._done = False
        self._thread = threading.Thread(target=self._read, name=f"pamrc-stream{method}", daemon=True)
        self._thread.start()
        if ready_timeout_s is not None:
            self._wait_ready(ready_timeout_s)

    def _wait_ready(self, timeout_s: float) -> None:
        """Waits for the server's response headers: the server sends them once its handler
        has accepted the call (for subscriptions: once it is subscribed), so nothing sent
        after this returns is missed. A call the server refused raises here."""
        if not self._ready.wait(timeout_s):
            self.close()
            raise DeadlineExceeded(
                f"{self.api}: the server did not accept the stream within {timeout_s} s", method=self.method
            )
        done = getattr(self._call, "done", None)
        if callable(done) and done():
            code = self._call.code()
            if code is not None and code != grpc.StatusCode.OK:
                self._closed.set()
                self._done = True
                raise error_from_rpc(self._call, self.method)

    # -- reader thread ----------------------------------------------------------------

    def _put(self, item: Any) -> bool:
        while not self._closed.is_set():
            try:
                self._queue.put(item, timeout=_POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def _read(self) -> None:
        try:
            metadata = getattr(self._call, "initial_metadata", None)
            if callable(metadata):
                metadata()  # blocks until the response headers (or the end of the call)
            self._ready.set()
            for msg in self._call:
                if not self._put(msg):
                    return
        except grpc.RpcError as e:
            self._ready.set()
            if self._closed.is_set():
                self._put_final(_END)
                return
            self._put_final(error_from_rpc(e, self.method))
            return
        except Exception as e:  # noqa: BLE001 - handed to the consumer, raised there
            self._ready.set()
            self._put_final(e)
            return
        self._put_final(_END)

    def _put_final(self, item: Any) -> None:
        # The consumer may have gone; never block forever.
        self._put(item)
        if self._closed.is_set():
            try:
                self._queue.put_nowait(item)
            except queue.Full:
                pass

    # -- consumer ---------------------------------------------------------------------

    def _next_raw(self, timeout_s: Optional[float], raise_on_timeout: bool) -> Any:
        if self._done:
            raise StopIteration
        try:
            item = self._queue.get(timeout=timeout_s)
        except queue.Empty:
            if not raise_on_timeout:
                return None
            self.close()
            raise DeadlineExceeded(
                f"{self.api}: no message within {timeout_s} s (idle timeout, idle_timeout_s); the stream was closed",
                method=self.method,
            ) from None
        if item is _END:
            self._done = True
            raise StopIteration
        if isinstance(item, BaseException):
            self._done = True
            raise item
        return item

    def __iter__(self) -> Stream[T]:
        return self

    def __next__(self) -> T:
        while True:
            msg = self._next_raw(self.idle_timeout_s, raise_on_timeout=True)
            value = self._convert(msg)
            if value is not None:
                return value

    def poll(self, timeout_s: float) -> Optional[T]:
        """The next item, or ``None`` if none arrives within ``timeout_s``; the stream
        stays open. Raises ``StopIteration`` at the end of the stream."""
        msg = self._next_raw(timeout_s, raise_on_timeout=False)
        if msg is None:
            return None
        return self._convert(msg)

    def take(self, n: int) -> list[T]:
        """The next ``n`` items (fewer if the stream ends first)."""
        out = []
        for item in self:
            out.append(item)
            if len(out) >= n:
                break
        return out

    @property
    def closed(self) -> bool:
        """Whether the stream was closed or has ended."""
        return self._closed.is_set() or self._done

    def close(self) -> None:
        """Cancels the call (idempotent) and stops the reader."""
        if not self._closed.is_set():
            self._closed.set()
            cancel = getattr(self._call, "cancel", None)
            if callable(cancel):
                cancel()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)

    def __enter__(self) -> Stream[T]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            if not self._closed.is_set():
                self._closed.set()
                cancel = getattr(self._call, "cancel", None)
                if callable(cancel):
                    cancel()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
