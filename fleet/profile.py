"""The security profile of a run: what its router requires, and what each identity presents to it.

Three profiles (fleet/security.py has the identities and the policy):

    password   every endpoint on loopback: a user name and a password made for the run, in ``OUT/credentials/``
    tls        an endpoint beyond loopback: TLS with client certificates from the fleet's CA (``fleet certs``)
    insecure   no authentication and no access control, chosen explicitly (``--insecure``), and so recorded

A profile gives the router's configuration parts (``router_extra``), each identity's client parts (``client``)
and the command-line arguments that hand an identity to a process started as ``fleet vehicle`` (``args``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from fleet.security import (
    SUPERVISOR,
    SecurityError,
    acl,
    identities,
    is_loopback,
    load_credentials,
    new_credentials,
    router_usrpwd,
    write_credentials,
)

Kind = Literal["password", "tls", "insecure"]


@dataclass
class Profile:
    kind: Kind
    router_extra: dict = field(default_factory=dict)
    credentials_dir: Path | None = None  # password: the run's credentials folder
    certs_dir: Path | None = None  # tls: the fleet's certificates
    router_name: str | None = None  # tls: the identity of the router this process hosts

    def client(self, name: str) -> dict:
        """The client configuration parts for identity ``name`` (nothing for the insecure profile)."""
        if self.kind == "password":
            return load_credentials(self.credentials_dir / f"{name}.json").client()
        if self.kind == "tls":
            from fleet.certs import CertStore

            return CertStore(self.certs_dir).client(name)
        return {}

    def args(self, name: str) -> list[str]:
        """``fleet vehicle`` arguments that make a process connect as identity ``name``."""
        if self.kind == "password":
            return ["--credentials", str(self.credentials_dir / f"{name}.json")]
        if self.kind == "tls":
            return ["--certs", str(self.certs_dir)]
        return ["--insecure"]

    def summary(self) -> dict:
        """What a run's summary records of its profile."""
        out: dict = {"profile": self.kind, "authentication": {"password": "user and password", "tls":
                     "TLS client certificates", "insecure": "none"}[self.kind],
                     "access_control": self.kind != "insecure"}
        if self.credentials_dir is not None:
            out["credentials"] = str(self.credentials_dir)
        if self.certs_dir is not None:
            out["certs"] = str(self.certs_dir)
        return out


def run_profile(vehicle_ids: list[str], leader: str, fleet: str, endpoints: list[str], credentials_dir: Path,
                insecure: bool = False, certs_dir: Path | None = None, router_name: str | None = None) -> Profile:
    """The profile of a run whose router listens (or whose supervisor connects) at ``endpoints``: password on
    loopback (fresh credentials written to ``credentials_dir``), TLS with client certificates when ``certs_dir``
    is given or any endpoint is beyond loopback (then it must be given, and every endpoint beyond loopback must be
    ``tls/``), or insecure when chosen. SecurityError says what is missing."""
    if insecure:
        return Profile("insecure")
    beyond = [e for e in endpoints if not is_loopback(e)]
    if certs_dir is None:
        if beyond:
            raise SecurityError(f"{', '.join(beyond)}: an endpoint beyond loopback needs TLS with client "
                                "certificates: make the fleet's with `fleet certs`, give --certs DIR and tls/ "
                                "endpoints (or choose --insecure)")
        creds = new_credentials(identities(vehicle_ids))
        dictionary = write_credentials(credentials_dir, creds)
        extra = router_usrpwd(dictionary, creds[SUPERVISOR])
        extra["access_control"] = acl(fleet, vehicle_ids, leader)
        return Profile("password", extra, credentials_dir=credentials_dir)
    from fleet.certs import CertStore

    plain = [e for e in endpoints if not e.startswith("tls/")]
    if plain:
        raise SecurityError(f"{', '.join(plain)}: with --certs every endpoint is tls/ (client certificates are "
                            "checked on TLS links only)")
    store = CertStore(Path(certs_dir))
    extra: dict = {}
    if router_name is not None:
        extra = store.router(router_name)
    extra["access_control"] = acl(fleet, vehicle_ids, leader, routers=store.routers(), subject="cert_common_names")
    return Profile("tls", extra, certs_dir=Path(certs_dir), router_name=router_name)


def client_parts(credentials: Path | None, certs: Path | None, name: str, insecure: bool) -> dict:
    """A command's client configuration parts from its options: ``--credentials FILE`` (password), ``--certs DIR``
    (TLS, as identity ``name``) or ``--insecure``; SecurityError when none or more than one is given."""
    given = [o for o, v in (("--credentials", credentials), ("--certs", certs), ("--insecure", insecure)) if v]
    if len(given) != 1:
        raise SecurityError("give one of --credentials FILE (a run's OUT/credentials/<identity>.json), --certs DIR "
                            f"(the fleet's certificates) or --insecure; got {', '.join(given) or 'none'}")
    if credentials is not None:
        return load_credentials(credentials).client()
    if certs is not None:
        from fleet.certs import CertStore

        return CertStore(Path(certs)).client(name)
    return {}

