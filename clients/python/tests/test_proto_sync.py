"""The committed protobuf modules (pamrc/v1/*_pb2.py, .pyi, *_pb2_grpc.py) match proto/
exactly.

They are committed so that a lab machine installs the package with plain pip, without
grpcio-tools; this test regenerates them with the pinned grpcio-tools and compares bytes.
"""

from pamrc import regen
from pamrc.api import SERVICES


def test_every_proto_has_a_committed_module_identical_to_a_fresh_generation():
    protos = regen.proto_files()
    names = {p.name for p in protos}
    assert {"rig.proto", "service.proto"} <= names, protos
    assert regen.stale() == [], "run `python -m pamrc.regen` and commit the result"


def test_grpc_stubs_are_generated_for_every_service():
    from pamrc.v1 import service_pb2, service_pb2_grpc

    declared = {s.full_name for s in service_pb2.DESCRIPTOR.services_by_name.values()}
    assert declared == set(SERVICES)
    for full in declared:
        name = full.rsplit(".", 1)[1]
        assert hasattr(service_pb2_grpc, f"{name}Stub"), name
        assert hasattr(service_pb2_grpc, f"{name}Servicer"), name
