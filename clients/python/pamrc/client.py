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

:class:`Client` is a facade: the connection is a :class:`pamrc.transport.Transport`
(``client.transport``), and each service's calls live in their own module below this one
(:mod:`pamrc.rigs`, :mod:`pamrc.session`, :mod:`pamrc.readouts`,
:mod:`pamrc.analysis_service`, :mod:`pamrc.recording`, :mod:`pamrc.queue_api`,
:mod:`pamrc.bookings`, :mod:`pamrc.admin`); this module only wires them together.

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

from collections import Counter
from typing import TYPE_CHECKING, Any, Iterable, List, Optional, Tuple, Union
from typing import Sequence as Seq

import grpc
import numpy.typing as npt

from pamrc import admin, analysis_service, readouts
from pamrc._stream import Stream
from pamrc.analysis_service import MaxDelayLike
from pamrc.bookings import Bookings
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
    RigPool,
    RigState,
    Role,
    Samples,
    SessionChange,
    SessionInfo,
    Visibility,
    WhoAmI,
)
from pamrc.phases import Phase
from pamrc.queue_api import Queue
from pamrc.readouts import ReadoutLike
from pamrc.recording import Recording, list_recordings, set_recording_visibility
from pamrc.rigs import GRANT_TTL_RANGE_S, Grant, Rigs
from pamrc.session import (
    ProtocolRun,
    Session,
    create_session,
    get_session,
    list_sessions,
    run_protocol,
    watch_sessions,
)
from pamrc.settings import RigsLike, SessionSettings, rig_settings_proto, session_request, settings_of
from pamrc.transport import (
    API_KEY_ENV,
    CA_CERT_ENV,
    CLIENT_METADATA_KEY,
    DEFAULT_TARGET,
    DEFAULT_TIMEOUT_S,
    DEFAULT_WAIT_TIMEOUT_S,
    MAX_MESSAGE_BYTES,
    PemLike,
    Transport,
    default_client_id,
)

if TYPE_CHECKING:
    from typing_extensions import Unpack

    from pamrc.settings import SessionKwargs

__all__ = [
    "Client",
    "Grant",
    "DEFAULT_TARGET",
    "CLIENT_METADATA_KEY",
    "API_KEY_ENV",
    "CA_CERT_ENV",
    "DEFAULT_TIMEOUT_S",
    "DEFAULT_WAIT_TIMEOUT_S",
    "MAX_MESSAGE_BYTES",
    "GRANT_TTL_RANGE_S",
    "default_client_id",
    "session_request",
    "rig_settings_proto",
]


class Client:
    """A connection to ``pamrc serve``.

    Args:
        target: ``host:port`` of the server's gRPC endpoint; ``http://host:port`` (the
            Rust CLI's form) is the same. ``https://host:port`` connects over TLS
            (``pamrc serve --tls-cert``), checked against ``root_certificates`` or
            ``PAMRC_CA_CERT`` (or ``credentials``).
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

    The arguments are those of :class:`pamrc.transport.Transport`, the connection
    (:attr:`transport`). Use as a context manager, or call :meth:`close`.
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
        #: The connection: channel, stubs, metadata, deadlines, error mapping.
        self.transport = Transport(
            target,
            client_id=client_id,
            timeout_s=timeout_s,
            wait_timeout_s=wait_timeout_s,
            credentials=credentials,
            options=options,
            api_key=api_key,
            root_certificates=root_certificates,
            private_key=private_key,
            certificate_chain=certificate_chain,
        )
        self._rigs = Rigs(self.transport)
        #: The experiment queue (``pamrc.v1.Queue``): submit protocols, list, watch.
        self.queue = Queue(self.transport)
        #: Bookings of rigs and pools (``pamrc.v1.Bookings``): add, list, cancel, decide.
        self.bookings = Bookings(self.transport)

    # -- the connection ---------------------------------------------------------------

    @property
    def target(self) -> str:
        """The target as given."""
        return self.transport.target

    @property
    def tls(self) -> bool:
        """Whether the channel is TLS."""
        return self.transport.tls

    @property
    def client_id(self) -> str:
        """The caller's label (``x-pamrc-client``)."""
        return self.transport.client_id

    @property
    def timeout_s(self) -> float:
        """Default deadline of a unary call, s."""
        return self.transport.timeout_s

    @timeout_s.setter
    def timeout_s(self, value: float) -> None:
        self.transport.timeout_s = float(value)

    @property
    def wait_timeout_s(self) -> float:
        """Default deadline of a call that waits for phases to end, s."""
        return self.transport.wait_timeout_s

    @wait_timeout_s.setter
    def wait_timeout_s(self, value: float) -> None:
        self.transport.wait_timeout_s = float(value)

    @property
    def rpc_counts(self) -> Counter[str]:
        """How many times each RPC was called through this client, by full method name
        (``/pamrc.v1.Rigs/ListRigs``); for tests and diagnostics."""
        return self.transport.rpc_counts

    def close(self) -> None:
        """Closes the channel (idempotent); open streams end."""
        self.transport.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Client({self.target!r}, client_id={self.client_id!r})"

    def wait_ready(self, timeout_s: Optional[float] = None) -> None:
        """Blocks until the channel is connected (or raises
        :class:`pamrc.errors.Unavailable` after ``timeout_s``)."""
        self.transport.wait_ready(timeout_s)

    def health(self, service: str = "", *, timeout_s: Optional[float] = None) -> str:
        """The standard gRPC health status of ``service`` ("" = the server as a whole):
        ``"SERVING"``, ``"NOT_SERVING"``, ... (``grpc.health.v1.Health/Check``)."""
        return self.transport.health(service, timeout_s=timeout_s)

    # -- Rigs -------------------------------------------------------------------------

    def rigs(self, *, timeout_s: Optional[float] = None) -> List[RigState]:
        """Every rig the server sees, with live status (``Rigs.ListRigs``)."""
        return self._rigs.list(timeout_s=timeout_s)

    def rig(self, rig_id: str, *, timeout_s: Optional[float] = None) -> RigState:
        """One rig's state (from ``Rigs.ListRigs``); :class:`pamrc.errors.NotFound` if
        the server does not know it."""
        return self._rigs.get(rig_id, timeout_s=timeout_s)

    def pools(self, *, timeout_s: Optional[float] = None) -> List[RigPool]:
        """The server's pools of equivalent rigs (``pamrc serve --pool NAME=RIG,RIG``), with
        their members (online, compatible, or what excludes them) and how many are free
        (``Rigs.ListRigs``). ``pool:NAME`` in the rigs of :meth:`create_session`,
        :meth:`run_protocol` or ``client.queue.submit`` takes a free member."""
        return self._rigs.pools(timeout_s=timeout_s)

    def watch_rigs(
        self, *, idle_timeout_s: Optional[float] = None, timeout_s: Optional[float] = None
    ) -> Stream[RigChange]:
        """Rigs appearing, disappearing, changing hands: the current set first
        (:attr:`RigChangeKind.PRESENT`), then changes (``Rigs.WatchRigs``)."""
        return self._rigs.watch(idle_timeout_s=idle_timeout_s, timeout_s=timeout_s)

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
        return self._rigs.stream_samples(
            rig_ids, max_rate_hz=max_rate_hz, idle_timeout_s=idle_timeout_s, timeout_s=timeout_s
        )

    def set_load(self, rig_id: str, load_n: float, *, timeout_s: Optional[float] = None) -> int:
        """Sets a rig's external load ``load_n`` (N) from its next step (grant holder
        only); returns the step from which it applies (``Rigs.SetLoad``). On a rig of a
        session this is that rig's load alone (the session's other rigs keep theirs),
        from the session's next step, and the step returned is the session's; see also
        :meth:`pamrc.Session.set_load` and :meth:`pamrc.Session.set_rig_loads`."""
        return self._rigs.set_load(rig_id, load_n, timeout_s=timeout_s)

    def acquire(self, rig_id: str, *, ttl_s: Optional[float] = None, timeout_s: Optional[float] = None) -> Grant:
        """Takes the control grant of a rig for ``ttl_s`` (0.1 .. 600 s; ``None``: the
        server's default, 30 s) (``Rigs.AcquireRig``). :class:`pamrc.errors.PermissionDenied`
        if another client holds it; :class:`pamrc.errors.InvalidArgument` (a
        ``ValueError``) for a ``ttl_s`` out of range, before any call."""
        return self._rigs.acquire(rig_id, ttl_s=ttl_s, timeout_s=timeout_s)

    def renew(self, rig_id: str, ttl_s: Optional[float] = None, *, timeout_s: Optional[float] = None) -> Grant:
        """Extends this client's grant on a rig to ``ttl_s`` from now (0.1 .. 600 s;
        ``None``: the server's default, 30 s) (``Rigs.RenewRig``)."""
        return self._rigs.renew(rig_id, ttl_s, timeout_s=timeout_s)

    def release(self, rig_id: str, *, reason: str = "", timeout_s: Optional[float] = None) -> None:
        """Gives a rig's grant back (``Rigs.ReleaseRig``). An admin may release another
        principal's grant (a force-release): ``reason`` is shown to the rig's watchers."""
        self._rigs.release(rig_id, reason=reason, timeout_s=timeout_s)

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
        return self._rigs.reset(rig_id, seed, tau_s=tau_s, load_n=load_n, timeout_s=timeout_s)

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
        return self._rigs.step(rig_id, pressure_mpa, load_n=load_n, timeout_s=timeout_s)

    # -- Sessions ---------------------------------------------------------------------

    def create_session(
        self,
        rigs: Union[RigsLike, SessionSettings],
        *,
        timeout_s: Optional[float] = None,
        **settings: Unpack[SessionKwargs],
    ) -> Session:
        """Creates a session (a reservoir) on ``rigs``, in state order
        (``Sessions.CreateSession``).

        Args:
            rigs: a :class:`pamrc.SessionSettings` with everything, or the rig id, or ids
                (multi-PAM: their sensors side by side, one output each). An entry
                ``pool:NAME`` takes a free rig of pool NAME (:meth:`pools`;
                :class:`pamrc.errors.Unavailable` naming the pool when none is free);
                :attr:`pamrc.Session.rig_ids` names the rigs taken.
            settings: the other fields of :class:`pamrc.SessionSettings` as keywords
                (with a ``SessionSettings``, they replace its fields):

                - ``sensors``: sensors in the state (default: all four).
                - ``clamp``: Eq. 6 clamp ``(u_min, u_max)`` MPa (default ``(0, 0.5)``).
                - ``rig_sensors``: multi-PAM: sensors of single rigs' parts of the state,
                  by rig id (``{"sim-1": ["length"]}``; a rig left out, or given ``[]``,
                  uses ``sensors``). The state dimension is then L x the sum of the rigs'
                  sensor counts.
                - ``rig_clamps``: multi-PAM: Eq. 6 clamp ``(u_min, u_max)`` MPa of single
                  rigs' commands, by rig id (a rig left out uses ``clamp``).
                - ``ridge``: a lambda, a grid of lambdas (validated), or a
                  :class:`pamrc.Ridge`.
                - ``record``: record every step (then :meth:`pamrc.Session.recording`).
                - ``reset_seed``: reset the (simulated) rigs first, with this noise seed.
                - ``tau_s``: with the reset, the input interval tau (default: keep).
                - ``load_n``: with the reset, the initial load (default: keep).

        The rigs of ``rig_sensors`` and ``rig_clamps`` must be among ``rigs``, and the
        sensors and ranges valid for them: the server checks
        (:class:`pamrc.errors.InvalidArgument` naming the rig otherwise).
        :attr:`pamrc.SessionInfo.rig_settings` reports what every rig uses.

        A rig another principal booked for now (:attr:`bookings`) is refused
        (:class:`pamrc.errors.FailedPrecondition` naming the booking); a session still on
        a rig when another principal's booking of it begins is warned first
        (:attr:`pamrc.SessionInfo.notice`, :attr:`pamrc.StepEvent.notice`) and ended then
        (:class:`pamrc.errors.Aborted` on its streams).

        The session is deleted when its ``with`` block ends.
        """
        s = settings_of(rigs, settings, "create_session")
        return create_session(self.transport, s, rigs=self._rigs, timeout_s=timeout_s)

    def session(self, session_id: str, *, timeout_s: Optional[float] = None) -> Session:
        """A handle on an existing session (``Sessions.GetSession``)."""
        return Session(self.transport, get_session(self.transport, session_id, timeout_s=timeout_s), rigs=self._rigs)

    def sessions(self, *, timeout_s: Optional[float] = None) -> List[SessionInfo]:
        """Every session on the server (``Sessions.ListSessions``)."""
        return list_sessions(self.transport, timeout_s=timeout_s)

    def watch_sessions(
        self, *, idle_timeout_s: Optional[float] = None, timeout_s: Optional[float] = None
    ) -> Stream[SessionChange]:
        """Session state changes (``Sessions.WatchSessions``): the current sessions first
        (:attr:`SessionChangeKind.PRESENT`), then every creation, phase start and end, mode
        switch, stop, failure and deletion, each with the session after the change."""
        return watch_sessions(self.transport, idle_timeout_s=idle_timeout_s, timeout_s=timeout_s)

    def run_protocol(
        self,
        phases: Iterable[Phase],
        rigs: Union[RigsLike, SessionSettings],
        *,
        stream_steps: bool = False,
        include_state: bool = False,
        idle_timeout_s: Optional[float] = None,
        timeout_s: Optional[float] = None,
        **settings: Unpack[SessionKwargs],
    ) -> ProtocolRun:
        """Runs a whole protocol server-side on a new session with these settings (a
        :class:`pamrc.SessionSettings`, or rigs and the settings as keywords: see
        :meth:`create_session`), streaming progress, phase results and (with
        ``stream_steps``) every step (``Sessions.RunProtocol``). Iterate the returned
        :class:`pamrc.ProtocolRun`, or call its ``wait()``. The session stays on the
        server after the protocol; ``run.session`` is a handle on it."""
        return run_protocol(
            self.transport,
            phases,
            settings_of(rigs, settings, "run_protocol"),
            stream_steps=stream_steps,
            include_state=include_state,
            idle_timeout_s=idle_timeout_s,
            timeout_s=timeout_s,
            rigs=self._rigs,
        )

    # -- Analysis ---------------------------------------------------------------------

    def ipc(
        self,
        recording_id: Optional[str] = None,
        *,
        states: Optional[npt.ArrayLike] = None,
        input: Optional[npt.ArrayLike] = None,
        washout: int = 0,
        max_degree: int = 0,
        max_delay: MaxDelayLike = None,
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
        return analysis_service.ipc(
            self.transport,
            recording_id,
            states=states,
            input=input,
            washout=washout,
            max_degree=max_degree,
            max_delay=max_delay,
            surrogates=surrogates,
            distribution=distribution,
            input_range=input_range,
            threshold=threshold,
            seed=seed,
            timeout_s=timeout_s,
        )

    def bifurcation(
        self,
        recording_id: str,
        kind: Union[str, BifurcationKind] = "extrema",
        *,
        sensor: str = "",
        discard_steps: int = 0,
        last_steps: int = 0,
        switch_rule: str = "",
        trained_amplitude_mpa: float = 0.0,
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
            switch_rule: how the switch is read: ``"first_change"`` (default), or the
                paper's rule of an experiment of Fig. 7: ``"abrupt_change"`` (A),
                ``"frequency_interpolation"`` (B), ``"first_period_two"`` (C),
                ``"chaos_after_period_four"`` (D).
            trained_amplitude_mpa: ``"frequency_interpolation"``: the trained cycle's
                amplitude, MPa (a window sustains a cycle at half of it); 0: the first
                window's.
        """
        return analysis_service.bifurcation(
            self.transport,
            recording_id,
            kind,
            sensor=sensor,
            discard_steps=discard_steps,
            last_steps=last_steps,
            switch_rule=switch_rule,
            trained_amplitude_mpa=trained_amplitude_mpa,
            timeout_s=timeout_s,
        )

    # -- Readouts (by session id) -----------------------------------------------------

    def readout(self, session_id: str, version: Optional[int] = None, *, timeout_s: Optional[float] = None) -> Readout:
        """The readout of a session (``Readouts.GetReadout``): the current one, or a kept
        snapshot ``version`` (see :meth:`pamrc.Session.readout`)."""
        return readouts.get_readout(self.transport, session_id, version=version, timeout_s=timeout_s)

    def put_readout(self, session_id: str, readout: ReadoutLike, *, timeout_s: Optional[float] = None) -> Readout:
        """Sets a session's readout from a document of :meth:`readout` (a
        :class:`pamrc.Readout`, its JSON text, or the parsed dict)
        (``Readouts.PutReadout``)."""
        return readouts.put_readout(self.transport, session_id, readout, timeout_s=timeout_s)

    def set_readout_visibility(
        self, session_id: str, visibility: Union[str, Visibility], *, timeout_s: Optional[float] = None
    ) -> Visibility:
        """Shares a session's readout with the lab or makes it private again
        (``Readouts.SetReadoutVisibility``)."""
        return readouts.set_readout_visibility(self.transport, session_id, visibility, timeout_s=timeout_s)

    # -- Recordings -------------------------------------------------------------------

    def recordings(self, *, timeout_s: Optional[float] = None) -> List[RecordingInfo]:
        """Every recording on the server (``Recordings.ListRecordings``)."""
        return list_recordings(self.transport, timeout_s=timeout_s)

    def recording(self, recording_id: str) -> Recording:
        """A handle on a recording: ``.info()``, ``.to_pandas()``, ``.save(path)``; no call
        is made until one of them."""
        return Recording(self.transport, recording_id)

    def set_recording_visibility(
        self, recording_id: str, visibility: Union[str, Visibility], *, timeout_s: Optional[float] = None
    ) -> RecordingInfo:
        """Shares a recording with the lab (``"lab"``) or makes it private again
        (``"private"``); its owner or an admin (``Recordings.SetRecordingVisibility``)."""
        return set_recording_visibility(self.transport, recording_id, visibility, timeout_s=timeout_s)

    # -- access -----------------------------------------------------------------------

    def whoami(self, *, timeout_s: Optional[float] = None) -> WhoAmI:
        """Who this client is to the server: principal, role, scopes, the server's mode
        (``Admin.WhoAmI``). Shows :attr:`pamrc.WhoAmI.warning` if the server is insecure."""
        return admin.whoami(self.transport, timeout_s=timeout_s)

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
        return admin.create_key(self.transport, name, role, expires_in_s=expires_in_s, timeout_s=timeout_s)

    def keys(self, *, timeout_s: Optional[float] = None) -> List[KeyInfo]:
        """Every API key, never a secret (admin; ``Admin.ListKeys``)."""
        return admin.list_keys(self.transport, timeout_s=timeout_s)

    def revoke_key(self, key: str, *, timeout_s: Optional[float] = None) -> List[KeyInfo]:
        """Revokes the key with id ``key``, or every live key of the principal named ``key``
        (admin; ``Admin.RevokeKey``); their open streams end within a second."""
        return admin.revoke_key(self.transport, key, timeout_s=timeout_s)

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
        return admin.audit(
            self.transport,
            principal=principal,
            since_unix_s=since_unix_s,
            until_unix_s=until_unix_s,
            target=target,
            method=method,
            limit=limit,
            timeout_s=timeout_s,
        )
