"""Zenoh's mutual TLS passed through ``--zenoh CONFIG``: a peer without the fleet's certificate
cannot publish into the fleet (certificates made in the test)."""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import time
from pathlib import Path

import pytest

from fleetform.agent import ZenohLink, zenoh_config
from fleetform.mission._bus import REPORTS

from .conftest import envelope, raw_session

pytestmark = pytest.mark.agent
x509 = pytest.importorskip("cryptography.x509")


def _ca(name: str):  # type: ignore[no-untyped-def]
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    now = dt.datetime.now(dt.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=1))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                key_cert_sign=True,
                crl_sign=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .sign(key, hashes.SHA256())
    )
    return key, cert


def _leaf(folder: Path, file: str, ca_key, ca_cert, name: str = "fleet-robot") -> dict[str, str]:  # type: ignore[no-untyped-def]
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    now = dt.datetime.now(dt.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=1))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.SubjectAlternativeName(
                [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
            ),
            critical=False,
        )
        .add_extension(
            x509.ExtendedKeyUsage(
                [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
            ),
            critical=False,
        )
        .sign(ca_key, hashes.SHA256())
    )
    (folder / f"{file}_key.pem").write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )
    )
    (folder / f"{file}_cert.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return {"cert": str(folder / f"{file}_cert.pem"), "key": str(folder / f"{file}_key.pem")}


def _config_file(
    folder: Path, name: str, ca: Path, leaf: dict[str, str], **ends: list[str]
) -> Path:
    """The README's TLS example: mutual TLS, the fleet's CA, this robot's certificate."""
    config = {
        "mode": "peer",
        "listen": {"endpoints": ends.get("listen", [])},
        "connect": {"endpoints": ends.get("connect", [])},
        "scouting": {"multicast": {"enabled": False}, "delay": 0},
        "transport": {
            "link": {
                "tls": {
                    "root_ca_certificate": str(ca),
                    "listen_certificate": leaf["cert"],
                    "listen_private_key": leaf["key"],
                    "connect_certificate": leaf["cert"],
                    "connect_private_key": leaf["key"],
                    "enable_mtls": True,
                    "verify_name_on_connect": True,
                }
            }
        },
    }
    path = folder / f"{name}.json5"
    path.write_text(json.dumps(config, indent=2))
    return path


def test_a_peer_without_the_fleets_certificate_cannot_inject_a_report(tmp_path, links):
    from cryptography.hazmat.primitives import serialization

    from fleetform.sim._serve import free_port_block

    fleet_key, fleet_ca = _ca("fleet-ca")
    other_key, other_ca = _ca("intruder-ca")
    ca = tmp_path / "fleet_ca.pem"
    ca.write_bytes(fleet_ca.public_bytes(serialization.Encoding.PEM))
    robot0 = _leaf(tmp_path, "robot0", fleet_key, fleet_ca)
    robot1 = _leaf(tmp_path, "robot1", fleet_key, fleet_ca)
    intruder = _leaf(tmp_path, "intruder", other_key, other_ca)  # same name, another CA
    ep = f"tls/127.0.0.1:{free_port_block(1)}"

    a = ZenohLink(
        "tls", 0, 2, zenoh_config(_config_file(tmp_path, "a", ca, robot0, listen=[ep])), wait_s=10
    )
    links.append(a)
    b = ZenohLink(
        "tls", 1, 2, zenoh_config(_config_file(tmp_path, "b", ca, robot1, connect=[ep])), wait_s=10
    )
    links.append(b)
    assert not a.wait_for([1], 10.0), "the fleet's own robots connect over mutual TLS"
    for link in (a, b):
        link.clear(REPORTS)
    b.publish(REPORTS, 1, {"id": 1, "count": 0, "neighbors": []})
    assert [m.payload["count"] for m in a.receive(REPORTS, 0, expect={1: 1})] == [0]

    # The intruder trusts the fleet's CA but presents a certificate of its own CA.
    with raw_session(zenoh_config(_config_file(tmp_path, "c", ca, intruder, connect=[ep]))) as s:
        for _ in range(10):
            s.put(  # type: ignore[attr-defined]
                "fleetform/tls/reports/1",
                envelope(1, "reports", {"id": 1, "count": 9, "neighbors": []}),
            )
            time.sleep(0.1)
        a.wait(0.5)
    # Plain TCP to the TLS port gets nowhere either.
    with raw_session(zenoh_config(connect=[ep.replace("tls/", "tcp/")])) as s:
        s.put(  # type: ignore[attr-defined]
            "fleetform/tls/reports/1", envelope(1, "reports", {"id": 1, "count": 8})
        )
        a.wait(0.5)
    assert [m.payload["count"] for m in a.receive(REPORTS, 0)] == [0]
    assert a.alive() == {0, 1}


def test_access_control_lets_only_the_fleets_robots_publish_reports(tmp_path):
    """The README's access-control example: within the fleet's TLS, only certificates named
    ``fleet-robot`` may put on the fleet's keys; another name of the same authority may not."""
    import queue

    from cryptography.hazmat.primitives import serialization

    from fleetform.sim._serve import free_port_block

    key, ca_cert = _ca("fleet-ca")
    ca = tmp_path / "fleet_ca.pem"
    ca.write_bytes(ca_cert.public_bytes(serialization.Encoding.PEM))
    base = _leaf(tmp_path, "base", key, ca_cert, name="fleet-base")
    robot = _leaf(tmp_path, "robot", key, ca_cert)  # named fleet-robot
    guest = _leaf(tmp_path, "guest", key, ca_cert, name="fleet-guest")
    ep = f"tls/127.0.0.1:{free_port_block(1)}"
    listener = _config_file(tmp_path, "a", ca, base, listen=[ep])
    config = json.loads(listener.read_text())
    config["access_control"] = {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            {
                "id": "robots-put",
                "permission": "allow",
                "flows": ["ingress"],
                "messages": ["put"],
                "key_exprs": ["fleetform/acl/**"],
            },
            {
                "id": "announce",
                "permission": "allow",
                "flows": ["egress"],
                "messages": ["declare_subscriber"],
                "key_exprs": ["fleetform/acl/**"],
            },
        ],
        "subjects": [{"id": "robots", "cert_common_names": ["fleet-robot"]}, {"id": "anyone"}],
        "policies": [
            {"rules": ["robots-put"], "subjects": ["robots"]},
            {"rules": ["announce"], "subjects": ["anyone"]},
        ],
    }
    listener.write_text(json.dumps(config))
    got: queue.Queue[str] = queue.Queue()
    with raw_session(zenoh_config(listener)) as a:
        a.declare_subscriber(  # type: ignore[attr-defined]
            "fleetform/acl/**", lambda s: got.put(s.payload.to_bytes().decode())
        )
        for name, leaf in (("guest", guest), ("robot", robot)):
            with raw_session(
                zenoh_config(_config_file(tmp_path, name, ca, leaf, connect=[ep]))
            ) as s:
                deadline = time.monotonic() + (2.0 if name == "guest" else 10.0)
                while time.monotonic() < deadline and got.empty():
                    s.put(f"fleetform/acl/reports/{name}", name)  # type: ignore[attr-defined]
                    time.sleep(0.1)
            if name == "guest":
                assert got.empty(), "a certificate of the fleet under another name cannot put"
        assert got.get(timeout=1.0) == "robot"
