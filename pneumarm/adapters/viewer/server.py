"""A meshcat server owned by this process: loopback only, drained, stopped on exit, with timeouts.

meshcat 0.3.2's own ``Visualizer()`` starts its server with stdout and stderr piped to nobody (it
blocks after some hundreds of browser connections), binds its HTTP server to every interface,
cannot be closed (``Visualizer.close()`` raises), and waits forever for a server that is gone.
:class:`MeshcatSession` starts the server in ``_bridge.py`` instead, talks to it over ZMQ with
send/receive timeouts, and stops it on :meth:`MeshcatSession.close`, at interpreter exit, on
SIGTERM/SIGHUP, and (from the server's side) when this process dies.
"""

from __future__ import annotations

import atexit
import base64
import contextlib
import os
import re
import select
import signal
import subprocess
import sys
import threading
import time
import warnings
import weakref
import webbrowser
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

with warnings.catch_warnings():
    # meshcat imports zmq.eventloop.ioloop, deprecated since pyzmq 17.
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
    import meshcat.animation as meshcat_animation
    import meshcat.geometry as meshcat_geometry
    import umsgpack
    import zmq

__all__ = ["MeshcatSession", "ViewerError", "decode_static_html", "meshcat_animation", "meshcat_geometry"]

_BRIDGE_SCRIPT = Path(__file__).with_name("_bridge.py")
_STOP_WAIT_S = 3.0


class ViewerError(RuntimeError):
    """The meshcat server is missing, dead, or did not answer in time."""


def _plain(value: Any) -> Any:
    """``value`` with NumPy scalars as Python scalars (msgpack rejects ``np.float32``)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


_PROCESS_SIGNALS = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}


@contextlib.contextmanager
def _process_signals_blocked() -> Iterator[None]:
    """Block SIGINT/SIGTERM/SIGHUP in this thread while native threads are started.

    Threads inherit the signal mask of their creator. libzmq's I/O threads would otherwise be
    eligible to receive Ctrl-C or SIGTERM; Python then only notes the signal and the main thread
    runs its handler after its current blocking call (e.g. a long ``time.sleep``) returns.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, _PROCESS_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


class _Window:
    """What ``meshcat.Visualizer`` talks to: one ZMQ REQ socket with timeouts."""

    def __init__(self, session: MeshcatSession, zmq_url: str, timeout_s: float) -> None:
        self.session = session
        self.zmq_url = zmq_url
        self.web_url = ""
        self.timeout_ms = max(1, round(timeout_s * 1000.0))
        self.context = zmq.Context.instance()
        self.zmq_socket: zmq.Socket | None = None
        self.connect_zmq()

    def connect_zmq(self) -> None:
        if self.zmq_socket is not None:
            self.zmq_socket.close(linger=0)
        with _process_signals_blocked():  # libzmq starts its I/O threads with the first socket
            socket = self.context.socket(zmq.REQ)
        socket.setsockopt(zmq.LINGER, 0)
        socket.setsockopt(zmq.RCVTIMEO, self.timeout_ms)
        socket.setsockopt(zmq.SNDTIMEO, self.timeout_ms)
        socket.connect(self.zmq_url)
        self.zmq_socket = socket

    def request(self, frames: list[bytes]) -> bytes:
        if self.zmq_socket is None:
            raise ViewerError("the meshcat session is closed")
        self.session.check_server()
        try:
            self.zmq_socket.send_multipart(frames)
            return self.zmq_socket.recv()
        except zmq.Again:
            # A REQ socket that missed its reply cannot send again: start a fresh one.
            self.connect_zmq()
            self.session.check_server()
            raise ViewerError(
                f"the meshcat server at {self.zmq_url} did not answer within "
                f"{self.timeout_ms / 1000.0:g} s"
            ) from None

    def send(self, command: Any) -> None:
        data = _plain(command.lower())
        reply = self.request([data["type"].encode("utf-8"), data["path"].encode("utf-8"),
                              umsgpack.packb(data)])
        if reply != b"ok":
            raise ViewerError(f"the meshcat server refused {data['type']} {data['path']}: {reply!r}")

    def request_web_url(self) -> str:
        return self.request([b"url"]).decode("utf-8")

    def get_scene(self) -> str:
        return self.request([b"get_scene"]).decode("utf-8")

    def open(self) -> _Window:
        webbrowser.open(self.web_url, new=2)
        return self

    def wait(self) -> str:
        return self.request([b"wait"]).decode("utf-8")

    def get_image(self) -> Any:
        raise ViewerError("image capture needs a connected browser; use pneumarm.adapters.render for pictures")

    def close(self) -> None:
        self.session.close()

    def disconnect(self) -> None:
        if self.zmq_socket is not None:
            self.zmq_socket.close(linger=0)
            self.zmq_socket = None


_LIVE_SESSIONS: weakref.WeakSet[MeshcatSession] = weakref.WeakSet()
_SIGNAL_LOCK = threading.Lock()
_SIGNALS_INSTALLED = False


def _close_all_sessions() -> None:
    for session in list(_LIVE_SESSIONS):
        session.close()


def _on_terminating_signal(signum: int, frame: Any) -> None:
    _close_all_sessions()
    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)


def _install_signal_handlers() -> None:
    """Stop the servers on SIGTERM/SIGHUP, where nobody else handles those signals."""
    global _SIGNALS_INSTALLED
    with _SIGNAL_LOCK:
        if _SIGNALS_INSTALLED or threading.current_thread() is not threading.main_thread():
            return
        for signum in (signal.SIGTERM, signal.SIGHUP):
            if signal.getsignal(signum) == signal.SIG_DFL:
                signal.signal(signum, _on_terminating_signal)
        _SIGNALS_INSTALLED = True


atexit.register(_close_all_sessions)


class MeshcatSession:
    """A meshcat server process and a ``meshcat.Visualizer`` connected to it.

    Use as a context manager, or call :meth:`close`. The server listens on 127.0.0.1 only.

    Args:
        http_port: Port of the web page; None takes the first free one from 7000 up.
        zmq_port: Port of the ZMQ command socket; None takes the first free one from 6000 up.
        zmq_url: Connect to an already running meshcat server instead of starting one (it is
            then not stopped by :meth:`close`).
        timeout_s: Longest wait for any answer of the server in [s].
        start_timeout_s: Longest wait for a new server to report its URLs in [s].

    Raises:
        ViewerError: if the server does not start, or does not answer within ``timeout_s``.
    """

    def __init__(self, *, http_port: int | None = None, zmq_port: int | None = None,
                 zmq_url: str | None = None, timeout_s: float = 5.0, start_timeout_s: float = 20.0) -> None:
        if timeout_s <= 0.0:
            raise ValueError(f"timeout_s = {timeout_s!r}: must be > 0 s")
        self.process: subprocess.Popen[bytes] | None = None
        self._window: _Window | None = None
        self._closed = False
        if zmq_url is None:
            zmq_url, web_url = self._start_server(http_port, zmq_port, start_timeout_s)
        self._window = _Window(self, zmq_url, timeout_s)
        if self.process is None:
            web_url = self._window.request_web_url()
            # As meshcat's own client does: a url request before any browser connects
            # confuses the server's receive callback until the client reconnects.
            self._window.connect_zmq()
        self._window.web_url = web_url
        self.zmq_url = zmq_url
        self.web_url = web_url
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            self.visualizer = meshcat.Visualizer(window=self._window)

    def _start_server(self, http_port: int | None, zmq_port: int | None,
                      start_timeout_s: float) -> tuple[str, str]:
        command = [sys.executable, "-u", "-P", str(_BRIDGE_SCRIPT), "--parent-pid", str(os.getpid())]
        if http_port is not None:
            command += ["--http-port", str(int(http_port))]
        if zmq_port is not None:
            command += ["--zmq-port", str(int(zmq_port))]
        _install_signal_handlers()
        self.process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                        stderr=subprocess.DEVNULL, start_new_session=True)
        _LIVE_SESSIONS.add(self)
        lines: list[str] = []
        deadline = time.monotonic() + start_timeout_s
        buffer = b""
        assert self.process.stdout is not None
        descriptor = self.process.stdout.fileno()
        try:
            while len(lines) < 2:
                left = deadline - time.monotonic()
                if left <= 0.0:
                    raise ViewerError(f"the meshcat server did not start within {start_timeout_s:g} s")
                ready, _, _ = select.select([descriptor], [], [], left)
                if not ready:
                    continue
                chunk = os.read(descriptor, 4096)
                if not chunk:
                    raise ViewerError(f"the meshcat server exited at start (exit code {self.process.wait()})")
                buffer += chunk
                *complete, buffer = buffer.split(b"\n")
                lines += [line.decode("utf-8").strip() for line in complete]
        except BaseException:
            self.close()
            raise
        finally:
            self.process.stdout.close()
        zmq_url = re.fullmatch(r"zmq_url=(.*)", lines[0])
        web_url = re.fullmatch(r"web_url=(.*)", lines[1])
        if zmq_url is None or web_url is None:
            self.close()
            raise ViewerError(f"unexpected start-up output of the meshcat server: {lines!r}")
        return zmq_url.group(1), web_url.group(1)

    @property
    def pid(self) -> int | None:
        """Process id of the server this session started (None when attached to another)."""
        return None if self.process is None else self.process.pid

    @property
    def closed(self) -> bool:
        return self._closed

    def check_server(self) -> None:
        """Raise :class:`ViewerError` if this session is closed or its server process has exited."""
        if self._closed:
            raise ViewerError("the meshcat session is closed")
        if self.process is not None and self.process.poll() is not None:
            raise ViewerError(f"the meshcat server exited (exit code {self.process.returncode})")

    def static_html(self) -> str:
        """The current scene, animation included, as one self-contained HTML page."""
        return self.visualizer.static_html()

    def scene_commands(self) -> list[dict[str, Any]]:
        """The commands the server holds, in the order a new browser receives them (decoded)."""
        return decode_static_html(self.static_html())

    def open_browser(self) -> None:
        """Open the viewer page in the user's web browser."""
        webbrowser.open(self.web_url, new=2)

    def close(self) -> None:
        """Disconnect and stop the server (idempotent; never raises for a server already gone)."""
        if self._closed:
            return
        self._closed = True
        if self._window is not None:
            self._window.disconnect()
        process = self.process
        if process is not None:
            if process.stdin is not None:
                try:
                    process.stdin.close()
                except OSError:
                    pass
            try:
                process.wait(timeout=_STOP_WAIT_S)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        _LIVE_SESSIONS.discard(self)

    def __enter__(self) -> MeshcatSession:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - nothing can be reported from a finaliser
            pass

    def __repr__(self) -> str:
        state = "closed" if self._closed else self.web_url
        return f"MeshcatSession({state})"


_COMMAND_STRING = re.compile(r'^"([A-Za-z0-9+/=]+)",?$', re.MULTILINE)


def decode_static_html(html: str) -> list[dict[str, Any]]:
    """The meshcat commands embedded in a page made by :meth:`MeshcatSession.static_html`.

    Returns:
        The decoded command dicts (``type``, ``path`` and the command's fields), in page order.
    """
    return [umsgpack.unpackb(base64.b64decode(m.group(1))) for m in _COMMAND_STRING.finditer(html)]
