"""The connection to ``pamrc serve``: :class:`Transport`, what every other part of the
client calls the server through.

It owns the gRPC channel (target, TLS, message sizes), the stubs of the pamrc services,
the metadata every call carries (``x-pamrc-client`` and the API key), the deadlines
(``timeout_s`` for unary calls, ``wait_timeout_s`` for calls that wait for phases), the
mapping of a failed call to a :class:`pamrc.errors.PamrcError` (with a hint when a
connection failure is about TLS) and the count of RPCs sent. :mod:`pamrc.rigs`,
:mod:`pamrc.session`, :mod:`pamrc.recording`, :mod:`pamrc.queue_api`,
:mod:`pamrc.bookings`, ... sit above it and call only :meth:`Transport.unary` and
:meth:`Transport.stream`; :class:`pamrc.Client` is a facade over them.

::

    from pamrc.transport import Transport
    from pamrc.v1 import service_pb2 as pb

    with Transport("127.0.0.1:50051") as t:
        rigs = t.unary("Rigs", "ListRigs", pb.ListRigsRequest()).rigs

Identity: on a shared server, the API key (``api_key=``, or ``PAMRC_API_KEY``), sent as
``authorization: Bearer <key>``. A TLS server needs its CA (``root_certificates=``, or the
file ``PAMRC_CA_CERT`` names). A local server without keys (single-user mode) names callers
by the ``x-pamrc-client`` metadata entry (``client_id``).
"""

from __future__ import annotations

import getpass
import os
import socket
import threading
from collections import Counter
from typing import Any, Callable, Dict, List, Optional, Tuple, TypeVar, Union
from typing import Sequence as Seq

import grpc

from pamrc._stream import Stream
from pamrc.errors import PamrcError, Unavailable, error_from_rpc
from pamrc.v1 import admin_pb2_grpc as apb_grpc
from pamrc.v1 import bookings_pb2_grpc as bpb_grpc
from pamrc.v1 import queue_pb2_grpc as qpb_grpc
from pamrc.v1 import service_pb2_grpc as pb_grpc

__all__ = [
    "Transport",
    "PemLike",
    "DEFAULT_TARGET",
    "CLIENT_METADATA_KEY",
    "API_KEY_ENV",
    "CA_CERT_ENV",
    "DEFAULT_TIMEOUT_S",
    "DEFAULT_WAIT_TIMEOUT_S",
    "MAX_MESSAGE_BYTES",
    "SERVICES",
    "default_client_id",
]

#: Where ``pamrc serve`` listens by default.
DEFAULT_TARGET = "127.0.0.1:50051"
#: The metadata entry that names the caller (a display label on a server with keys).
CLIENT_METADATA_KEY = "x-pamrc-client"
#: The environment variable with the API key, read when ``api_key`` is not given.
API_KEY_ENV = "PAMRC_API_KEY"
#: The environment variable naming the CA certificate file (PEM) of a TLS server, read when
#: ``root_certificates`` is not given (for ``https://`` targets and bare ``HOST:PORT``).
CA_CERT_ENV = "PAMRC_CA_CERT"
#: Default deadline of a unary call, s.
DEFAULT_TIMEOUT_S = 30.0
#: Default deadline of a call that waits for phases to end (Run with wait, RunProtocol), s.
DEFAULT_WAIT_TIMEOUT_S = 3600.0
#: Largest message the client accepts (recording chunks, long step streams), bytes.
MAX_MESSAGE_BYTES = 64 * 1024 * 1024
#: The protobuf package of the pamrc services.
PACKAGE = "pamrc.v1"
#: The standard health check (``grpc.health.v1``), not a pamrc service.
HEALTH_METHOD = "/grpc.health.v1.Health/Check"

#: The stub class of each pamrc service, by its name in ``pamrc.v1``.
SERVICES: Dict[str, Callable[[grpc.Channel], Any]] = {
    "Rigs": pb_grpc.RigsStub,
    "Sessions": pb_grpc.SessionsStub,
    "Readouts": pb_grpc.ReadoutsStub,
    "Analysis": pb_grpc.AnalysisStub,
    "Recordings": pb_grpc.RecordingsStub,
    "Admin": apb_grpc.AdminStub,
    "Queue": qpb_grpc.QueueStub,
    "Bookings": bpb_grpc.BookingsStub,
}

R = TypeVar("R")

#: PEM bytes, or the path of a PEM file.
PemLike = Union[bytes, str, "os.PathLike[str]"]


def default_client_id() -> str:
    """``user@host``: stable across one user's processes on one machine, distinct between
    users (so grants mean something without configuration)."""
    try:
        user = getpass.getuser()
    except Exception:  # noqa: BLE001 - no user database (containers)
        user = "user"
    return f"{user}@{socket.gethostname()}"


def _channel_target(
    target: str, credentials: Optional[grpc.ChannelCredentials]
) -> Tuple[str, Optional[grpc.ChannelCredentials]]:
    """The gRPC target and credentials of ``target``: ``http://HOST:PORT`` (as the Rust
    CLI takes it) is ``HOST:PORT`` in plaintext, ``https://HOST:PORT`` is ``HOST:PORT``
    over TLS (with ``credentials``, or the system's root certificates); anything else
    (``HOST:PORT``, gRPC URIs such as ``dns:///HOST:PORT`` or ``unix:/path``) is passed on
    as it is."""
    scheme, sep, rest = target.partition("://")
    scheme = scheme.lower()
    if not sep or scheme not in ("http", "https"):
        return target, credentials
    host, _, path = rest.partition("/")
    if not host or path:
        raise ValueError(f"target {target!r}: give {scheme}://HOST:PORT (a gRPC server has no URL path)")
    if scheme == "http":
        if credentials is not None:
            raise ValueError(f"target {target!r} is plaintext (http://) but TLS credentials were given; use https://")
        return host, None
    return host, credentials if credentials is not None else grpc.ssl_channel_credentials()


def _pem(value: PemLike, what: str) -> bytes:
    """PEM bytes, or the bytes of the file a path names."""
    if isinstance(value, bytes):
        return value
    path = os.fspath(value)
    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError as e:
        raise ValueError(f"{what} {path!r}: cannot read the PEM file: {e}") from None


def _tls_credentials(
    target: str,
    credentials: Optional[grpc.ChannelCredentials],
    root_certificates: Optional[PemLike],
    private_key: Optional[PemLike],
    certificate_chain: Optional[PemLike],
) -> Optional[grpc.ChannelCredentials]:
    """The TLS credentials of a client: given ones, or built from ``root_certificates``
    (else the file of ``PAMRC_CA_CERT``, unless the target is ``http://``)."""
    explicit = root_certificates is not None or private_key is not None or certificate_chain is not None
    if credentials is not None:
        if explicit:
            raise ValueError("give either credentials or root_certificates/private_key/certificate_chain, not both")
        return credentials
    plaintext = target.lower().startswith("http://")
    if plaintext:
        if explicit:
            raise ValueError(f"target {target!r} is plaintext (http://) but TLS certificates were given; use https://")
        return None
    roots: Optional[bytes] = None
    if root_certificates is not None:
        roots = _pem(root_certificates, "root_certificates")
    elif os.environ.get(CA_CERT_ENV, "").strip():
        roots = _pem(os.environ[CA_CERT_ENV].strip(), CA_CERT_ENV)
    if roots is None and not explicit:
        return None
    return grpc.ssl_channel_credentials(
        root_certificates=roots,
        private_key=_pem(private_key, "private_key") if private_key is not None else None,
        certificate_chain=_pem(certificate_chain, "certificate_chain") if certificate_chain is not None else None,
    )


def _transport_hint(message: str, tls: bool) -> str:
    """What a connection failure's message means, when it is about TLS."""
    m = message.lower()
    if tls:
        if "certificate_verify_failed" in m or "certificate verify failed" in m:
            return (
                "the server's certificate is not signed by the CA given (root_certificates / PAMRC_CA_CERT), "
                "or does not name this address"
            )
        if "certificate_required" in m or ("alert" in m and "certificate" in m):
            return "the server requires a client certificate (mutual TLS): pass private_key= and certificate_chain="
        if "wrong_version_number" in m or "wrong version number" in m or "handshake" in m:
            return "the TLS handshake failed: if the server is plaintext, connect with http://HOST:PORT"
        return ""
    if any(x in m for x in ("socket closed", "connection reset", "end of tcp stream", "http1", "ssl", "tls")):
        return (
            "the server closed the plaintext connection: it probably requires TLS; pass root_certificates= "
            "(or set PAMRC_CA_CERT) and connect to https://HOST:PORT"
        )
    return ""


class Transport:
    """The channel to one server and the calls over it.

    Args:
        target: ``host:port`` of the server's gRPC endpoint; ``http://host:port`` (the
            Rust CLI's form) is the same. ``https://host:port`` connects over TLS (with
            ``credentials``, default the system's root certificates).
        client_id: a display label (sent as ``x-pamrc-client``); on a local server without
            keys also the caller's name; default :func:`default_client_id`.
        timeout_s: deadline of every unary call, s.
        wait_timeout_s: deadline of calls that wait for phases to end, s.
        credentials: TLS channel credentials (``None``: plaintext, unless ``https://``).
        options: extra gRPC channel options.
        api_key: the API key of a shared server; default ``PAMRC_API_KEY``, if set.
        root_certificates, private_key, certificate_chain: PEM bytes or paths: the CA of a
            TLS server (default the file ``PAMRC_CA_CERT`` names), a client certificate for
            mutual TLS.

    Safe to share between threads. A context manager; :meth:`close` closes the channel.
    """

    def __init__(
        self,
        target: str = DEFAULT_TARGET,
        *,
        client_id: Optional[str] = None,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        wait_timeout_s: float = DEFAULT_WAIT_TIMEOUT_S,
        credentials: Optional[grpc.ChannelCredentials] = None,
        options: Optional[Seq[Tuple[str, Any]]] = None,
        api_key: Optional[str] = None,
        root_certificates: Optional[PemLike] = None,
        private_key: Optional[PemLike] = None,
        certificate_chain: Optional[PemLike] = None,
    ) -> None:
        #: The target as given.
        self.target = target
        credentials = _tls_credentials(target, credentials, root_certificates, private_key, certificate_chain)
        channel_target, credentials = _channel_target(target, credentials)
        #: Whether the channel is TLS.
        self.tls = credentials is not None
        key = (api_key if api_key is not None else os.environ.get(API_KEY_ENV, "")).strip()
        #: The caller's label (``x-pamrc-client``).
        self.client_id = client_id if client_id is not None else default_client_id()
        #: Default deadline of a unary call, s.
        self.timeout_s = float(timeout_s)
        #: Default deadline of a call that waits for phases to end, s.
        self.wait_timeout_s = float(wait_timeout_s)
        opts: List[Tuple[str, Any]] = [
            ("grpc.max_receive_message_length", MAX_MESSAGE_BYTES),
            ("grpc.max_send_message_length", MAX_MESSAGE_BYTES),
        ]
        opts.extend(options or [])
        if credentials is None:
            self._channel = grpc.insecure_channel(channel_target, options=opts)
        else:
            self._channel = grpc.secure_channel(channel_target, credentials, options=opts)
        metadata: List[Tuple[str, str]] = [(CLIENT_METADATA_KEY, self.client_id)]
        if key:
            metadata.append(("authorization", f"Bearer {key}"))
        #: The metadata every call sends.
        self.metadata: Tuple[Tuple[str, str], ...] = tuple(metadata)
        self._stubs: Dict[str, Any] = {}
        self._lock = threading.Lock()
        #: How many times each RPC was called through this transport, by full method name
        #: (``/pamrc.v1.Rigs/ListRigs``); for tests and diagnostics.
        self.rpc_counts: Counter[str] = Counter()
        self._closed = False

    @property
    def channel(self) -> grpc.Channel:
        """The gRPC channel (for stubs of other services, e.g. reflection)."""
        return self._channel

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed

    def __repr__(self) -> str:
        return f"Transport({self.target!r}, client_id={self.client_id!r})"

    # -- deadlines --------------------------------------------------------------------

    def timeout(self, timeout_s: Optional[float] = None, *, wait: bool = False) -> float:
        """The deadline of a call, s: ``timeout_s`` if given, else :attr:`wait_timeout_s`
        for a call that waits for phases (``wait``), else :attr:`timeout_s`."""
        if timeout_s is not None:
            return float(timeout_s)
        return self.wait_timeout_s if wait else self.timeout_s

    # -- calls ------------------------------------------------------------------------

    @staticmethod
    def method(service: str, name: str) -> str:
        """The full name of an RPC of a pamrc service: ``/pamrc.v1.Rigs/ListRigs``."""
        return f"/{PACKAGE}.{service}/{name}"

    def _callable(self, service: str, name: str) -> Any:
        stub = self._stubs.get(service)
        if stub is None:
            factory = SERVICES.get(service)
            if factory is None:
                raise ValueError(f"unknown service {service!r}: one of {', '.join(SERVICES)}")
            with self._lock:
                stub = self._stubs.setdefault(service, factory(self._channel))
        fn = getattr(stub, name, None)
        if fn is None:
            raise ValueError(f"service {PACKAGE}.{service} has no method {name!r}")
        return fn

    def _count(self, method: str) -> None:
        with self._lock:
            self.rpc_counts[method] += 1

    def error(self, e: grpc.RpcError, method: str) -> PamrcError:
        """The exception of a failed call, with a hint when the failure is about TLS."""
        err = error_from_rpc(e, method)
        if err.code == grpc.StatusCode.UNAVAILABLE:
            hint = _transport_hint(err.message, self.tls)
            if hint:
                err = type(err)(f"{err.message} ({hint})", method=method, code=err.code)
        return err

    def unary(
        self, service: str, name: str, request: Any, *, timeout_s: Optional[float] = None, wait: bool = False
    ) -> Any:
        """Calls the unary RPC ``name`` of ``pamrc.v1.<service>`` and returns its response;
        a failed call raises its :class:`pamrc.errors.PamrcError`. The deadline is
        :meth:`timeout` of ``timeout_s`` and ``wait``."""
        fn = self._callable(service, name)
        method = self.method(service, name)
        self._count(method)
        try:
            return fn(request, timeout=self.timeout(timeout_s, wait=wait), metadata=self.metadata)
        except grpc.RpcError as e:
            raise self.error(e, method) from None

    def stream(
        self,
        service: str,
        name: str,
        request: Any,
        convert: Callable[[Any], Optional[R]],
        *,
        timeout_s: Optional[float] = None,
        idle_timeout_s: Optional[float] = None,
        api: str = "",
    ) -> Stream[R]:
        """Opens the server stream ``name`` of ``pamrc.v1.<service>``: a
        :class:`pamrc.Stream` of its messages passed through ``convert`` (``None`` results
        are left out), returned once the server has accepted the call (a refusal raises
        here, within :attr:`timeout_s`). ``timeout_s`` is the deadline of the whole stream
        (``None``: none), ``idle_timeout_s`` the longest wait for a message; ``api`` names
        the Python method in the stream's own messages."""
        fn = self._callable(service, name)
        method = self.method(service, name)
        self._count(method)
        try:
            call = fn(request, timeout=timeout_s, metadata=self.metadata)
        except grpc.RpcError as e:
            raise self.error(e, method) from None
        return Stream(call, convert, method, idle_timeout_s, ready_timeout_s=self.timeout_s, api=api)

    def health(self, service: str = "", *, timeout_s: Optional[float] = None) -> str:
        """The standard gRPC health status of ``service`` ("" = the server as a whole):
        ``"SERVING"``, ``"NOT_SERVING"``, ... (``grpc.health.v1.Health/Check``)."""
        from grpc_health.v1 import health_pb2, health_pb2_grpc

        self._count(HEALTH_METHOD)
        stub = health_pb2_grpc.HealthStub(self._channel)
        try:
            resp = stub.Check(
                health_pb2.HealthCheckRequest(service=service), timeout=self.timeout(timeout_s), metadata=self.metadata
            )
        except grpc.RpcError as e:
            raise error_from_rpc(e, HEALTH_METHOD) from None
        return str(health_pb2.HealthCheckResponse.ServingStatus.Name(resp.status))

    def wait_ready(self, timeout_s: Optional[float] = None) -> None:
        """Blocks until the channel is connected (or raises
        :class:`pamrc.errors.Unavailable` after ``timeout_s``)."""
        limit = self.timeout(timeout_s)
        try:
            grpc.channel_ready_future(self._channel).result(timeout=limit)
        except grpc.FutureTimeoutError:
            raise Unavailable(f"server {self.target} not reachable within {limit:g} s") from None

    def close(self) -> None:
        """Closes the channel (idempotent); open streams end."""
        if not self._closed:
            self._closed = True
            self._channel.close()

    def __enter__(self) -> Transport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
