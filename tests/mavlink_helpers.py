"""Shared helpers of the MAVLink tests: a small boxes world (and the module-scoped ``world`` and
``cache`` fixtures a test module imports), free UDP ports, an endpoint in a thread, a cuttable UDP
relay (a link that can drop)."""

from __future__ import annotations

import socket
import threading
from pathlib import Path

import pytest

import scmp_sim.mavlink  # noqa: F401  (MAVLINK20=1 before pymavlink loads)
from scmp_sim.mavlink.link import free_port
from scmp_sim.mavlink.sitl import SitlConfig, SitlEndpoint
from scmp_sim.world.scenario import load_scenario

WORLD = """
name = "mavlink-test"
[source]
kind = "boxes"
[[source.boxes]]
min = [40.0, 40.0]
max = [60.0, 60.0]
height = 20.0
class = "medium"
[grid]
cell_size = 10.0
shape = [10, 10, 5]
origin = [0.0, 0.0]
start = [0, 0, 1]
goal = [9, 9, 1]
[mission]
cruise_speed = 5.0
"""


def make_world(tmp_path: Path):
    p = tmp_path / "mavlink-test.toml"
    p.write_text(WORLD)
    return load_scenario(p)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """A mesh cache directory shared by a test module's endpoints (a fixture: import it)."""
    return tmp_path_factory.mktemp("meshes")


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """The boxes world :data:`WORLD`, loaded once per test module (a fixture: import it)."""
    return make_world(tmp_path_factory.mktemp("world"))


def free_udp_port() -> int:
    """A free loopback UDP port (:func:`scmp_sim.mavlink.link.free_port`)."""
    return free_port()


def endpoint(scenario, cache, port: int, **cfg) -> SitlEndpoint:
    """A started endpoint sending to 127.0.0.1:port (control at 60 Hz: light on a 2-core CI)."""
    cfg.setdefault("video_port", None)
    return SitlEndpoint(scenario, SitlConfig(connect=f"udpout:127.0.0.1:{port}", **cfg), control_hz=60,
                        cache_dir=cache, resolution=(160, 120)).start()


class Relay:
    """UDP relay: the endpoint sends to ``vehicle_port`` here, forwarded to the client's
    ``client_port``; the client's replies go back to the endpoint. :meth:`cut` drops everything
    both ways (a link that goes dead), :meth:`close` ends it."""

    def __init__(self, client_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.client = ("127.0.0.1", client_port)
        self.vehicle_addr = None
        self.dead = False
        self.closed = False
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self) -> None:
        while not self.closed:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (socket.timeout, OSError):
                continue
            if self.dead:
                continue
            if addr == self.client:
                if self.vehicle_addr is not None:
                    self.sock.sendto(data, self.vehicle_addr)
            else:
                self.vehicle_addr = addr
                self.sock.sendto(data, self.client)

    def cut(self) -> None:
        self.dead = True

    def close(self) -> None:
        self.closed = True
        self.t.join(1.0)
        self.sock.close()
