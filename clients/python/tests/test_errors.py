"""The exception hierarchy: one class per status code, usable with the builtin exception
families; and a real call to a port nobody listens on raises Unavailable."""

from __future__ import annotations

import socket

import grpc
import pytest
from util import TIMEOUT_S

import pamrc
from pamrc import errors


def test_each_status_code_has_its_class():
    for code in grpc.StatusCode:
        cls = errors.error_class(code)
        if code is grpc.StatusCode.OK:
            assert cls is errors.PamrcError
        else:
            assert cls is not errors.PamrcError and cls.code is code, code


def test_classes_join_the_builtin_families():
    assert issubclass(errors.NotFound, LookupError)
    assert issubclass(errors.DeadlineExceeded, TimeoutError)
    assert issubclass(errors.Unavailable, ConnectionError)
    assert issubclass(errors.InvalidArgument, ValueError)  # also raised before a call, for bad arguments
    assert all(issubclass(errors.error_class(c), errors.PamrcError) for c in grpc.StatusCode)


def test_message_is_kept_verbatim():
    e = errors.InvalidArgument("pressure_mpa must be finite, got NaN", method="/pamrc.v1.Rigs/StepRig")
    assert str(e) == "pressure_mpa must be finite, got NaN" and e.code is grpc.StatusCode.INVALID_ARGUMENT
    assert "StepRig" in repr(e)


class _FakeRpcError(grpc.RpcError):
    def __init__(self, code: grpc.StatusCode, details: str) -> None:
        self._code, self._details = code, details

    def code(self) -> grpc.StatusCode:
        return self._code

    def details(self) -> str:
        return self._details


def test_a_deadline_the_server_noticed_first_is_still_a_deadline():
    # tonic answers CANCELLED "Timeout expired" when the deadline passes on its side first.
    e = errors.error_from_rpc(_FakeRpcError(grpc.StatusCode.CANCELLED, "Timeout expired"), "/m")
    assert isinstance(e, errors.DeadlineExceeded) and e.code is grpc.StatusCode.DEADLINE_EXCEEDED
    other = errors.error_from_rpc(_FakeRpcError(grpc.StatusCode.CANCELLED, "client went away"), "/m")
    assert type(other) is errors.Cancelled


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_no_server_is_unavailable_within_the_timeout():
    # Unavailable (the connection refused), not DeadlineExceeded: the call did not wait
    # out its timeout.
    with pamrc.Client(f"127.0.0.1:{free_port()}", timeout_s=TIMEOUT_S) as c:
        with pytest.raises(pamrc.Unavailable) as ei:
            c.rigs()
        assert ei.value.method == "/pamrc.v1.Rigs/ListRigs"
        with pytest.raises(pamrc.Unavailable):
            c.wait_ready(0.5)


def test_the_clients_own_messages_name_python_methods_not_rpcs():
    class EndedStream:
        """A RunProtocol stream that ends without a 'finished' event."""

        api = "ProtocolRun"

        def __iter__(self):
            return self

        def __next__(self):
            raise StopIteration

        def close(self):
            pass

    with pamrc.Client(f"127.0.0.1:{free_port()}") as c:
        c.transport.stream = lambda *args, **kwargs: EndedStream()  # no server: the stream is faked
        run = c.run_protocol([pamrc.Phase.washout(pamrc.Sine(), 10)], "sim-0")
        with pytest.raises(pamrc.ProtocolError) as ei:
            run.wait()
    assert str(ei.value).startswith("ProtocolRun.wait: ") and "RunProtocol" not in str(ei.value)
    assert ei.value.method == "/pamrc.v1.Sessions/RunProtocol"
