"""A shared server: API keys (argument and ``PAMRC_API_KEY``), the typed errors
(``Unauthenticated``, ``PermissionDenied`` with the roles), the admin calls, visibility of
results, and TLS (``root_certificates`` and ``PAMRC_CA_CERT``, mutual TLS), against real
``pamrc serve`` processes with keys made by ``pamrc keys add``."""

from __future__ import annotations

import datetime
import subprocess
from pathlib import Path
from typing import Dict, Iterator, Tuple

import pytest
from util import STREAM_IDLE_S, TIMEOUT_S

import pamrc
from pamrc.local import LocalServer


def add_key(binary: Path, data: Path, name: str, role: str) -> str:
    """``pamrc keys add NAME --role ROLE --data-dir DATA``: the key it prints once."""
    out = subprocess.run(
        [str(binary), "keys", "add", name, "--role", role, "--data-dir", str(data)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    key = out.stdout.strip()
    assert key.startswith("pamrc_") and len(key) == 58, key
    return key


@pytest.fixture(scope="module")
def keyed(pamrc_bin: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Tuple[LocalServer, Dict[str, str]]]:
    """A server with two rigs and keys for an admin, an observer and two operators."""
    data = tmp_path_factory.mktemp("keyed")
    keys = {
        "root": add_key(pamrc_bin, data, "root", "admin"),
        "watcher": add_key(pamrc_bin, data, "watcher", "observer"),
        "lab-a": add_key(pamrc_bin, data, "lab-a", "operator"),
        "lab-b": add_key(pamrc_bin, data, "lab-b", "operator"),
    }
    srv = LocalServer(sim=2, binary=pamrc_bin, data_dir=data, startup_timeout_s=120.0)
    srv.start()
    yield srv, keys
    srv.stop()


def client(srv: LocalServer, key: str = "", **kw: object) -> pamrc.Client:
    return srv.client(api_key=key, timeout_s=TIMEOUT_S, **kw)  # type: ignore[arg-type]


def test_the_key_names_the_principal_from_the_argument_or_the_environment(keyed, monkeypatch):
    srv, keys = keyed
    with client(srv, keys["lab-a"], client_id="someone-else") as c:
        me = c.whoami()
        assert (me.principal, me.role, me.mode) == ("lab-a", pamrc.Role.OPERATOR, pamrc.AuthMode.KEYS)
        assert "write:sessions:edit" in me.scopes and me.key_id and not me.tls
    monkeypatch.setenv("PAMRC_API_KEY", keys["watcher"])
    with srv.client(timeout_s=TIMEOUT_S) as c:
        assert c.whoami().principal == "watcher"


def test_no_key_is_unauthenticated_and_says_how_to_get_one(keyed, monkeypatch):
    srv, _ = keyed
    monkeypatch.delenv("PAMRC_API_KEY", raising=False)
    with srv.client(timeout_s=TIMEOUT_S) as c:
        with pytest.raises(pamrc.Unauthenticated) as e:
            c.rigs()
        assert "pamrc keys add" in str(e.value) and "api_key" in str(e.value)
        assert c.health() == "SERVING", "health needs no key"
    with client(srv, "pamrc_00000000_" + "0" * 43) as c:
        with pytest.raises(pamrc.Unauthenticated, match="not known"):
            c.sessions()


def test_a_role_too_low_is_permission_denied_naming_both_roles(keyed):
    srv, keys = keyed
    with client(srv, keys["watcher"]) as c:
        assert len(c.rigs()) == 2, "observers read"
        with pytest.raises(pamrc.PermissionDenied) as e:
            c.acquire("sim-0")
        assert (e.value.needed_role, e.value.held_role) == ("operator", "observer")
        assert "needs role operator" in str(e.value) and "holds role observer" in str(e.value)
    with client(srv, keys["lab-a"]) as c:
        with pytest.raises(pamrc.PermissionDenied) as e:
            c.keys()
        assert (e.value.needed_role, e.value.held_role) == ("admin", "operator")


def test_another_operators_session_is_theirs_an_admin_takes_over_and_results_stay_private(keyed):
    srv, keys = keyed
    with client(srv, keys["lab-a"]) as a, client(srv, keys["lab-b"]) as b, client(srv, keys["root"]) as root:
        s = a.create_session("sim-0", record=True)
        assert s.info.owner == "lab-a"
        steps = s.steps(idle_timeout_s=STREAM_IDLE_S)
        s.washout(pamrc.Uniform(0.0, 0.5, seed=3), 800_000, wait=False)
        next(iter(steps))
        theirs = b.session(s.id)
        for attempt in (theirs.stop, lambda: theirs.set_load(150.0), lambda: theirs.put_readout("{not json")):
            with pytest.raises(pamrc.PermissionDenied) as e:
                attempt()
            assert e.value.needed_role == "" and "lab-a" in str(e.value)
        rec = s.refresh().recording_id
        assert rec not in [r.recording_id for r in b.recordings()]
        # To B it does not exist: the same answer as an unknown id (no existence leak).
        with pytest.raises(pamrc.NotFound) as e:
            b.recording(rec).info()
        unknown = rec[:-1] + ("y" if rec.endswith("x") else "x")
        with pytest.raises(pamrc.NotFound) as e_unknown:
            b.recording(unknown).info()
        assert str(e.value).replace(rec, "ID") == str(e_unknown.value).replace(unknown, "ID")
        info = s.recording().set_visibility("lab")
        assert (info.owner, info.visibility, info.path) == ("lab-a", pamrc.Visibility.LAB, "")
        assert b.recording(rec).info().owner == "lab-a"
        # The admin stops it: A's stream ends saying who and why.
        root.session(s.id).stop(reason="maintenance")
        with pytest.raises(pamrc.errors.Aborted) as e:
            for _ in steps:
                pass
        assert "root" in str(e.value) and "stopped" in str(e.value) and "maintenance" in str(e.value)
        root.session(s.id).delete()


def test_admins_make_and_revoke_keys_and_read_the_audit_log(keyed):
    srv, keys = keyed
    with client(srv, keys["root"]) as root:
        info, secret = root.create_key("lab-c", "observer", expires_in_s=3600)
        assert info.name == "lab-c" and info.role is pamrc.Role.OBSERVER and info.expires_unix_s > 0
        assert secret.startswith(f"pamrc_{info.id}_")
        with client(srv, secret) as c:
            assert c.whoami().principal == "lab-c"
            revoked = root.revoke_key("lab-c")
            assert [k.id for k in revoked] == [info.id]
            with pytest.raises(pamrc.Unauthenticated, match="revoked"):
                c.rigs()
        assert info.id in [k.id for k in root.keys()]
        log = root.audit(target=info.id)
        assert [e.method.rsplit("/", 1)[-1] for e in log] == ["CreateKey", "RevokeKey"]
        assert all(e.principal == "root" and e.code_name == "OK" for e in log)
        assert root.rpc_counts["/pamrc.v1.Admin/CreateKey"] == 1
        assert root.rpc_counts["/pamrc.v1.Admin/RevokeKey"] == 1


# ---------------------------------------------------------------------------------------
# TLS
# ---------------------------------------------------------------------------------------


def _certs(tmp: Path, prefix: str, eku: str) -> Tuple[Path, Path, Path]:
    """A CA and a certificate it signed for 127.0.0.1 / localhost: (ca, cert, key) files."""
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = datetime.datetime.now(datetime.timezone.utc)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"{prefix} test CA")])
    ca = (
        x509.CertificateBuilder()
        .subject_name(ca_name)
        .issuer_name(ca_name)
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(days=1))
        .not_valid_after(now + datetime.timedelta(days=1))
        .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
        .sign(ca_key, hashes.SHA256())
    )
    key = ec.generate_private_key(ec.SECP256R1())
    usage = ExtendedKeyUsageOID.SERVER_AUTH if eku == "server" else ExtendedKeyUsageOID.CLIENT_AUTH
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"{prefix} {eku}")]))
        .issuer_name(ca_name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(days=1))
        .not_valid_after(now + datetime.timedelta(days=1))
        .add_extension(
            x509.SubjectAlternativeName([x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
            critical=False,
        )
        .add_extension(x509.ExtendedKeyUsage([usage]), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    paths = (tmp / f"{prefix}-ca.pem", tmp / f"{prefix}-{eku}.pem", tmp / f"{prefix}-{eku}.key")
    paths[0].write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    paths[1].write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    paths[2].write_bytes(
        key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    )
    return paths


def test_tls_with_a_ca_file_and_the_failures_say_what_is_wrong(pamrc_bin, tmp_path, monkeypatch):
    ca, cert, key = _certs(tmp_path, "lab", "server")
    other_ca, _, _ = _certs(tmp_path, "other", "server")
    monkeypatch.delenv("PAMRC_CA_CERT", raising=False)
    with LocalServer(sim=1, binary=pamrc_bin, args=["--tls-cert", str(cert), "--tls-key", str(key)]) as srv:
        with srv.client(root_certificates=ca, timeout_s=TIMEOUT_S) as c:
            assert c.whoami().tls and len(c.rigs()) == 1
        with srv.client(root_certificates=ca.read_bytes(), timeout_s=TIMEOUT_S) as c:
            assert c.whoami().tls
        monkeypatch.setenv("PAMRC_CA_CERT", str(ca))
        with srv.client(timeout_s=TIMEOUT_S) as c:
            assert c.whoami().tls, "the CA from PAMRC_CA_CERT"
        monkeypatch.delenv("PAMRC_CA_CERT")
        with pamrc.Client(f"http://{srv.address}", timeout_s=TIMEOUT_S) as c:
            with pytest.raises(pamrc.Unavailable, match="requires TLS"):
                c.rigs()
        with srv.client(root_certificates=other_ca, timeout_s=TIMEOUT_S) as c:
            with pytest.raises(pamrc.Unavailable, match="not signed by the CA"):
                c.rigs()


def test_mutual_tls_refuses_a_client_without_a_certificate(pamrc_bin, tmp_path, monkeypatch):
    ca, cert, key = _certs(tmp_path, "lab", "server")
    client_ca, client_cert, client_key = _certs(tmp_path, "clients", "client")
    monkeypatch.delenv("PAMRC_CA_CERT", raising=False)
    args = ["--tls-cert", str(cert), "--tls-key", str(key), "--tls-client-ca", str(client_ca)]
    with LocalServer(sim=1, binary=pamrc_bin, args=args) as srv:
        with srv.client(root_certificates=ca, timeout_s=TIMEOUT_S) as c:
            with pytest.raises(pamrc.Unavailable):
                c.rigs()
        with srv.client(
            root_certificates=ca, private_key=client_key, certificate_chain=client_cert, timeout_s=TIMEOUT_S
        ) as c:
            assert c.whoami().tls
