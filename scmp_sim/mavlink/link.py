"""Connection strings as the MAVLink ecosystem writes them, checked before anything opens.

Accepted (pymavlink / MAVProxy / QGroundControl style, and MAVSDK's ``scheme://`` form):

* ``udpin:HOST:PORT``  listen on HOST:PORT (``udpin:0.0.0.0:14550``: the ground station's
  classic port; the vehicle sends to it). ``udp:HOST:PORT`` means the same.
* ``udpout:HOST:PORT`` send to HOST:PORT (and listen on an ephemeral port for the replies).
* ``tcp:HOST:PORT``    connect to a TCP server (ArduPilot SITL's 5760); ``tcpin:HOST:PORT`` listen.
* a serial device with its baud rate: ``/dev/ttyUSB0:57600``, ``/dev/ttyACM0,115200``,
  ``serial:/dev/ttyUSB0:921600``, ``COM3:57600`` (needs pyserial).

:func:`parse_connection` turns one into a :class:`LinkSpec` or raises :class:`LinkError` with one
line; :func:`open_connection` opens it with pymavlink's ``mavutil`` (MAVLink 2, ardupilotmega
dialect, which includes common.xml); :func:`free_port` finds a free loopback port to meet on.
"""

from __future__ import annotations

import ipaddress
import os
import re
import socket
from dataclasses import dataclass

from pymavlink import mavutil

from ..vehicle import VehicleError

UDP_TCP_KINDS = ("udpin", "udpout", "tcp", "tcpin")
BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 921600, 1500000, 2000000, 3000000)


class LinkError(VehicleError):
    """A connection string or link that cannot be used (one line)."""


@dataclass(frozen=True)
class LinkSpec:
    """A parsed connection: kind in udpin | udpout | tcp | tcpin | serial; host/port for the
    network kinds, device/baud for serial."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    @property
    def url(self) -> str:
        """The pymavlink device string."""
        if self.kind == "serial":
            return self.device
        return f"{self.kind}:{self.host}:{self.port}"

    def __str__(self) -> str:
        return f"{self.device}:{self.baud}" if self.kind == "serial" else self.url


def _host_port(rest: str, text: str) -> tuple[str, int]:
    if rest.startswith("[") and "]:" in rest:             # [::1]:14550
        host, _, port_s = rest[1:].partition("]:")
    else:
        host, sep, port_s = rest.rpartition(":")
        if not sep:
            raise LinkError(f"connection {text!r}: expected HOST:PORT after the scheme")
    if not host:
        host = "0.0.0.0" if text.startswith(("udpin", "tcpin", "udp:")) else "127.0.0.1"
    if not re.fullmatch(r"[0-9]{1,5}", port_s) or not 0 <= int(port_s) <= 65535:
        raise LinkError(f"connection {text!r}: port {port_s!r} is not a number in 0..65535")
    if not re.fullmatch(r"[A-Za-z0-9.\-_:]+", host):
        raise LinkError(f"connection {text!r}: {host!r} is not a host name or address")
    return host, int(port_s)


def parse_connection(text: str) -> LinkSpec:
    """Parse a connection string (see the module docstring); raises :class:`LinkError`."""
    if not isinstance(text, str) or not text.strip():
        raise LinkError("empty connection string: give e.g. udpin:127.0.0.1:14550, tcp:127.0.0.1:5760 "
                        "or /dev/ttyUSB0:57600")
    s = text.strip()
    m = re.fullmatch(r"(udpin|udpout|udp|tcpin|tcp|serial)(://|:)(.*)", s)
    if m:
        scheme, rest = m.group(1), m.group(3)
        if scheme == "serial":
            return _serial(rest, text)
        host, port = _host_port(rest, text)
        kind = "udpin" if scheme == "udp" else scheme
        if kind in ("udpout", "tcp") and port == 0:
            raise LinkError(f"connection {text!r}: a destination needs a port other than 0")
        return LinkSpec(kind, host, port)
    if s.startswith("/dev/") or re.match(r"(?i)com[0-9]+", s):
        return _serial(s, text)
    raise LinkError(f"connection {text!r}: unknown form; use udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
                    "tcpin:HOST:PORT or a serial device with its baud, e.g. /dev/ttyUSB0:57600")


def _serial(rest: str, text: str) -> LinkSpec:
    m = re.fullmatch(r"(.+?)(?:[:,@]([0-9]+))?", rest)
    if not m or not m.group(1):
        raise LinkError(f"connection {text!r}: expected DEVICE:BAUD")
    dev, baud_s = m.group(1), m.group(2)
    if baud_s is None:
        raise LinkError(f"connection {text!r}: a serial link needs its baud rate, e.g. {dev}:57600")
    baud = int(baud_s)
    if baud not in BAUDS:
        raise LinkError(f"connection {text!r}: baud {baud} is not one of {', '.join(map(str, BAUDS))}")
    return LinkSpec("serial", device=dev, baud=baud)


def is_loopback(host: str) -> bool:
    """Whether ``host`` names this machine only (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A loopback port (127.0.0.1) nothing listens on now, UDP by default (``socket.SOCK_STREAM``:
    TCP): where a SITL endpoint and its ground station on one machine meet (the MAVLink bench,
    the tests). Free when asked; another process may take it before it is bound again."""
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def open_connection(spec: LinkSpec, source_system: int = 255, source_component: int = 190):
    """Open ``spec`` with pymavlink (robust parsing: garbage becomes bad-data messages, never an
    exception). Raises :class:`LinkError` for a port in use, an unknown host, a missing device,
    a refused TCP connection."""
    os.environ["MAVLINK20"] = "1"      # mavlink_connection picks the dialect again from it
    if spec.kind == "serial":
        try:
            import serial  # noqa: F401  (pyserial: optional, only serial links need it; pymavlink uses it)
        except ImportError:
            raise LinkError(f"serial link {spec}: pyserial is not installed (pip install pyserial)") from None
        if not os.path.exists(spec.device) and not re.match(r"(?i)com[0-9]+", spec.device):
            raise LinkError(f"serial link {spec}: no device {spec.device}")
    try:
        if spec.kind in ("udpout", "tcp"):
            socket.getaddrinfo(spec.host, spec.port)
        conn = mavutil.mavlink_connection(spec.url, baud=spec.baud or 115200, source_system=source_system,
                                          source_component=source_component, dialect="ardupilotmega",
                                          robust_parsing=True, autoreconnect=False, retries=0)
    except socket.gaierror as e:
        raise LinkError(f"link {spec}: unknown host {spec.host!r} ({e.strerror})") from None
    except OSError as e:
        raise LinkError(f"link {spec}: {e.strerror or e}") from None
    except Exception as e:  # pymavlink raises bare Exceptions for some failures
        raise LinkError(f"link {spec}: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    if conn.WIRE_PROTOCOL_VERSION != "2.0":
        conn.close()
        raise LinkError("pymavlink loaded its MAVLink 1 dialect: set MAVLINK20=1 before importing pymavlink")
    return conn
