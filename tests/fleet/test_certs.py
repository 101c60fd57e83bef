"""The fleet's certificates (fleet certs): TLS with client certificates on a real router on loopback, where the
common name of a certificate is the identity the access-control policy knows."""

from __future__ import annotations

import stat
import time

import pytest
import zenoh
from cryptography import x509

from fleet.certs import CertStore, make_certs
from fleet.cli import main
from fleet.security import SecurityError, acl, identities, router_identity
from fleet.session import client_config, free_loopback_endpoint, router_config
from tests.fleet.runs import CASE1

IDS = ["auv0", "auv1", "auv2"]
F = "fleet/case1"


def test_fleet_certs_writes_the_ca_and_one_certificate_per_identity(tmp_path):
    assert main(["certs", str(tmp_path), str(CASE1), "--router", "ship1=10.0.0.1,ship1.local"]) == 0
    names = {p.stem for p in tmp_path.glob("*.pem")}
    assert names == {"ca", "supervisor", "operator", "vehicle-auv0", "vehicle-auv1", "vehicle-auv2", "router-ship1"}
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in tmp_path.glob("*.key"))
    cert = x509.load_pem_x509_certificate((tmp_path / "router-ship1.pem").read_bytes())
    assert cert.subject.get_attributes_for_oid(x509.oid.NameOID.COMMON_NAME)[0].value == "router-ship1"
    names_on = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "ship1.local" in names_on.get_values_for_type(x509.DNSName)
    ca = (tmp_path / "ca.pem").read_bytes()
    assert main(["certs", str(tmp_path), str(CASE1), "--router", "ship2=10.0.0.2"]) == 0
    assert (tmp_path / "ca.pem").read_bytes() == ca  # a second call keeps the CA: ship1's certificate stays valid
    with pytest.raises(SecurityError, match="nobody.pem: missing"):
        CertStore(tmp_path).client("nobody")


def _quick(conf: zenoh.Config) -> zenoh.Config:
    conf.insert_json5("connect/timeout_ms", "2000")
    return conf


def test_tls_admits_the_fleets_certificates_alone_and_the_policy_knows_them_by_name(tmp_path):
    store = CertStore(tmp_path / "fleet")
    make_certs(store.folder, identities(IDS), {"ship1": ["127.0.0.1"]})
    make_certs(tmp_path / "other", identities(IDS), {})  # another CA's certificates, with the same names
    endpoint = free_loopback_endpoint().replace("tcp/", "tls/")
    extra = {**store.router(router_identity("ship1")),
             "access_control": acl("case1", IDS, "auv0", store.routers(), "cert_common_names")}
    heard: list[str] = []
    with zenoh.open(router_config(endpoint, extra)) as router:
        router.declare_subscriber(f"{F}/**", lambda s: heard.append(str(s.key_expr)))
        for stranger in (CertStore(tmp_path / "other").client("vehicle-auv1"), {}):
            with pytest.raises(zenoh.ZError, match="Unable to connect"):
                zenoh.open(_quick(client_config(endpoint, stranger)))
        with zenoh.open(_quick(client_config(endpoint, store.client("vehicle-auv1")))) as auv1:
            time.sleep(0.3)
            for key in (f"{F}/auv/auv1/tick", f"{F}/auv/auv2/tick", f"{F}/clock", f"{F}/formation"):
                auv1.put(key, b"x")
            time.sleep(0.5)
    assert heard == [f"{F}/auv/auv1/tick"]
