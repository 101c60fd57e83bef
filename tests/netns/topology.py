"""A fleet's network in Linux network namespaces, made and removed by the tests: ships with a router each, vehicles
in namespaces of their own, each linked by a veth pair to its ship, the ships linked to each other.

    ship1 (supervisor, embedded router)  10.77.0.1 ---- 10.77.0.2  ship2 (router)
      10.77.1.1                                          10.77.2.1       10.77.3.1
         |                                                  |               |
      auv0 10.77.1.2                                   auv1 10.77.2.2   auv2 10.77.3.2

Namespaces need root (CAP_SYS_ADMIN) and the ``ip`` tool: ``available()`` says why not where they cannot be made.
"""

from __future__ import annotations

import os
import secrets
import shutil
import subprocess
from pathlib import Path

LINKS = (("ship1", "10.77.0.1", "ship2", "10.77.0.2"), ("ship1", "10.77.1.1", "auv0", "10.77.1.2"),
         ("ship2", "10.77.2.1", "auv1", "10.77.2.2"), ("ship2", "10.77.3.1", "auv2", "10.77.3.2"))
PORT = 7447
HOSTS = {"ship1": ["10.77.0.1", "10.77.1.1"], "ship2": ["10.77.0.2", "10.77.2.1", "10.77.3.1"]}
SHIP_OF = {"auv0": ("ship1", "10.77.1.1"), "auv1": ("ship2", "10.77.2.1"), "auv2": ("ship2", "10.77.3.1")}


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)


def available() -> str | None:
    """None if network namespaces can be made here, else why not."""
    if shutil.which("ip") is None:
        return "the ip tool (iproute2) is not installed"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"fleet-probe-{secrets.token_hex(3)}"
    made = _ip("netns", "add", probe)
    if made.returncode != 0:
        return f"ip netns add is not permitted here: {made.stderr.strip()}"
    _ip("netns", "del", probe)
    return None


class Topology:
    """The namespaces and links above, with a prefix of their own (tests may run beside other namespaces)."""

    def __init__(self) -> None:
        self.tag = secrets.token_hex(2)
        self.names: list[str] = []
        self.devices: dict[str, str] = {}  # by vehicle: its end of the link to its ship
        self.procs: list[subprocess.Popen] = []
        try:
            for ns in ("ship1", "ship2", "auv0", "auv1", "auv2"):
                self._run("netns", "add", self.ns(ns))
                self.names.append(self.ns(ns))
                self._run("-n", self.ns(ns), "link", "set", "lo", "up")
            for i, (a, a_ip, b, b_ip) in enumerate(LINKS):
                da, db = f"fl{self.tag}{i}a", f"fl{self.tag}{i}b"
                self._run("link", "add", da, "type", "veth", "peer", "name", db)
                for dev, ns, ip in ((da, a, a_ip), (db, b, b_ip)):
                    self._run("link", "set", dev, "netns", self.ns(ns))
                    self._run("-n", self.ns(ns), "addr", "add", f"{ip}/24", "dev", dev)
                    self._run("-n", self.ns(ns), "link", "set", dev, "up")
                if b.startswith("auv"):
                    self.devices[b] = db
        except BaseException:
            self.remove()
            raise

    def ns(self, name: str) -> str:
        return f"fleet-{self.tag}-{name}"

    def _run(self, *args: str) -> None:
        done = _ip(*args)
        if done.returncode != 0:
            raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")

    def start(self, ns: str, args: list[str], log: Path, env: dict[str, str]) -> subprocess.Popen:
        """A process in namespace ``ns``, its output in ``log``; ended by ``remove`` if still running."""
        out = open(log, "w")
        proc = subprocess.Popen(["ip", "netns", "exec", self.ns(ns), *args], stdout=out, stderr=subprocess.STDOUT,
                                env=env, text=True)
        out.close()
        self.procs.append(proc)
        return proc

    def set_link(self, vid: str, up: bool) -> None:
        """Cut (``up`` False) or restore vehicle ``vid``'s link to its ship."""
        self._run("-n", self.ns(vid), "link", "set", self.devices[vid], "up" if up else "down")

    def prefix(self) -> str:
        """``fleet run --vehicle-prefix``: each vehicle in its namespace."""
        return f"ip netns exec {self.ns('{id}')}"

    def remove(self) -> None:
        """End the processes started here and delete the namespaces (their links go with them)."""
        for proc in self.procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
        for ns in self.names:
            for pid in _ip("netns", "pids", ns).stdout.split():  # a vehicle a launcher left behind
                try:
                    os.kill(int(pid), 9)
                except (ProcessLookupError, ValueError):
                    pass
            _ip("netns", "del", ns)
        self.names = []
