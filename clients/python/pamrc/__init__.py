"""pamrc: Python side of the pamrc project (physical reservoir computing on pneumatic
artificial muscles).

Modules:

- :mod:`pamrc.rig_agent`: the hardware rig-agent template. A lab fills in two functions,
  ``set_pressure`` and ``read_sensors``, and its muscle speaks the zenoh rig protocol.
  Runs without hardware on a built-in fake plant.
- :mod:`pamrc.v1`: protobuf messages of ``proto/pamrc/v1`` (generated, checked against
  ``proto/`` by ``tests/test_proto_sync.py``).
"""

__version__ = "0.1.0"
