"""The committed protobuf modules (pamrc/v1/*_pb2.py, .pyi) match proto/ exactly.

They are committed so that a lab machine installs the agent with plain pip, without
grpcio-tools; this test regenerates them with the pinned grpcio-tools and compares bytes.
"""

from pamrc import regen


def test_every_proto_has_a_committed_module_identical_to_a_fresh_generation():
    protos = regen.proto_files()
    assert any(p.name == "rig.proto" for p in protos), protos
    assert regen.stale() == [], "run `python -m pamrc.regen` and commit the result"
