"""Protobuf messages of package ``pamrc.v1`` (generated from ``proto/pamrc/v1/*.proto`` by
grpcio-tools; regenerate with ``python -m pamrc.regen`` -- see the README)."""
