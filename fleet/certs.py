"""A fleet's certificates for TLS beyond loopback: its own CA, and a certificate per identity (fleet/security.py).

``fleet certs DIR --scenario S --router ship1=10.0.0.1 ...`` writes ``DIR/ca.pem`` (and ``ca.key``, which stays
with whoever makes certificates), and ``<identity>.pem`` with ``<identity>.key`` for the supervisor, the operator,
each vehicle of the scenario and each router named. The common name of a certificate is its identity, which the
routers' access-control policy matches; a router's certificate also names the addresses it listens on, which its
clients check. Keys are ECDSA P-256, certificates valid for ``days`` (365 by default).
"""

from __future__ import annotations

import datetime
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from fleet.security import ROUTER_PREFIX, SecurityError

CA = "ca"


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _alt_names(hosts: list[str]) -> list[x509.GeneralName]:
    out: list[x509.GeneralName] = []
    for host in hosts:
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            out.append(x509.DNSName(host))
    return out


def make_certs(folder: Path, names: list[str], router_hosts: dict[str, list[str]], days: int = 365) -> list[Path]:
    """A new CA in ``folder`` (or the one there already) and a key and certificate for each identity in ``names``
    and each router of ``router_hosts`` (identity ``router-<name>`` -> the addresses it is reached at). Returns the
    certificates written."""
    folder.mkdir(parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.UTC)
    ca_cert_path, ca_key_path = folder / f"{CA}.pem", folder / f"{CA}.key"
    if ca_cert_path.exists() and ca_key_path.exists():
        ca_key = serialization.load_pem_private_key(ca_key_path.read_bytes(), password=None)
        ca_cert = x509.load_pem_x509_certificate(ca_cert_path.read_bytes())
    else:
        ca_key = ec.generate_private_key(ec.SECP256R1())
        ca_cert = (x509.CertificateBuilder().subject_name(_name("auvfleet CA")).issuer_name(_name("auvfleet CA"))
                   .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
                   .not_valid_before(now - datetime.timedelta(minutes=5))
                   .not_valid_after(now + datetime.timedelta(days=days))
                   .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
                   .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                                content_commitment=False, key_encipherment=False,
                                                data_encipherment=False, key_agreement=False, encipher_only=False,
                                                decipher_only=False), critical=True)
                   .sign(ca_key, hashes.SHA256()))
        _write_key(ca_key_path, ca_key)
        ca_cert_path.write_bytes(ca_cert.public_bytes(serialization.Encoding.PEM))
    written = []
    wanted = [(n, []) for n in names] + [(ROUTER_PREFIX + r, hosts) for r, hosts in router_hosts.items()]
    for cn, hosts in wanted:
        key = ec.generate_private_key(ec.SECP256R1())
        builder = (x509.CertificateBuilder().subject_name(_name(cn)).issuer_name(ca_cert.subject)
                   .public_key(key.public_key()).serial_number(x509.random_serial_number())
                   .not_valid_before(now - datetime.timedelta(minutes=5))
                   .not_valid_after(now + datetime.timedelta(days=days))
                   .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                   .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH,
                                                         ExtendedKeyUsageOID.SERVER_AUTH]), critical=False))
        # every certificate names a host: a router's its addresses, a client's only itself (rustls wants one)
        # (a router's loopback too, for the clients on its own host)
        names = [*hosts, "127.0.0.1", "localhost"] if hosts else [cn]
        builder = builder.add_extension(x509.SubjectAlternativeName(_alt_names(names)), critical=False)
        cert = builder.sign(ca_key, hashes.SHA256())
        _write_key(folder / f"{cn}.key", key)
        path = folder / f"{cn}.pem"
        path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        written.append(path)
    return written


@dataclass(frozen=True)
class CertStore:
    """A folder that ``make_certs`` filled: the fleet's CA and the identities' keys and certificates."""

    folder: Path

    def check(self, name: str) -> tuple[Path, Path]:
        """(certificate, key) of identity ``name``; SecurityError naming the file that is missing."""
        cert, key = self.folder / f"{name}.pem", self.folder / f"{name}.key"
        for path in (self.folder / f"{CA}.pem", cert, key):
            if not path.is_file():
                raise SecurityError(f"{path}: missing (make the fleet's certificates with `fleet certs`)")
        return cert, key

    def routers(self) -> list[str]:
        """The router identities that have a certificate here."""
        return sorted(p.stem for p in self.folder.glob(f"{ROUTER_PREFIX}*.pem"))

    def client(self, name: str) -> dict:
        """The part of a client's configuration that makes it present ``name``'s certificate on TLS links."""
        cert, key = self.check(name)
        return {"transport": {"link": {"tls": {"root_ca_certificate": str(self.folder / f"{CA}.pem"),
                                                "connect_certificate": str(cert), "connect_private_key": str(key),
                                                "enable_mtls": True, "verify_name_on_connect": True}}}}

    def router(self, name: str) -> dict:
        """The part of a router's configuration for TLS links with client certificates required (mutual TLS); its
        own certificate serves both to listen and to connect to other routers."""
        cert, key = self.check(name)
        return {"transport": {"link": {"tls": {"root_ca_certificate": str(self.folder / f"{CA}.pem"),
                                                "listen_certificate": str(cert), "listen_private_key": str(key),
                                                "connect_certificate": str(cert), "connect_private_key": str(key),
                                                "enable_mtls": True, "verify_name_on_connect": True}}}}
