"""The Admin service over a :class:`pamrc.transport.Transport`: who the caller is, API
keys and the audit log. :class:`pamrc.Client` offers these calls as ``whoami()``,
``create_key(...)``, ``keys()``, ``revoke_key(...)`` and ``audit(...)``."""

from __future__ import annotations

from typing import List, Optional, Tuple, Union

from pamrc._check import whole, within
from pamrc.models import AuditEntry, KeyInfo, Role, WhoAmI
from pamrc.transport import Transport
from pamrc.v1 import admin_pb2 as apb

__all__ = ["whoami", "create_key", "list_keys", "revoke_key", "audit"]


def _role(r: Union[str, Role]) -> Role:
    if isinstance(r, str):
        try:
            return Role[r.upper()]
        except KeyError:
            raise ValueError(f"role must be 'observer', 'operator' or 'admin', got {r!r}") from None
    return Role(r)


def whoami(transport: Transport, *, timeout_s: Optional[float] = None) -> WhoAmI:
    """Who the caller is to the server (``Admin.WhoAmI``)."""
    return WhoAmI.from_proto(transport.unary("Admin", "WhoAmI", apb.WhoAmIRequest(), timeout_s=timeout_s))


def create_key(
    transport: Transport,
    name: str,
    role: Union[str, Role],
    *,
    expires_in_s: Optional[float] = None,
    timeout_s: Optional[float] = None,
) -> Tuple[KeyInfo, str]:
    """Creates an API key for principal ``name``: its info and the secret
    (``Admin.CreateKey``)."""
    r = _role(role)
    expires = 0 if expires_in_s is None else max(1, int(round(within("expires_in_s", expires_in_s, 1, 1e11, "s"))))
    req = apb.CreateKeyRequest(name=name, role=f"ROLE_{r.name}", expires_in_s=expires)
    resp = transport.unary("Admin", "CreateKey", req, timeout_s=timeout_s)
    return KeyInfo.from_proto(resp.key), resp.secret


def list_keys(transport: Transport, *, timeout_s: Optional[float] = None) -> List[KeyInfo]:
    """Every API key, never a secret (``Admin.ListKeys``)."""
    resp = transport.unary("Admin", "ListKeys", apb.ListKeysRequest(), timeout_s=timeout_s)
    return [KeyInfo.from_proto(k) for k in resp.keys]


def revoke_key(transport: Transport, key: str, *, timeout_s: Optional[float] = None) -> List[KeyInfo]:
    """Revokes a key by id, or every live key of a principal (``Admin.RevokeKey``)."""
    resp = transport.unary("Admin", "RevokeKey", apb.RevokeKeyRequest(key=key), timeout_s=timeout_s)
    return [KeyInfo.from_proto(k) for k in resp.revoked]


def audit(
    transport: Transport,
    *,
    principal: str = "",
    since_unix_s: float = 0.0,
    until_unix_s: float = 0.0,
    target: str = "",
    method: str = "",
    limit: int = 0,
    timeout_s: Optional[float] = None,
) -> List[AuditEntry]:
    """The audit log, oldest first, filtered (``Admin.ListAudit``)."""
    req = apb.ListAuditRequest(
        principal=principal,
        since_unix_s=float(since_unix_s),
        until_unix_s=float(until_unix_s),
        target=target,
        method=method,
        limit=whole("limit", limit, 0, 10_000),
    )
    resp = transport.unary("Admin", "ListAudit", req, timeout_s=timeout_s)
    return [AuditEntry.from_proto(e) for e in resp.entries]
