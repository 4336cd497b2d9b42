"""pamrc: Python side of the pamrc project (physical reservoir computing on pneumatic
artificial muscles).

The gRPC client of ``pamrc serve``::

    import pamrc

    with pamrc.Client("127.0.0.1:50051") as client:
        print([r.id for r in client.rigs()])

Modules, from the top of the client down (a module imports only modules below it;
``tests/test_layers.py`` checks it):

- :mod:`pamrc.reservoirpy`: ReservoirPy 0.4.2 interop (the ``reservoirpy`` extra):
  :class:`pamrc.reservoirpy.PamNode`, a pneumatic artificial muscle as a ReservoirPy node
  (``pam >> Ridge(ridge=1e-6)``), and pamrc's ridge convention in ReservoirPy terms.
- :mod:`pamrc.local`: :class:`LocalServer`, a ``pamrc serve`` child process.
- :mod:`pamrc.client`: :class:`Client`, a facade over the modules below (rigs, pools,
  grants, sessions, analysis, recordings, the queue, bookings, access).
- :mod:`pamrc.session`: :class:`Session`, :class:`ProtocolRun`, :class:`StepTable`.
- :mod:`pamrc.queue_api`: :class:`Queue` (``client.queue``), :class:`QueueItem`: the
  experiment queue (submit protocol files, wait for results, watch).
- :mod:`pamrc.bookings`: :class:`Bookings` (``client.bookings``), :class:`Booking`: rigs
  and pools reserved for a window.
- :mod:`pamrc.rigs`: the Rigs service: :class:`Grant`, the rig calls of ``Client``.
- :mod:`pamrc.recording`: :class:`Recording` (Parquet export, pandas).
- :mod:`pamrc.readouts`, :mod:`pamrc.analysis_service`, :mod:`pamrc.admin`: the Readouts,
  Analysis and Admin calls.
- :mod:`pamrc.transport`: :class:`Transport`, the connection: channel, stubs, unary and
  stream calls, deadlines, metadata and API key, error mapping.
- :mod:`pamrc.settings`: :class:`SessionSettings`, everything a session is created with.
- :mod:`pamrc.signals`: :class:`Sine`, :class:`Uniform`, :class:`Logistic`,
  :class:`Rossler`, :class:`Narma2`, :class:`Sequence`, :class:`Constant`.
- :mod:`pamrc.phases`: :class:`Phase`, :class:`LoadSchedule`, :class:`Target`,
  :class:`Ridge`, :class:`Online` (online readout learning: RLS, LMS, FORCE).
- :mod:`pamrc.models`: the answers as dataclasses, enums and numpy arrays.
- :mod:`pamrc.errors`: :class:`PamrcError` and one subclass per gRPC status code.
- :mod:`pamrc.analysis`: local extrema / bifurcation branches as the Rust side computes them.
- :mod:`pamrc.seeds`: the Rust side's seed derivation, to reproduce its runs.
- :mod:`pamrc.api`: which method reaches which RPC.
- :mod:`pamrc.rig_agent`: the hardware rig-agent template. A lab fills in two functions,
  ``set_pressure`` and ``read_sensors``, and its muscle speaks the zenoh rig protocol.
  Runs without hardware on a built-in fake plant.
- :mod:`pamrc.v1`: protobuf messages and gRPC stubs of ``proto/pamrc/v1`` (generated,
  checked against ``proto/`` by ``tests/test_proto_sync.py``).

Names are imported on first use, so ``python -m pamrc.rig_agent`` does not load the gRPC
client.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any, Dict, List

__version__ = "0.1.0"

# Public name -> module that defines it.
_EXPORTS: Dict[str, str] = {
    # client
    "Client": "pamrc.client",
    "Grant": "pamrc.rigs",
    "DEFAULT_TARGET": "pamrc.transport",
    "Transport": "pamrc.transport",
    "SessionSettings": "pamrc.settings",
    # the experiment queue
    "Queue": "pamrc.queue_api",
    "QueueItem": "pamrc.queue_api",
    "QueueItemState": "pamrc.queue_api",
    "QueueEvent": "pamrc.queue_api",
    "QueueRig": "pamrc.queue_api",
    "ProtocolFileError": "pamrc.queue_api",
    "load_protocol": "pamrc.queue_api",
    # bookings
    "Bookings": "pamrc.bookings",
    "Booking": "pamrc.bookings",
    "BookingList": "pamrc.bookings",
    "BookingRules": "pamrc.bookings",
    # sessions
    "Session": "pamrc.session",
    "ProtocolRun": "pamrc.session",
    "ProtocolResult": "pamrc.session",
    "StepTable": "pamrc.session",
    # streams
    "Stream": "pamrc._stream",
    # signals
    "Sine": "pamrc.signals",
    "Uniform": "pamrc.signals",
    "Logistic": "pamrc.signals",
    "Rossler": "pamrc.signals",
    "Narma2": "pamrc.signals",
    "Sequence": "pamrc.signals",
    "Constant": "pamrc.signals",
    "Signal": "pamrc.signals",
    # phases
    "Phase": "pamrc.phases",
    "LoadSchedule": "pamrc.phases",
    "Target": "pamrc.phases",
    "Ridge": "pamrc.phases",
    "Online": "pamrc.phases",
    # models
    "RigKind": "pamrc.models",
    "TimingMode": "pamrc.models",
    "RigChangeKind": "pamrc.models",
    "PhaseKind": "pamrc.models",
    "TargetKind": "pamrc.models",
    "OnlineLearnerKind": "pamrc.models",
    "OnlineIntercept": "pamrc.models",
    "SessionState": "pamrc.models",
    "SessionChangeKind": "pamrc.models",
    "SessionChange": "pamrc.models",
    "BifurcationKind": "pamrc.models",
    "RecordingStatus": "pamrc.models",
    "Sensor": "pamrc.models",
    "RigInfo": "pamrc.models",
    "RigState": "pamrc.models",
    "RigChange": "pamrc.models",
    "RigPool": "pamrc.models",
    "PoolMember": "pamrc.models",
    "Samples": "pamrc.models",
    "SessionInfo": "pamrc.models",
    "RigSettings": "pamrc.models",
    "TrainResult": "pamrc.models",
    "PhaseResult": "pamrc.models",
    "RunResult": "pamrc.models",
    "StepEvent": "pamrc.models",
    "Started": "pamrc.models",
    "Progress": "pamrc.models",
    "PhaseDone": "pamrc.models",
    "Finished": "pamrc.models",
    "Notice": "pamrc.models",
    "ProtocolEvent": "pamrc.models",
    "Readout": "pamrc.models",
    "IpcResult": "pamrc.models",
    "LoadBranch": "pamrc.models",
    "Bifurcation": "pamrc.models",
    "RecordingInfo": "pamrc.models",
    "Role": "pamrc.models",
    "AuthMode": "pamrc.models",
    "Visibility": "pamrc.models",
    "WhoAmI": "pamrc.models",
    "KeyInfo": "pamrc.models",
    "AuditEntry": "pamrc.models",
    # recordings
    "Recording": "pamrc.recording",
    # errors
    "PamrcError": "pamrc.errors",
    "Aborted": "pamrc.errors",
    "InvalidArgument": "pamrc.errors",
    "NotFound": "pamrc.errors",
    "FailedPrecondition": "pamrc.errors",
    "Unavailable": "pamrc.errors",
    "DeadlineExceeded": "pamrc.errors",
    "PermissionDenied": "pamrc.errors",
    "AlreadyExists": "pamrc.errors",
    "ResourceExhausted": "pamrc.errors",
    "Cancelled": "pamrc.errors",
    "Internal": "pamrc.errors",
    "Unimplemented": "pamrc.errors",
    "Unauthenticated": "pamrc.errors",
    "ProtocolError": "pamrc.errors",
    # local server
    "LocalServer": "pamrc.local",
    "find_pamrc_binary": "pamrc.local",
}

# Literal, so type checkers see the re-exports; tests check it equals sorted(_EXPORTS).
__all__ = [
    "Aborted",
    "AlreadyExists",
    "AuditEntry",
    "AuthMode",
    "Bifurcation",
    "BifurcationKind",
    "Booking",
    "BookingList",
    "BookingRules",
    "Bookings",
    "Cancelled",
    "Client",
    "Constant",
    "DEFAULT_TARGET",
    "DeadlineExceeded",
    "FailedPrecondition",
    "Finished",
    "Grant",
    "Internal",
    "InvalidArgument",
    "IpcResult",
    "KeyInfo",
    "LoadBranch",
    "LoadSchedule",
    "LocalServer",
    "Logistic",
    "Narma2",
    "NotFound",
    "Notice",
    "Online",
    "OnlineIntercept",
    "OnlineLearnerKind",
    "PamrcError",
    "PermissionDenied",
    "Phase",
    "PhaseDone",
    "PhaseKind",
    "PhaseResult",
    "PoolMember",
    "Progress",
    "ProtocolError",
    "ProtocolEvent",
    "ProtocolFileError",
    "ProtocolResult",
    "ProtocolRun",
    "Queue",
    "QueueEvent",
    "QueueItem",
    "QueueItemState",
    "QueueRig",
    "Readout",
    "Recording",
    "RecordingInfo",
    "RecordingStatus",
    "ResourceExhausted",
    "Ridge",
    "RigChange",
    "RigChangeKind",
    "RigInfo",
    "RigKind",
    "RigPool",
    "RigSettings",
    "RigState",
    "Role",
    "Rossler",
    "RunResult",
    "Samples",
    "Sensor",
    "Sequence",
    "Session",
    "SessionChange",
    "SessionChangeKind",
    "SessionInfo",
    "SessionSettings",
    "SessionState",
    "Signal",
    "Sine",
    "Started",
    "StepEvent",
    "StepTable",
    "Stream",
    "Target",
    "TargetKind",
    "TimingMode",
    "TrainResult",
    "Transport",
    "Unauthenticated",
    "Unavailable",
    "Uniform",
    "Unimplemented",
    "Visibility",
    "WhoAmI",
    "find_pamrc_binary",
    "load_protocol",
]

_SUBMODULES = frozenset(
    [
        "admin",
        "analysis",
        "analysis_service",
        "api",
        "bookings",
        "client",
        "errors",
        "local",
        "models",
        "phases",
        "queue_api",
        "readouts",
        "recording",
        "reservoirpy",
        "rigs",
        "seeds",
        "session",
        "settings",
        "signals",
        "transport",
    ]
)


def __getattr__(name: str) -> Any:
    if name in _SUBMODULES:
        return importlib.import_module(f"pamrc.{name}")
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'pamrc' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> List[str]:
    return sorted(list(globals()) + list(_EXPORTS))


if TYPE_CHECKING:
    from pamrc._stream import Stream
    from pamrc.bookings import Booking, BookingList, BookingRules, Bookings
    from pamrc.client import Client
    from pamrc.errors import (
        Aborted,
        AlreadyExists,
        Cancelled,
        DeadlineExceeded,
        FailedPrecondition,
        Internal,
        InvalidArgument,
        NotFound,
        PamrcError,
        PermissionDenied,
        ProtocolError,
        ResourceExhausted,
        Unauthenticated,
        Unavailable,
        Unimplemented,
    )
    from pamrc.local import LocalServer, find_pamrc_binary
    from pamrc.models import (
        AuditEntry,
        AuthMode,
        Bifurcation,
        BifurcationKind,
        Finished,
        IpcResult,
        KeyInfo,
        LoadBranch,
        Notice,
        OnlineIntercept,
        OnlineLearnerKind,
        PhaseDone,
        PhaseKind,
        PhaseResult,
        PoolMember,
        Progress,
        ProtocolEvent,
        Readout,
        RecordingInfo,
        RecordingStatus,
        RigChange,
        RigChangeKind,
        RigInfo,
        RigKind,
        RigPool,
        RigSettings,
        RigState,
        Role,
        RunResult,
        Samples,
        Sensor,
        SessionChange,
        SessionChangeKind,
        SessionInfo,
        SessionState,
        Started,
        StepEvent,
        TargetKind,
        TimingMode,
        TrainResult,
        Visibility,
        WhoAmI,
    )
    from pamrc.phases import LoadSchedule, Online, Phase, Ridge, Target
    from pamrc.queue_api import (
        ProtocolFileError,
        Queue,
        QueueEvent,
        QueueItem,
        QueueItemState,
        QueueRig,
        load_protocol,
    )
    from pamrc.recording import Recording
    from pamrc.rigs import Grant
    from pamrc.session import ProtocolResult, ProtocolRun, Session, StepTable
    from pamrc.settings import SessionSettings
    from pamrc.signals import Constant, Logistic, Narma2, Rossler, Sequence, Signal, Sine, Uniform
    from pamrc.transport import DEFAULT_TARGET, Transport
