"""The shipped example of the secure profile (deploy/zenoh/secure-*.json5) is what the code makes for case 1: Zenoh
reads it, its policy is fleet/security.py's, and its links want client certificates."""

from __future__ import annotations

import json

from fleet import resources
from fleet.security import acl
from fleet.session import file_config

CERTS = "/etc/auvfleet/certs"


def test_the_secure_router_example_is_the_policy_the_code_makes():
    conf = file_config(resources.zenoh_config("secure-router"))  # Zenoh reads it
    shipped = json.loads(conf.get_json("access_control"))
    made = acl("case1", ["auv0", "auv1", "auv2"], "auv0", routers=["router-ship1", "router-ship2"],
               subject="cert_common_names")
    shipped["subjects"] = [{k: v for k, v in s.items() if v is not None} for s in shipped["subjects"]]
    assert shipped == made
    tls = json.loads(conf.get_json("transport/link/tls"))
    assert tls["enable_mtls"] and tls["root_ca_certificate"] == f"{CERTS}/ca.pem"
    assert tls["listen_certificate"] == f"{CERTS}/router-ship2.pem"
    assert all(e.startswith("tls/") for e in json.loads(conf.get_json("listen/endpoints")))


def test_the_secure_client_example_presents_a_vehicles_certificate():
    conf = file_config(resources.zenoh_config("secure-client"))
    tls = json.loads(conf.get_json("transport/link/tls"))
    assert tls["enable_mtls"] and tls["connect_certificate"] == f"{CERTS}/vehicle-auv1.pem"
    assert json.loads(conf.get_json("connect/endpoints")) == ["tls/10.0.0.2:7447"]
