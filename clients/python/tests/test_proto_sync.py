"""The committed protobuf modules (pamrc/v1/*_pb2.py, .pyi, *_pb2_grpc.py) match proto/
exactly.

They are committed so that a lab machine installs the package with plain pip, without
grpcio-tools; this test regenerates them with the pinned grpcio-tools and compares bytes.
It needs the repository checkout (an editable install, as tests/run-all.sh does).
"""

import shutil

import pytest

from pamrc import regen
from pamrc.api import SERVICES


def test_every_proto_has_a_committed_module_identical_to_a_fresh_generation():
    if not regen.PROTO_ROOT.is_dir():
        pytest.skip(f"{regen.PROTO_ROOT} not found: run from a repository checkout (pip install -e)")
    protos = regen.proto_files()
    names = {p.name for p in protos}
    assert {"rig.proto", "service.proto"} <= names, protos
    assert regen.stale() == [], "run `python -m pamrc.regen` and commit the result"


def test_a_changed_proto_is_detected_as_stale(tmp_path):
    if not regen.PROTO_ROOT.is_dir():
        pytest.skip(f"{regen.PROTO_ROOT} not found: run from a repository checkout (pip install -e)")
    shutil.copytree(regen.PROTO_ROOT, tmp_path, dirs_exist_ok=True)
    changed = tmp_path / "pamrc" / "v1" / "rig.proto"
    # A field number far above StepSamples' own (11 and 12 are slack and joint now).
    text = changed.read_text()
    assert "uint64 epoch = 10;" in text and "= 999;" not in text
    changed.write_text(text.replace("uint64 epoch = 10;", "uint64 epoch = 10;\n  uint64 extra = 999;"))
    assert regen.stale(tmp_path) == ["pamrc/v1/rig_pb2.py", "pamrc/v1/rig_pb2.pyi"]


def test_a_removed_proto_leaves_its_committed_modules_stale(tmp_path):
    if not regen.PROTO_ROOT.is_dir():
        pytest.skip(f"{regen.PROTO_ROOT} not found: run from a repository checkout (pip install -e)")
    shutil.copytree(regen.PROTO_ROOT, tmp_path, dirs_exist_ok=True)
    # admin.proto: no other proto imports it (queue.proto imports service.proto, so removing
    # that one would only make protoc fail).
    (tmp_path / "pamrc" / "v1" / "admin.proto").unlink()
    assert regen.stale(tmp_path) == [
        "pamrc/v1/admin_pb2.py",
        "pamrc/v1/admin_pb2.pyi",
        "pamrc/v1/admin_pb2_grpc.py",
    ]


def test_grpc_stubs_are_generated_for_every_service():
    from pamrc.v1 import service_pb2, service_pb2_grpc

    declared = {s.full_name for s in service_pb2.DESCRIPTOR.services_by_name.values()}
    assert declared == set(SERVICES)
    for full in declared:
        name = full.rsplit(".", 1)[1]
        assert hasattr(service_pb2_grpc, f"{name}Stub"), name
        assert hasattr(service_pb2_grpc, f"{name}Servicer"), name
