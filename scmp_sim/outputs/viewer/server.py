"""A meshcat server that listens where it is told (127.0.0.1 by default), and a quiet client.

Why not ``meshcat.Visualizer()``: meshcat 0.3.2 starts its server with
``tornado.web.Application.listen(port)``, which binds the web server (HTTP + websocket) to
every interface (0.0.0.0 and ::), so anyone on the network could watch a flight; its client
also prints the URL on stdout. Here the server runs in a child process
(``python -m scmp_sim.outputs.viewer.server``) built on meshcat's own ``ZMQWebSocketBridge``, with the
web server bound to ``host`` (default 127.0.0.1) and the ZeroMQ command socket always bound to
127.0.0.1 (only this machine sends drawing commands). :class:`MeshcatServer` starts it and
gives a ``meshcat.Visualizer`` talking to it through :class:`QuietWindow` (no prints, a
receive timeout so a dead server raises instead of hanging the flight).
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import os
import selectors
import subprocess
import sys
import time
import warnings
import weakref
from dataclasses import dataclass

LOOPBACK = "127.0.0.1"


class ViewerError(RuntimeError):
    """The meshcat server could not be started or stopped answering (one line)."""


@dataclass(frozen=True)
class ServerInfo:
    """Where a started server listens: web_url (open it in a browser), zmq_url (commands),
    host / port of the web server, pid of the server process."""

    web_url: str
    zmq_url: str
    host: str
    port: int
    pid: int


def _bridge_class():
    """meshcat's bridge with the web server bound to ``listen_host`` (imported lazily: tornado
    and zmq are only needed when a view is asked for)."""
    from meshcat.servers.zmqserver import ZMQWebSocketBridge  # meshcat (tornado, zmq): heavy

    class BoundBridge(ZMQWebSocketBridge):
        listen_host = LOOPBACK

        def make_app(self):
            app = super().make_app()
            plain_listen = app.listen
            host = self.listen_host

            def listen(port, *args, **kwargs):          # meshcat calls app.listen(port)
                kwargs.setdefault("address", host)
                return plain_listen(port, *args, **kwargs)

            app.listen = listen
            return app

    return BoundBridge


def _url_host(host: str) -> str:
    """The host to put in a URL for a bind address ("0.0.0.0" / "::" / "" are reachable here
    as 127.0.0.1; IPv6 literals need brackets)."""
    if host in ("", "0.0.0.0", "::"):
        return LOOPBACK
    return f"[{host}]" if ":" in host else host


def serve(host: str = LOOPBACK, port: int | None = None) -> None:
    """Run a meshcat server in this process until killed (the child's main): print one JSON
    line {web_url, zmq_url, host, port, pid} on stdout, then silence stdout / stderr."""
    bridge_cls = _bridge_class()
    bridge_cls.listen_host = host
    bridge = bridge_cls(zmq_url=None, host=LOOPBACK, port=port)    # zmq on loopback always
    web_port = int(bridge.fileserver_port)
    web_url = f"http://{_url_host(host)}:{web_port}/static/"
    bridge.web_url = web_url
    sys.stdout.write(json.dumps({"web_url": web_url, "zmq_url": bridge.zmq_url, "host": host,
                                 "port": web_port, "pid": os.getpid()}) + "\n")
    sys.stdout.flush()
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    os.dup2(null, 2)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


class QuietWindow:
    """What ``meshcat.Visualizer(window=...)`` needs (send, get_scene, web_url, close) over a
    ZeroMQ REQ socket, without meshcat's prints; every reply is awaited at most ``timeout_s``
    seconds (a REQ socket that timed out is unusable: later calls raise ViewerError too)."""

    def __init__(self, zmq_url: str, web_url: str, timeout_s: float = 20.0) -> None:
        import zmq   # pyzmq: only when a view is asked for (see _bridge_class)

        self._zmq = zmq
        self.zmq_url = zmq_url
        self.web_url = web_url
        self.context = zmq.Context.instance()
        self.zmq_socket = self.context.socket(zmq.REQ)
        self.zmq_socket.setsockopt(zmq.LINGER, 0)
        self.zmq_socket.setsockopt(zmq.RCVTIMEO, int(timeout_s * 1000))
        self.zmq_socket.setsockopt(zmq.SNDTIMEO, int(timeout_s * 1000))
        self.zmq_socket.connect(zmq_url)
        self.broken = False

    def _roundtrip(self, frames: list[bytes]) -> bytes:
        if self.broken:
            raise ViewerError(f"the meshcat server at {self.zmq_url} stopped answering")
        try:
            self.zmq_socket.send_multipart(frames)
            return self.zmq_socket.recv()
        except self._zmq.ZMQError as e:
            self.broken = True
            raise ViewerError(f"the meshcat server at {self.zmq_url} does not answer: {e}") from None

    def send(self, command) -> None:
        import umsgpack   # meshcat's wire format: only when a view is asked for

        data = command.lower()
        self._roundtrip([data["type"].encode("utf-8"), data["path"].encode("utf-8"), umsgpack.packb(data)])

    def get_scene(self) -> str:
        """The server's scene as one self-contained HTML page (meshcat's static HTML)."""
        return self._roundtrip([b"get_scene"]).decode("utf-8")

    def close(self) -> None:
        self.zmq_socket.close(0)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pass
    if proc.stdout is not None:
        proc.stdout.close()


class MeshcatServer:
    """A meshcat server in a child process, listening on ``host`` (default 127.0.0.1; give
    "0.0.0.0" to opt in to every interface) and ``port`` (None: the first free one from 7000,
    meshcat's rule). ``.info``: where it listens; ``.visualizer()``: a meshcat.Visualizer on it.
    ``close()`` kills the process (also at interpreter exit / garbage collection)."""

    def __init__(self, host: str = LOOPBACK, port: int | None = None, start_timeout_s: float = 30.0) -> None:
        cmd = [sys.executable, "-m", "scmp_sim.outputs.viewer.server", "--host", str(host)]
        if port is not None:
            cmd += ["--port", str(int(port))]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        self._finalizer = weakref.finalize(self, _stop, self.proc)
        line = self._first_line(start_timeout_s)
        try:
            d = json.loads(line)
            self.info = ServerInfo(d["web_url"], d["zmq_url"], d["host"], int(d["port"]), int(d["pid"]))
        except (ValueError, KeyError) as e:
            self.close()
            raise ViewerError(f"the meshcat server said {line!r} ({e})") from None
        self._window: QuietWindow | None = None

    def _first_line(self, timeout_s: float) -> str:
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout_s
        buf = b""
        try:
            while b"\n" not in buf:
                left = deadline - time.monotonic()
                if left <= 0:
                    self.close()
                    raise ViewerError(f"the meshcat server did not start within {timeout_s:g} s")
                if sel.select(timeout=left):
                    chunk = os.read(self.proc.stdout.fileno(), 4096)
                    if not chunk:
                        code = self.proc.wait()
                        self.close()
                        raise ViewerError(f"the meshcat server exited with status {code} before listening "
                                          f"(port taken or host {self.proc.args[4]!r} not an address here?)")
                    buf += chunk
        finally:
            sel.close()
        return buf.split(b"\n", 1)[0].decode("utf-8", "replace")

    @property
    def web_url(self) -> str:
        return self.info.web_url

    def window(self) -> QuietWindow:
        if self._window is None:
            self._window = QuietWindow(self.info.zmq_url, self.info.web_url)
        return self._window

    def visualizer(self):
        """A ``meshcat.Visualizer`` drawing into this server (rooted at /meshcat)."""
        with warnings.catch_warnings():   # meshcat imports pyzmq's deprecated zmq.eventloop.ioloop
            warnings.simplefilter("ignore", DeprecationWarning)
            import meshcat   # heavy (tornado, zmq): only when a view is asked for

        return meshcat.Visualizer(window=self.window())

    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self) -> None:
        w = getattr(self, "_window", None)
        if w is not None:
            w.close()
            self._window = None
        self._finalizer()

    def __enter__(self) -> "MeshcatServer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="meshcat server bound to one address (default 127.0.0.1)")
    ap.add_argument("--host", default=LOOPBACK)
    ap.add_argument("--port", type=int, default=None)
    a = ap.parse_args(argv)
    serve(a.host, a.port)


if __name__ == "__main__":
    main()


def listening_sockets(pid: int) -> list[tuple[str, int]]:
    """(address, port) of every TCP socket process ``pid`` listens on (Linux: /proc), e.g. to
    check that a server binds to loopback only. IPv6 addresses are given in their full hex form
    with colons ("::" is "0000:...:0000")."""
    inodes = set()
    fd_dir = f"/proc/{int(pid)}/fd"
    for fd in os.listdir(fd_dir):
        try:
            target = os.readlink(os.path.join(fd_dir, fd))
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    for table, v6 in (("/proc/net/tcp", False), ("/proc/net/tcp6", True)):
        try:
            lines = open(table).read().splitlines()[1:]
        except OSError:
            continue
        for ln in lines:
            f = ln.split()
            if len(f) < 10 or f[3] != "0A" or f[9] not in inodes:     # 0A = LISTEN
                continue
            hexaddr, hexport = f[1].split(":")
            raw = bytes.fromhex(hexaddr)
            if v6:   # four little-endian 32-bit words
                raw = b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4))
                addr = str(ipaddress.IPv6Address(raw))
            else:
                addr = str(ipaddress.IPv4Address(raw[::-1]))
            out.append((addr, int(hexport, 16)))
    return out
