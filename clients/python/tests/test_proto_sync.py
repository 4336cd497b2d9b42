"""The committed protobuf modules (pamrc/v1/*_pb2.py, .pyi) match proto/ exactly.

They are committed so that a lab machine installs the agent with plain pip, without
grpcio-tools; this test regenerates them with the pinned grpcio-tools and compares bytes.
It needs the repository checkout (an editable install, as tests/run-all.sh does).
"""

import pytest

from pamrc import regen


def test_every_proto_has_a_committed_module_identical_to_a_fresh_generation():
    if not regen.PROTO_ROOT.is_dir():
        pytest.skip(f"{regen.PROTO_ROOT} not found: run from a repository checkout (pip install -e)")
    protos = regen.proto_files()
    assert any(p.name == "rig.proto" for p in protos), protos
    assert regen.stale() == [], "run `python -m pamrc.regen` and commit the result"


def test_a_changed_proto_is_detected_as_stale(tmp_path):
    if not regen.PROTO_ROOT.is_dir():
        pytest.skip(f"{regen.PROTO_ROOT} not found: run from a repository checkout (pip install -e)")
    src = regen.PROTO_ROOT / "pamrc" / "v1" / "rig.proto"
    changed = tmp_path / "pamrc" / "v1" / "rig.proto"
    changed.parent.mkdir(parents=True)
    changed.write_text(src.read_text().replace("uint64 epoch = 10;", "uint64 epoch = 10;\n  uint64 extra = 11;"))
    assert regen.stale(tmp_path) == ["pamrc/v1/rig_pb2.py", "pamrc/v1/rig_pb2.pyi"]
