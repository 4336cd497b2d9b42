"""The gRPC client of ``pamrc serve``: :class:`Client`.

::

    import pamrc

    with pamrc.Client("127.0.0.1:50051", client_id="alice") as client:
        for rig in client.rigs():
            print(rig.id, rig.info.sensor_names, rig.holder or "free")
        with client.create_session(["sim-0"], reset_seed=7, tau_s=0.1, load_n=100) as s:
            s.washout(pamrc.Sine(), 1000)
            s.collect(pamrc.Sine(), 4000, offset=1000)
            print(s.train(1e-4).train_nmse)

Identity: on a shared server, the API key (``api_key=``, or ``PAMRC_API_KEY``), sent as
``authorization: Bearer <key>``; its principal owns what it creates. A TLS server needs its
CA (``root_certificates=``, or the file ``PAMRC_CA_CERT`` names). A local server without
keys (single-user mode) names callers by the ``x-pamrc-client`` metadata entry
(``client_id``). A rig can be commanded only by the principal that holds its grant, a
session only by the one that created it (or an admin).

Timeouts: every unary call has a deadline (``timeout_s``, default 30 s; calls that wait for
phases to finish use ``wait_timeout_s``, default 1 h); every method takes ``timeout_s=`` to
override it. Streams take ``idle_timeout_s`` (the longest wait for the next message) and
``timeout_s`` (a deadline for the whole stream); see :class:`pamrc.Stream`.
"""

from __future__ import annotations

import getpass
import os
import socket
import threading
from collections import Counter
from typing import (
    TYPE_CHECKING,
    Any,
    Callable,
    Dict,
    Iterable,
    List,
    Mapping,
    Optional,
    Set,
    Tuple,
    TypeVar,
    Union,
    cast,
)
from typing import Sequence as Seq

import grpc
import numpy as np
import numpy.typing as npt

from pamrc._check import U32_MAX, whole, within
from pamrc._stream import Stream
from pamrc.errors import InvalidArgument, PamrcError, error_from_rpc
from pamrc.models import (
    AuditEntry,
    Bifurcation,
    BifurcationKind,
    IpcResult,
    KeyInfo,
    Readout,
    RecordingInfo,
    RigChange,
    RigInfo,
    RigState,
    Role,
    Samples,
    SessionChange,
    SessionInfo,
    Visibility,
    WhoAmI,
)
from pamrc.phases import Phase, RidgeLike, phases_proto, ridge_proto
from pamrc.queue_api import Queue
from pamrc.v1 import admin_pb2 as apb
from pamrc.v1 import admin_pb2_grpc as apb_grpc
from pamrc.v1 import service_pb2 as pb
from pamrc.v1 import service_pb2_grpc as pb_grpc

if TYPE_CHECKING:
    from pamrc.recording import Recording
    from pamrc.session import ProtocolRun, Session

__all__ = [
    "Client",
    "Grant",
    "DEFAULT_TARGET",
    "CLIENT_METADATA_KEY",
    "API_KEY_ENV",
    "CA_CERT_ENV",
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

R = TypeVar("R")


def default_client_id() -> str:
    """``user@host``: stable across one user's processes on one machine, distinct between
    users (so grants mean something without configuration)."""
    try:
        user = getpass.getuser()
    except Exception:  # noqa: BLE001 - no user database (containers)
        user = "user"
    return f"{user}@{socket.gethostname()}"


class Grant:
    """A control grant on a rig (``pamrc.v1.RigGrant``). As a context manager it releases
    the rig on exit::

        with client.acquire("sim-0", ttl_s=30) as grant:
            client.step_rig("sim-0", 0.3)
    """

    def __init__(self, client: Client, msg: pb.RigGrant) -> None:
        self._client = client
        #: The rig.
        self.rig_id: str = msg.rig_id
        #: Who holds it (this client's id).
        self.holder: str = msg.holder
        #: Time to live granted, ms.
        self.ttl_ms: int = msg.ttl_ms

    def renew(self, ttl_s: Optional[float] = None) -> Grant:
        """Extends the grant by ``ttl_s`` from now (default: the same ttl)."""
        g = self._client.renew(self.rig_id, ttl_s if ttl_s is not None else self.ttl_ms / 1000.0)
        self.ttl_ms = g.ttl_ms
        self.holder = g.holder
        return self

    def release(self) -> None:
        """Gives the rig back."""
        self._client.release(self.rig_id)

    def __enter__(self) -> Grant:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __repr__(self) -> str:
        return f"Grant(rig_id={self.rig_id!r}, holder={self.holder!r}, ttl_ms={self.ttl_ms})"


#: Range of a grant's time to live, s (``AcquireRigRequest.ttl_ms``: 100 .. 600000 ms).
GRANT_TTL_RANGE_S = (0.1, 600.0)


def _ttl_ms(ttl_s: Optional[float]) -> int:
    """``ttl_ms`` of a request: 0 (the server's default, 30 s) for ``None``."""
    if ttl_s is None:
        return 0
    lo, hi = GRANT_TTL_RANGE_S
    return int(round(within("ttl_s", ttl_s, lo, hi, "s", note="None: the server's default, 30 s") * 1000.0))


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


PemLike = Union[bytes, str, "os.PathLike[str]"]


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


def _max_delay(max_delay: Union[str, Mapping[int, int], None]) -> str:
    if max_delay is None:
        return ""
    if isinstance(max_delay, str):
        return max_delay
    return ",".join(f"{int(d)}:{int(k)}" for d, k in sorted(max_delay.items()))


def _bifurcation_kind(kind: Union[str, BifurcationKind, int]) -> int:
    if isinstance(kind, str):
        try:
            return int(BifurcationKind[kind.upper()])
        except KeyError:
            raise ValueError(f"bifurcation kind must be one of minima, extrema, values; got {kind!r}") from None
    return int(kind)


class Client:
    """A connection to ``pamrc serve``.

    Args:
        target: ``host:port`` of the server's gRPC endpoint; ``http://host:port`` (the
            Rust CLI's form) is the same. ``https://host:port`` connects over TLS (with
            ``credentials``, default the system's root certificates), e.g. through a
            TLS-terminating proxy: ``pamrc serve`` itself speaks plaintext.
        client_id: a display label (sent as ``x-pamrc-client``); on a local server without
            keys also the caller's name; default :func:`default_client_id`.
        api_key: the API key of a shared server (``pamrc_<id>_<secret>``); default the
            ``PAMRC_API_KEY`` environment variable, if set.
        root_certificates: the CA certificate (PEM bytes, or a path to the file) that signed
            a TLS server's certificate; default the file ``PAMRC_CA_CERT`` names, if set
            (not for ``http://`` targets). Given (or from the environment), the connection
            is TLS.
        private_key, certificate_chain: a client certificate (PEM bytes or paths) for a
            server with mutual TLS.
        timeout_s: deadline of every unary call, s.
        wait_timeout_s: deadline of calls that wait for phases to end, s.
        credentials: TLS channel credentials (``None``: plaintext, unless ``https://``).
        options: extra gRPC channel options.

    Use as a context manager, or call :meth:`close`.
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
        key = api_key if api_key is not None else os.environ.get(API_KEY_ENV, "")
        key = key.strip()
        self.client_id = client_id if client_id is not None else default_client_id()
        self.timeout_s = float(timeout_s)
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
        self._metadata = tuple(metadata)
        self._admin = apb_grpc.AdminStub(self._channel)
        self._rigs = pb_grpc.RigsStub(self._channel)
        self._sessions = pb_grpc.SessionsStub(self._channel)
        self._readouts = pb_grpc.ReadoutsStub(self._channel)
        self._analysis = pb_grpc.AnalysisStub(self._channel)
        self._recordings = pb_grpc.RecordingsStub(self._channel)
        self._lock = threading.Lock()
        #: How many times each RPC was called through this client, by full method name
        #: (``/pamrc.v1.Rigs/ListRigs``); for tests and diagnostics.
        self.rpc_counts: Counter[str] = Counter()
        self._sensor_names: Dict[str, Tuple[str, ...]] = {}
        self._closed = False
        # Rigs this client acquired explicitly (AcquireRig) and has not released.
        self._acquired: Set[str] = set()
        #: The experiment queue (``pamrc.v1.Queue``): submit protocols, list, watch.
        self.queue = Queue(self)

    # -- plumbing ---------------------------------------------------------------------

    def _count(self, method: str) -> None:
        with self._lock:
            self.rpc_counts[method] += 1

    def _unary(self, service: str, name: str, fn: Any, request: Any, timeout_s: Optional[float]) -> Any:
        method = f"/pamrc.v1.{service}/{name}"
        self._count(method)
        try:
            return fn(request, timeout=self.timeout_s if timeout_s is None else timeout_s, metadata=self._metadata)
        except grpc.RpcError as e:
            raise self._error(e, method) from None

    def _error(self, e: grpc.RpcError, method: str) -> PamrcError:
        """The exception of a failed call, with a hint when the failure is about TLS."""
        err = error_from_rpc(e, method)
        if err.code == grpc.StatusCode.UNAVAILABLE:
            hint = _transport_hint(err.message, self.tls)
            if hint:
                err = type(err)(f"{err.message} ({hint})", method=method, code=err.code)
        return err

    def _stream(
        self,
        service: str,
        name: str,
        fn: Any,
        request: Any,
        convert: Callable[[Any], Optional[R]],
        timeout_s: Optional[float],
        idle_timeout_s: Optional[float],
        api: str = "",
    ) -> Stream[R]:
        method = f"/pamrc.v1.{service}/{name}"
        self._count(method)
        try:
            call = fn(request, timeout=timeout_s, metadata=self._metadata)
        except grpc.RpcError as e:
            raise self._error(e, method) from None
        return Stream(call, convert, method, idle_timeout_s, ready_timeout_s=self.timeout_s, api=api)

    def close(self) -> None:
        """Closes the channel (idempotent); open streams end."""
        if not self._closed:
            self._closed = True
            self._channel.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Client({self.target!r}, client_id={self.client_id!r})"

    def wait_ready(self, timeout_s: Optional[float] = None) -> None:
        """Blocks until the channel is connected (or raises
        :class:`pamrc.errors.Unavailable` after ``timeout_s``)."""
        from pamrc.errors import Unavailable

        try:
            grpc.channel_ready_future(self._channel).result(timeout=self.timeout_s if timeout_s is None else timeout_s)
        except grpc.FutureTimeoutError:
            raise Unavailable(f"server {self.target} not reachable within {timeout_s or self.timeout_s} s") from None

    def health(self, service: str = "", *, timeout_s: Optional[float] = None) -> str:
        """The standard gRPC health status of ``service`` ("" = the server as a whole):
        ``"SERVING"``, ``"NOT_SERVING"``, ... (``grpc.health.v1.Health/Check``)."""
        from grpc_health.v1 import health_pb2, health_pb2_grpc

        method = "/grpc.health.v1.Health/Check"
        self._count(method)
        stub = health_pb2_grpc.HealthStub(self._channel)
        try:
            resp = stub.Check(
                health_pb2.HealthCheckRequest(service=service),
                timeout=self.timeout_s if timeout_s is None else timeout_s,
                metadata=self._metadata,
            )
        except grpc.RpcError as e:
            raise error_from_rpc(e, method) from None
        return str(health_pb2.HealthCheckResponse.ServingStatus.Name(resp.status))

    # -- Rigs -------------------------------------------------------------------------

    def rigs(self, *, timeout_s: Optional[float] = None) -> List[RigState]:
        """Every rig the server sees, with live status (``Rigs.ListRigs``)."""
        resp = self._unary("Rigs", "ListRigs", self._rigs.ListRigs, pb.ListRigsRequest(), timeout_s)
        out = [RigState.from_proto(r) for r in resp.rigs]
        for r in out:
            self._sensor_names[r.id] = r.info.sensor_names
        return out

    def rig(self, rig_id: str, *, timeout_s: Optional[float] = None) -> RigState:
        """One rig's state (from ``Rigs.ListRigs``); :class:`pamrc.errors.NotFound` if
        the server does not know it."""
        from pamrc.errors import NotFound

        rigs = self.rigs(timeout_s=timeout_s)
        for r in rigs:
            if r.id == rig_id:
                return r
        raise NotFound(
            f"unknown rig {rig_id!r}; known rigs: {', '.join(r.id for r in rigs) or 'none'}",
            method="/pamrc.v1.Rigs/ListRigs",
        )

    def watch_rigs(
        self, *, idle_timeout_s: Optional[float] = None, timeout_s: Optional[float] = None
    ) -> Stream[RigChange]:
        """Rigs appearing, disappearing, changing hands: the current set first
        (:attr:`RigChangeKind.PRESENT`), then changes (``Rigs.WatchRigs``)."""

        def convert(m: pb.RigChange) -> RigChange:
            ch = RigChange.from_proto(m)
            self._sensor_names[ch.rig.id] = ch.rig.info.sensor_names
            return ch

        return self._stream(
            "Rigs",
            "WatchRigs",
            self._rigs.WatchRigs,
            pb.WatchRigsRequest(),
            convert,
            timeout_s,
            idle_timeout_s,
            api="Client.watch_rigs",
        )

    def stream_samples(
        self,
        rig_ids: Union[str, Iterable[str], None] = None,
        *,
        max_rate_hz: Optional[float] = None,
        idle_timeout_s: Optional[float] = None,
        timeout_s: Optional[float] = None,
    ) -> Stream[Samples]:
        """Sensor samples of the given rigs (all rigs for ``None``) as they are measured
        (``Rigs.StreamSamples``). Each item's :attr:`Samples.values` is an L x M array;
        :attr:`Samples.skipped` counts samples this subscriber missed by reading slowly,
        :attr:`Samples.server_time_unix_ns` is when the server received them. With
        ``max_rate_hz`` the server sends at most that many per second and rig, counting
        the others in :attr:`Samples.decimated`."""
        ids = [rig_ids] if isinstance(rig_ids, str) else list(rig_ids or [])
        if not self._sensor_names or any(i not in self._sensor_names for i in ids):
            try:
                self.rigs()
            except Exception:  # noqa: BLE001 - names are a convenience; the stream says what is wrong
                pass
        names = self._sensor_names

        def convert(m: pb.RigSamples) -> Samples:
            return Samples.from_proto(
                m.samples, m.rig_id, m.skipped, names.get(m.rig_id, ()), m.server_time_unix_ns, m.decimated
            )

        req = pb.StreamSamplesRequest(rig_ids=ids)
        if max_rate_hz is not None:
            req.max_rate_hz = float(max_rate_hz)
        return self._stream(
            "Rigs",
            "StreamSamples",
            self._rigs.StreamSamples,
            req,
            convert,
            timeout_s,
            idle_timeout_s,
            api="Client.stream_samples",
        )

    def set_load(self, rig_id: str, load_n: float, *, timeout_s: Optional[float] = None) -> int:
        """Sets a rig's external load ``load_n`` (N) from its next step (grant holder
        only); returns the step from which it applies (``Rigs.SetLoad``). On a rig of a
        session this is that rig's load alone (the session's other rigs keep theirs),
        from the session's next step, and the step returned is the session's; see also
        :meth:`pamrc.Session.set_load` and :meth:`pamrc.Session.set_rig_loads`."""
        resp = self._unary(
            "Rigs", "SetLoad", self._rigs.SetLoad, pb.SetLoadRequest(rig_id=rig_id, load_n=float(load_n)), timeout_s
        )
        return int(resp.from_seq)

    def acquire(self, rig_id: str, *, ttl_s: Optional[float] = None, timeout_s: Optional[float] = None) -> Grant:
        """Takes the control grant of a rig for ``ttl_s`` (0.1 .. 600 s; ``None``: the
        server's default, 30 s) (``Rigs.AcquireRig``). :class:`pamrc.errors.PermissionDenied`
        if another client holds it; :class:`pamrc.errors.InvalidArgument` (a
        ``ValueError``) for a ``ttl_s`` out of range, before any call."""
        resp = self._unary(
            "Rigs",
            "AcquireRig",
            self._rigs.AcquireRig,
            pb.AcquireRigRequest(rig_id=rig_id, ttl_ms=_ttl_ms(ttl_s)),
            timeout_s,
        )
        self._acquired.add(rig_id)
        return Grant(self, resp)

    def renew(self, rig_id: str, ttl_s: Optional[float] = None, *, timeout_s: Optional[float] = None) -> Grant:
        """Extends this client's grant on a rig to ``ttl_s`` from now (0.1 .. 600 s;
        ``None``: the server's default, 30 s) (``Rigs.RenewRig``)."""
        resp = self._unary(
            "Rigs", "RenewRig", self._rigs.RenewRig, pb.RenewRigRequest(rig_id=rig_id, ttl_ms=_ttl_ms(ttl_s)), timeout_s
        )
        return Grant(self, resp)

    def release(self, rig_id: str, *, reason: str = "", timeout_s: Optional[float] = None) -> None:
        """Gives a rig's grant back (``Rigs.ReleaseRig``). An admin may release another
        principal's grant (a force-release): ``reason`` is shown to the rig's watchers."""
        self._unary(
            "Rigs", "ReleaseRig", self._rigs.ReleaseRig, pb.ReleaseRigRequest(rig_id=rig_id, reason=reason), timeout_s
        )
        self._acquired.discard(rig_id)

    def reset_rig(
        self,
        rig_id: str,
        seed: int = 0,
        *,
        tau_s: Optional[float] = None,
        load_n: Optional[float] = None,
        timeout_s: Optional[float] = None,
    ) -> RigInfo:
        """Restarts a simulated rig: state, noise seed, and optionally tau and the load
        (grant holder only; ``Rigs.ResetRig``). Returns the rig's info after the reset."""
        req = pb.ResetRigRequest(rig_id=rig_id, seed=whole("seed", seed))
        if tau_s is not None:
            req.tau_s = float(tau_s)
        if load_n is not None:
            req.load_n = float(load_n)
        resp = self._unary("Rigs", "ResetRig", self._rigs.ResetRig, req, timeout_s)
        info = RigInfo.from_proto(resp.info)
        self._sensor_names[info.id] = info.sensor_names
        return info

    def step_rig(
        self,
        rig_id: str,
        pressure_mpa: float,
        *,
        load_n: Optional[float] = None,
        timeout_s: Optional[float] = None,
    ) -> Samples:
        """One lockstep step of a granted rig that no session uses: holds
        ``pressure_mpa`` for tau and returns what the rig measured (``Rigs.StepRig``)."""
        req = pb.StepRigRequest(rig_id=rig_id, pressure_mpa=float(pressure_mpa))
        if load_n is not None:
            req.load_n = float(load_n)
        resp = self._unary("Rigs", "StepRig", self._rigs.StepRig, req, timeout_s)
        return Samples.from_proto(resp.samples, rig_id, 0, self._sensor_names.get(rig_id, ()))

    # -- Sessions ---------------------------------------------------------------------

    def create_session(
        self,
        rigs: Union[str, Iterable[str]],
        *,
        sensors: Optional[Iterable[str]] = None,
        clamp: Optional[Tuple[float, float]] = None,
        rig_sensors: Optional[Mapping[str, Union[str, Iterable[str]]]] = None,
        rig_clamps: Optional[Mapping[str, Tuple[float, float]]] = None,
        ridge: RidgeLike = None,
        record: bool = False,
        reset_seed: Optional[int] = None,
        tau_s: Optional[float] = None,
        load_n: Optional[float] = None,
        timeout_s: Optional[float] = None,
    ) -> Session:
        """Creates a session (a reservoir) on ``rigs``, in state order
        (``Sessions.CreateSession``).

        Args:
            rigs: rig id, or ids (multi-PAM: their sensors side by side, one output each).
            sensors: sensors in the state (default: all four).
            clamp: Eq. 6 clamp ``(u_min, u_max)`` MPa (default ``(0, 0.5)``).
            rig_sensors: multi-PAM: sensors of single rigs' parts of the state, by rig id
                (``{"sim-1": ["length"]}``; a rig left out, or given ``[]``, uses
                ``sensors``). The state dimension is then L x the sum of the rigs'
                sensor counts.
            rig_clamps: multi-PAM: Eq. 6 clamp ``(u_min, u_max)`` MPa of single rigs'
                commands, by rig id (a rig left out uses ``clamp``).
            ridge: a lambda, a grid of lambdas (validated), or a :class:`pamrc.Ridge`.
            record: record every step (then :meth:`pamrc.Session.recording`).
            reset_seed: reset the (simulated) rigs first, with this noise seed.
            tau_s: with the reset, the input interval tau (default: keep).
            load_n: with the reset, the initial load (default: keep).

        The rigs of ``rig_sensors`` and ``rig_clamps`` must be among ``rigs``, and the
        sensors and ranges valid for them: the server checks
        (:class:`pamrc.errors.InvalidArgument` naming the rig otherwise).
        :attr:`pamrc.SessionInfo.rig_settings` reports what every rig uses.

        The session is deleted when its ``with`` block ends.
        """
        from pamrc.session import Session

        req = session_request(
            rigs,
            sensors=sensors,
            clamp=clamp,
            rig_sensors=rig_sensors,
            rig_clamps=rig_clamps,
            ridge=ridge,
            record=record,
            reset_seed=reset_seed,
            tau_s=tau_s,
            load_n=load_n,
        )
        resp = self._unary("Sessions", "CreateSession", self._sessions.CreateSession, req, timeout_s)
        return Session(self, SessionInfo.from_proto(resp))

    def session(self, session_id: str, *, timeout_s: Optional[float] = None) -> Session:
        """A handle on an existing session (``Sessions.GetSession``)."""
        from pamrc.session import Session

        return Session(self, self._get_session(session_id, timeout_s))

    def _get_session(self, session_id: str, timeout_s: Optional[float]) -> SessionInfo:
        resp = self._unary(
            "Sessions",
            "GetSession",
            self._sessions.GetSession,
            pb.GetSessionRequest(session_id=session_id),
            timeout_s,
        )
        return SessionInfo.from_proto(resp)

    def sessions(self, *, timeout_s: Optional[float] = None) -> List[SessionInfo]:
        """Every session on the server (``Sessions.ListSessions``)."""
        resp = self._unary("Sessions", "ListSessions", self._sessions.ListSessions, pb.ListSessionsRequest(), timeout_s)
        return [SessionInfo.from_proto(s) for s in resp.sessions]

    def watch_sessions(
        self, *, idle_timeout_s: Optional[float] = None, timeout_s: Optional[float] = None
    ) -> Stream[SessionChange]:
        """Session state changes (``Sessions.WatchSessions``): the current sessions first
        (:attr:`SessionChangeKind.PRESENT`), then every creation, phase start and end, mode
        switch, stop, failure and deletion, each with the session after the change."""
        return self._stream(
            "Sessions",
            "WatchSessions",
            self._sessions.WatchSessions,
            pb.WatchSessionsRequest(),
            SessionChange.from_proto,
            timeout_s,
            idle_timeout_s,
            api="Client.watch_sessions",
        )

    def run_protocol(
        self,
        phases: Iterable[Phase],
        rigs: Union[str, Iterable[str]],
        *,
        sensors: Optional[Iterable[str]] = None,
        clamp: Optional[Tuple[float, float]] = None,
        rig_sensors: Optional[Mapping[str, Union[str, Iterable[str]]]] = None,
        rig_clamps: Optional[Mapping[str, Tuple[float, float]]] = None,
        ridge: RidgeLike = None,
        record: bool = False,
        reset_seed: Optional[int] = None,
        tau_s: Optional[float] = None,
        load_n: Optional[float] = None,
        stream_steps: bool = False,
        include_state: bool = False,
        idle_timeout_s: Optional[float] = None,
        timeout_s: Optional[float] = None,
    ) -> ProtocolRun:
        """Runs a whole protocol server-side on a new session with these settings (see
        :meth:`create_session`), streaming progress, phase results and (with
        ``stream_steps``) every step (``Sessions.RunProtocol``). Iterate the returned
        :class:`pamrc.ProtocolRun`, or call its ``wait()``. The session stays on the
        server after the protocol; ``run.session`` is a handle on it."""
        req = pb.RunProtocolRequest(
            phases=phases_proto(phases), stream_steps=bool(stream_steps), include_state=bool(include_state)
        )
        req.session.CopyFrom(
            session_request(
                rigs,
                sensors=sensors,
                clamp=clamp,
                rig_sensors=rig_sensors,
                rig_clamps=rig_clamps,
                ridge=ridge,
                record=record,
                reset_seed=reset_seed,
                tau_s=tau_s,
                load_n=load_n,
            )
        )
        return self._run_protocol(req, idle_timeout_s, timeout_s)

    def _run_protocol(
        self, req: pb.RunProtocolRequest, idle_timeout_s: Optional[float], timeout_s: Optional[float]
    ) -> ProtocolRun:
        from pamrc.session import ProtocolRun

        return ProtocolRun(self, req, idle_timeout_s, self.wait_timeout_s if timeout_s is None else timeout_s)

    # -- Analysis ---------------------------------------------------------------------

    def ipc(
        self,
        recording_id: Optional[str] = None,
        *,
        states: Optional[npt.ArrayLike] = None,
        input: Optional[npt.ArrayLike] = None,
        washout: int = 0,
        max_degree: int = 0,
        max_delay: Union[str, Mapping[int, int], None] = None,
        surrogates: int = 0,
        distribution: str = "",
        input_range: Optional[Tuple[float, float]] = None,
        threshold: str = "",
        seed: int = 0,
        timeout_s: Optional[float] = None,
    ) -> IpcResult:
        """Information processing capacity of a recording, or of uploaded ``states``
        (T x N, rows = time) driven by ``input`` (T samples) (``Analysis.ComputeIpc``).

        Args:
            recording_id: a recording (its x_n rows; its u_n of rig 0 unless ``input``).
            states: T x N states instead of a recording.
            input: the input u_n (required with ``states``).
            washout: rows discarded first.
            max_degree: highest total degree (0 = server default).
            max_delay: per degree, e.g. ``{1: 30, 2: 15}`` or ``"1:30,2:15"``.
            surrogates: surrogate count of the threshold.
            distribution: ``"uniform"`` or ``"gaussian"``.
            input_range: declared ``(low, high)`` of a uniform input (default ``(-1, 1)``).
            threshold: ``"surrogate"``, ``"chi2"`` or ``"none"``.
            seed: seed of the surrogates.
        """
        req = pb.IpcRequest(
            washout=whole("washout", washout, 0, U32_MAX),
            max_degree=whole("max_degree", max_degree, 0, U32_MAX, note="0: the server's default"),
            max_delay=_max_delay(max_delay),
            surrogates=whole("surrogates", surrogates, 0, U32_MAX),
            distribution=distribution,
            threshold=threshold,
            seed=whole("seed", seed),
        )
        if (recording_id is None) == (states is None):
            raise ValueError("give either recording_id or states")
        if recording_id is not None:
            req.recording_id = recording_id
        else:
            x = np.asarray(states, dtype=np.float64)
            if x.ndim == 1:
                x = x.reshape(-1, 1)
            if x.ndim != 2:
                raise ValueError(f"states must be T x N (rows = time), got shape {x.shape}")
            req.states.rows, req.states.cols = int(x.shape[0]), int(x.shape[1])
            req.states.values.extend(np.ascontiguousarray(x).ravel().tolist())
        if input is not None:
            u = np.asarray(input, dtype=np.float64)
            if u.ndim != 1:
                raise ValueError(f"input must be 1-D (T samples), got shape {u.shape}")
            req.input.extend(u.tolist())
        if input_range is not None:
            req.input_low, req.input_high = float(input_range[0]), float(input_range[1])
        resp = self._unary(
            "Analysis",
            "ComputeIpc",
            self._analysis.ComputeIpc,
            req,
            self.wait_timeout_s if timeout_s is None else timeout_s,
        )
        return IpcResult.from_proto(resp)

    def bifurcation(
        self,
        recording_id: str,
        kind: Union[str, BifurcationKind] = "extrema",
        *,
        sensor: str = "",
        discard_steps: int = 0,
        last_steps: int = 0,
        timeout_s: Optional[float] = None,
    ) -> Bifurcation:
        """Bifurcation diagram of a recording: per load, the local minima of a sensor
        (``"minima"``, open loop), the local extrema of u_n (``"extrema"``, closed-loop
        sine tasks) or the last values of u_n (``"values"``, closed-loop maps), with the
        regime (``Analysis.Bifurcation``).

        Args:
            sensor: MINIMA: the sensor of rig 0 (default ``"resistance"``).
            discard_steps: steps discarded after every load change.
            last_steps: VALUES: how many last steps per load.
        """
        req = pb.BifurcationRequest(
            recording_id=recording_id,
            kind=cast(Any, _bifurcation_kind(kind)),
            sensor=sensor,
            discard_steps=whole("discard_steps", discard_steps),
            last_steps=whole("last_steps", last_steps, note="0: the server's default"),
        )
        resp = self._unary(
            "Analysis",
            "Bifurcation",
            self._analysis.Bifurcation,
            req,
            self.wait_timeout_s if timeout_s is None else timeout_s,
        )
        return Bifurcation.from_proto(resp)

    # -- Readouts (by session id) -----------------------------------------------------

    def readout(self, session_id: str, *, timeout_s: Optional[float] = None) -> Readout:
        """The trained readout of a session (``Readouts.GetReadout``)."""
        resp = self._unary(
            "Readouts",
            "GetReadout",
            self._readouts.GetReadout,
            pb.GetReadoutRequest(session_id=session_id),
            timeout_s,
        )
        return Readout.from_proto(resp)

    def put_readout(
        self, session_id: str, readout: Union[Readout, str, Mapping[str, Any]], *, timeout_s: Optional[float] = None
    ) -> Readout:
        """Sets a session's readout from a document of :meth:`readout` (a
        :class:`pamrc.Readout`, its JSON text, or the parsed dict)
        (``Readouts.PutReadout``)."""
        import json

        if isinstance(readout, Readout):
            text = readout.json
        elif isinstance(readout, str):
            text = readout
        else:
            text = json.dumps(dict(readout))
        resp = self._unary(
            "Readouts",
            "PutReadout",
            self._readouts.PutReadout,
            pb.PutReadoutRequest(session_id=session_id, json=text),
            timeout_s,
        )
        return Readout.from_proto(resp)

    # -- Recordings -------------------------------------------------------------------

    def recordings(self, *, timeout_s: Optional[float] = None) -> List[RecordingInfo]:
        """Every recording on the server (``Recordings.ListRecordings``)."""
        resp = self._unary(
            "Recordings",
            "ListRecordings",
            self._recordings.ListRecordings,
            pb.ListRecordingsRequest(),
            timeout_s,
        )
        return [RecordingInfo.from_proto(r) for r in resp.recordings]

    def recording(self, recording_id: str) -> Recording:
        """A handle on a recording: ``.info()``, ``.to_pandas()``, ``.save(path)``; no call
        is made until one of them."""
        from pamrc.recording import Recording

        return Recording(self, recording_id)

    def set_recording_visibility(
        self, recording_id: str, visibility: Union[str, Visibility], *, timeout_s: Optional[float] = None
    ) -> RecordingInfo:
        """Shares a recording with the lab (``"lab"``) or makes it private again
        (``"private"``); its owner or an admin (``Recordings.SetRecordingVisibility``)."""
        v = f"VISIBILITY_{_visibility(visibility).name}"
        req = pb.SetRecordingVisibilityRequest(recording_id=recording_id, visibility=v)
        resp = self._unary(
            "Recordings", "SetRecordingVisibility", self._recordings.SetRecordingVisibility, req, timeout_s
        )
        return RecordingInfo.from_proto(resp)

    def set_readout_visibility(
        self, session_id: str, visibility: Union[str, Visibility], *, timeout_s: Optional[float] = None
    ) -> Visibility:
        """Shares a session's readout with the lab or makes it private again
        (``Readouts.SetReadoutVisibility``)."""
        v = f"VISIBILITY_{_visibility(visibility).name}"
        req = pb.SetReadoutVisibilityRequest(session_id=session_id, visibility=v)
        resp = self._unary("Readouts", "SetReadoutVisibility", self._readouts.SetReadoutVisibility, req, timeout_s)
        return Visibility(resp.visibility)

    # -- access -----------------------------------------------------------------------

    def whoami(self, *, timeout_s: Optional[float] = None) -> WhoAmI:
        """Who this client is to the server: principal, role, scopes, the server's mode
        (``Admin.WhoAmI``). Shows :attr:`pamrc.WhoAmI.warning` if the server is insecure."""
        resp = self._unary("Admin", "WhoAmI", self._admin.WhoAmI, apb.WhoAmIRequest(), timeout_s)
        return WhoAmI.from_proto(resp)

    def create_key(
        self,
        name: str,
        role: Union[str, Role],
        *,
        expires_in_s: Optional[float] = None,
        timeout_s: Optional[float] = None,
    ) -> Tuple[KeyInfo, str]:
        """Creates an API key for principal ``name`` (admin; ``Admin.CreateKey``); returns
        the key's info and the key itself, which the server never shows again."""
        r = _role(role)
        expires = 0 if expires_in_s is None else max(1, int(round(within("expires_in_s", expires_in_s, 1, 1e11, "s"))))
        req = apb.CreateKeyRequest(name=name, role=f"ROLE_{r.name}", expires_in_s=expires)
        resp = self._unary("Admin", "CreateKey", self._admin.CreateKey, req, timeout_s)
        return KeyInfo.from_proto(resp.key), resp.secret

    def keys(self, *, timeout_s: Optional[float] = None) -> List[KeyInfo]:
        """Every API key, never a secret (admin; ``Admin.ListKeys``)."""
        resp = self._unary("Admin", "ListKeys", self._admin.ListKeys, apb.ListKeysRequest(), timeout_s)
        return [KeyInfo.from_proto(k) for k in resp.keys]

    def revoke_key(self, key: str, *, timeout_s: Optional[float] = None) -> List[KeyInfo]:
        """Revokes the key with id ``key``, or every live key of the principal named ``key``
        (admin; ``Admin.RevokeKey``); their open streams end within a second."""
        resp = self._unary("Admin", "RevokeKey", self._admin.RevokeKey, apb.RevokeKeyRequest(key=key), timeout_s)
        return [KeyInfo.from_proto(k) for k in resp.revoked]

    def audit(
        self,
        *,
        principal: str = "",
        since_unix_s: float = 0.0,
        until_unix_s: float = 0.0,
        target: str = "",
        method: str = "",
        limit: int = 0,
        timeout_s: Optional[float] = None,
    ) -> List[AuditEntry]:
        """The audit log, oldest first: every mutating call, filtered (admin;
        ``Admin.ListAudit``)."""
        req = apb.ListAuditRequest(
            principal=principal,
            since_unix_s=float(since_unix_s),
            until_unix_s=float(until_unix_s),
            target=target,
            method=method,
            limit=whole("limit", limit, 0, 10_000),
        )
        resp = self._unary("Admin", "ListAudit", self._admin.ListAudit, req, timeout_s)
        return [AuditEntry.from_proto(e) for e in resp.entries]


def _visibility(v: Union[str, Visibility]) -> Visibility:
    if isinstance(v, str):
        try:
            return Visibility[v.upper()]
        except KeyError:
            raise ValueError(f"visibility must be 'private' or 'lab', got {v!r}") from None
    return Visibility(v)


def _role(r: Union[str, Role]) -> Role:
    if isinstance(r, str):
        try:
            return Role[r.upper()]
        except KeyError:
            raise ValueError(f"role must be 'observer', 'operator' or 'admin', got {r!r}") from None
    return Role(r)


def session_request(
    rigs: Union[str, Iterable[str]],
    *,
    sensors: Optional[Iterable[str]] = None,
    clamp: Optional[Tuple[float, float]] = None,
    ridge: RidgeLike = None,
    record: bool = False,
    reset_seed: Optional[int] = None,
    tau_s: Optional[float] = None,
    load_n: Optional[float] = None,
    rig_sensors: Optional[Mapping[str, Union[str, Iterable[str]]]] = None,
    rig_clamps: Optional[Mapping[str, Tuple[float, float]]] = None,
) -> pb.CreateSessionRequest:
    """The ``pamrc.v1.CreateSessionRequest`` of :meth:`Client.create_session`'s
    arguments."""
    ids = [rigs] if isinstance(rigs, str) else list(rigs)
    req = pb.CreateSessionRequest(rig_ids=ids, sensors=list(sensors or []), record=bool(record))
    if clamp is not None:
        req.clamp_min_mpa, req.clamp_max_mpa = _clamp_pair("clamp", clamp)
    req.rig_settings.extend(rig_settings_proto(ids, rig_sensors, rig_clamps))
    r = ridge_proto(ridge)
    if r is not None:
        req.ridge.CopyFrom(r)
    if reset_seed is not None:
        req.reset_seed = whole("reset_seed", reset_seed)
    if tau_s is not None:
        req.tau_s = float(tau_s)
    if load_n is not None:
        req.load_n = float(load_n)
    return req


def _clamp_pair(what: str, clamp: Any) -> Tuple[float, float]:
    """``(u_min, u_max)`` as floats; a clear error for anything that is not a pair."""
    try:
        lo, hi = clamp
        return float(lo), float(hi)
    except (TypeError, ValueError):
        raise InvalidArgument(f"{what} must be a pair (u_min_mpa, u_max_mpa), e.g. (0.0, 0.5); got {clamp!r}") from None


def rig_settings_proto(
    rig_ids: Seq[str],
    rig_sensors: Optional[Mapping[str, Union[str, Iterable[str]]]],
    rig_clamps: Optional[Mapping[str, Tuple[float, float]]],
) -> List[pb.RigSettings]:
    """One ``pamrc.v1.RigSettings`` per rig named by ``rig_sensors`` or ``rig_clamps``:
    the session's rigs in ``rig_ids`` order, then the others (which the server refuses,
    naming them). A rig's sensors may be one name (a ``str``)."""
    sensors_by = dict(rig_sensors or {})
    clamps_by = dict(rig_clamps or {})
    for what, by in (("rig_sensors", sensors_by), ("rig_clamps", clamps_by)):
        for rig in by:
            if not isinstance(rig, str) or not rig:
                raise InvalidArgument(f"{what}: a rig id is a non-empty string (e.g. 'sim-1'), got {rig!r}")
    named = list(sensors_by) + [r for r in clamps_by if r not in sensors_by]
    order = [r for r in rig_ids if r in named] + [r for r in named if r not in rig_ids]
    out = []
    for rig in order:
        msg = pb.RigSettings(rig_id=rig)
        if rig in sensors_by:
            names = sensors_by[rig]
            msg.sensors.extend([names] if isinstance(names, str) else [str(n) for n in names])
        if rig in clamps_by:
            msg.clamp_min_mpa, msg.clamp_max_mpa = _clamp_pair(f"rig_clamps[{rig!r}]", clamps_by[rig])
        out.append(msg)
    return out
