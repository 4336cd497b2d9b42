"""Which high-level method calls which RPC: every method of the eight pamrc services
(``proto/pamrc/v1/service.proto``, ``admin.proto``, ``queue.proto``, ``bookings.proto``)
and the standard health check, with the public Python callables that reach it.

``tests/test_api_coverage.py`` checks this table against the protobuf descriptors (no RPC
left out, every name resolves to a public callable) and, against a real server, that each
RPC is actually sent.
"""

from __future__ import annotations

from typing import Dict, List, Tuple

__all__ = ["RPC_API", "SERVICES", "ADMIN_SERVICES", "QUEUE_SERVICES", "BOOKINGS_SERVICES", "service_methods"]

#: The pamrc services of ``service.proto``.
SERVICES: Tuple[str, ...] = (
    "pamrc.v1.Rigs",
    "pamrc.v1.Sessions",
    "pamrc.v1.Readouts",
    "pamrc.v1.Analysis",
    "pamrc.v1.Recordings",
)
#: The pamrc services of ``admin.proto``.
ADMIN_SERVICES: Tuple[str, ...] = ("pamrc.v1.Admin",)
#: The pamrc services of ``queue.proto``.
QUEUE_SERVICES: Tuple[str, ...] = ("pamrc.v1.Queue",)
#: The pamrc services of ``bookings.proto``.
BOOKINGS_SERVICES: Tuple[str, ...] = ("pamrc.v1.Bookings",)

#: Full RPC name -> the public callables that send it (``Class.method``, classes of
#: package ``pamrc``).
RPC_API: Dict[str, Tuple[str, ...]] = {
    # Rigs
    "/pamrc.v1.Rigs/ListRigs": ("Client.rigs", "Client.rig", "Client.pools"),
    "/pamrc.v1.Rigs/WatchRigs": ("Client.watch_rigs",),
    "/pamrc.v1.Rigs/StreamSamples": ("Client.stream_samples",),
    "/pamrc.v1.Rigs/SetLoad": ("Client.set_load",),
    "/pamrc.v1.Rigs/AcquireRig": ("Client.acquire",),
    "/pamrc.v1.Rigs/RenewRig": ("Client.renew", "Grant.renew"),
    "/pamrc.v1.Rigs/ReleaseRig": ("Client.release", "Grant.release"),
    "/pamrc.v1.Rigs/ResetRig": ("Client.reset_rig",),
    "/pamrc.v1.Rigs/StepRig": ("Client.step_rig",),
    # Sessions
    "/pamrc.v1.Sessions/CreateSession": ("Client.create_session",),
    "/pamrc.v1.Sessions/GetSession": ("Client.session", "Session.refresh"),
    "/pamrc.v1.Sessions/ListSessions": ("Client.sessions",),
    "/pamrc.v1.Sessions/Run": (
        "Session.run",
        "Session.washout",
        "Session.collect",
        "Session.drive",
        "Session.close_loop",
        "Session.open_loop",
    ),
    "/pamrc.v1.Sessions/Train": ("Session.train",),
    "/pamrc.v1.Sessions/SetMode": ("Session.set_mode", "Session.close_loop", "Session.open_loop"),
    "/pamrc.v1.Sessions/SetSessionLoad": ("Session.set_load", "Session.schedule_load", "Session.set_rig_loads"),
    "/pamrc.v1.Sessions/StreamSteps": ("Session.steps",),
    "/pamrc.v1.Sessions/WatchSessions": ("Client.watch_sessions",),
    "/pamrc.v1.Sessions/RunProtocol": ("Client.run_protocol", "Session.run_protocol"),
    "/pamrc.v1.Sessions/StopSession": ("Session.stop",),
    "/pamrc.v1.Sessions/DeleteSession": ("Session.delete",),
    # Readouts
    "/pamrc.v1.Readouts/GetReadout": ("Client.readout", "Session.readout"),
    "/pamrc.v1.Readouts/PutReadout": ("Client.put_readout", "Session.put_readout"),
    "/pamrc.v1.Readouts/SetReadoutVisibility": ("Client.set_readout_visibility", "Session.set_readout_visibility"),
    # Analysis
    "/pamrc.v1.Analysis/ComputeIpc": ("Client.ipc", "Session.ipc", "Recording.ipc"),
    "/pamrc.v1.Analysis/Bifurcation": ("Client.bifurcation", "Session.bifurcation", "Recording.bifurcation"),
    # Recordings
    "/pamrc.v1.Recordings/ListRecordings": ("Client.recordings",),
    "/pamrc.v1.Recordings/DescribeRecording": ("Recording.info",),
    "/pamrc.v1.Recordings/DeleteRecording": ("Recording.delete",),
    "/pamrc.v1.Recordings/ExportRecording": (
        "Recording.chunks",
        "Recording.to_bytes",
        "Recording.save",
        "Recording.to_arrow",
        "Recording.to_pandas",
    ),
    "/pamrc.v1.Recordings/SetRecordingVisibility": ("Client.set_recording_visibility", "Recording.set_visibility"),
    # Admin
    "/pamrc.v1.Admin/WhoAmI": ("Client.whoami",),
    "/pamrc.v1.Admin/CreateKey": ("Client.create_key",),
    "/pamrc.v1.Admin/ListKeys": ("Client.keys",),
    "/pamrc.v1.Admin/RevokeKey": ("Client.revoke_key",),
    "/pamrc.v1.Admin/ListAudit": ("Client.audit",),
    # Queue
    "/pamrc.v1.Queue/Submit": ("Queue.submit",),
    "/pamrc.v1.Queue/List": ("Queue.list", "Queue.rigs"),
    "/pamrc.v1.Queue/Get": (
        "Queue.get",
        "QueueItem.refresh",
        "QueueItem.wait",
        "QueueItem.results",
        "QueueItem.recording",
    ),
    "/pamrc.v1.Queue/Cancel": ("Queue.cancel", "QueueItem.cancel"),
    "/pamrc.v1.Queue/Move": ("Queue.move",),
    "/pamrc.v1.Queue/Pause": ("Queue.pause",),
    "/pamrc.v1.Queue/Resume": ("Queue.resume",),
    "/pamrc.v1.Queue/Watch": ("Queue.watch",),
    # Bookings
    "/pamrc.v1.Bookings/AddBooking": ("Bookings.add",),
    "/pamrc.v1.Bookings/ListBookings": ("Bookings.list",),
    "/pamrc.v1.Bookings/CancelBooking": ("Bookings.cancel",),
    "/pamrc.v1.Bookings/DecideBooking": ("Bookings.approve", "Bookings.reject"),
    # Standard services
    "/grpc.health.v1.Health/Check": ("Client.health",),
}


def service_methods() -> List[str]:
    """Every RPC of the pamrc services, from the protobuf descriptors, as
    ``/package.Service/Method``."""
    from pamrc.v1 import admin_pb2, bookings_pb2, queue_pb2, service_pb2

    out = []
    for file in (service_pb2.DESCRIPTOR, admin_pb2.DESCRIPTOR, queue_pb2.DESCRIPTOR, bookings_pb2.DESCRIPTOR):
        for svc in file.services_by_name.values():
            for m in svc.methods:
                out.append(f"/{svc.full_name}/{m.name}")
    return out
