"""The meshcat server process: meshcat's ZMQ/WebSocket bridge, bound to loopback, tied to its parent.

Run as a script (``python -P _bridge.py --parent-pid PID``) by :class:`~pneumarm.adapters.viewer.MeshcatSession`,
never imported by the rest of pneumarm: it must start without importing the pneumarm package, so
it only needs meshcat, tornado and pyzmq. It differs from ``python -m meshcat.servers.zmqserver`` in:

* the HTTP server listens on 127.0.0.1 only (meshcat's own listens on every interface);
* after printing its two URL lines it sends stdout and stderr to ``/dev/null``, so nothing it
  writes later (meshcat prints a line per browser connection) can fill a pipe and block it;
* it exits when its parent dies: at end of file on stdin (the parent holds the write end) and
  when it is re-parented;
* scene replays (to a browser that connects late, and in ``static_html``) send animations after
  every object, so that animation tracks bind to the objects they animate. The static HTML
  decodes its commands synchronously, in order, instead of through one ``fetch`` per command.
* it serves its own page (meshcat's viewer plus ``hud.js``, the overlay of title, colour bar,
  readout and time) and keeps the latest ``pneumarm_hud`` command of each path, forwarding it to
  the browsers and replaying it (after the scene) to late ones and in ``static_html``.
"""

from __future__ import annotations

import argparse
import base64
import html
import os
import sys
import threading
import warnings

LOOPBACK = "127.0.0.1"
PARENT_POLL_MS = 500

with warnings.catch_warnings():
    # meshcat imports zmq.eventloop.ioloop, deprecated since pyzmq 17.
    warnings.simplefilter("ignore", DeprecationWarning)
    import tornado.web
    import umsgpack
    import zmq
    from meshcat.servers import zmqserver
    from meshcat.servers.tree import walk

HUD_COMMAND = b"pneumarm_hud"
HUD_SCRIPT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "hud.js")
DEFAULT_TITLE = "pneumarm viewer"

_STATIC_HTML = """<!DOCTYPE html>
<html>
  <head><meta charset="utf-8"><title>{title}</title></head>
  <body>
    <div id="meshcat-pane"></div>
    <script>
{mainminjs}
    </script>
    <script>
      var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
    </script>
    <script>
{hudjs}
    </script>
    <script>
      function meshcat_bytes(text) {{
        const binary = atob(text);
        const bytes = new Uint8Array(binary.length);
        for (let i = 0; i < binary.length; i++) {{ bytes[i] = binary.charCodeAt(i); }}
        return bytes;
      }}
      var meshcat_commands = [
{commands}
      ];
      for (const command of meshcat_commands) {{
        viewer.handle_command_bytearray(meshcat_bytes(command));
      }}
    </script>
    <style>
      body {{ margin: 0; }}
      #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
    </style>
  </body>
</html>
"""


_LIVE_HTML = """<!DOCTYPE html>
<html>
  <head><meta charset="utf-8"><title>{title}</title></head>
  <body>
    <div id="meshcat-pane"></div>
    <script type="text/javascript" src="main.min.js"></script>
    <script>
      var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
    </script>
    <script>
{hudjs}
    </script>
    <script>
      try {{
        viewer.connect();
      }} catch (e) {{
        console.info("Not connected to the meshcat server: ", e);
      }}
    </script>
    <style>
      body {{ margin: 0; }}
      #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
    </style>
  </body>
</html>
"""


def _hud_script():
    with open(HUD_SCRIPT, encoding="utf-8") as f:
        return f.read()


class _PageHandler(tornado.web.RequestHandler):
    """The viewer page: meshcat's viewer with the overlay script inline."""

    def initialize(self, bridge):
        self.bridge = bridge

    def get(self):
        self.set_header("Cache-Control", "no-store")
        self.set_header("Content-Type", "text/html; charset=utf-8")
        self.write(_LIVE_HTML.format(title=html.escape(self.bridge.page_title()), hudjs=_hud_script()))


class _LoopbackApplication(tornado.web.Application):
    def listen(self, port, address=None, **kwargs):
        return super().listen(port, address=LOOPBACK, **kwargs)


class LoopbackBridge(zmqserver.ZMQWebSocketBridge):
    """meshcat's bridge with the HTTP server on loopback and animations replayed last."""

    def make_app(self):
        return _LoopbackApplication([
            (r"/static/(?:index\.html)?", _PageHandler, {"bridge": self}),
            (r"/static/(.*)", zmqserver.StaticFileHandlerNoCache,
             {"path": zmqserver.VIEWER_ROOT, "default_filename": zmqserver.VIEWER_HTML}),
            (r"/", zmqserver.WebSocketHandler, {"bridge": self}),
        ])

    def scene_messages(self):
        """The stored scene as meshcat command messages: objects, properties, transforms, animations."""
        messages = []
        animations = []
        for node in walk(self.tree):
            if node.object is not None:
                messages.append(node.object)
            messages.extend(node.properties)
            if node.transform is not None:
                messages.append(node.transform)
            if node.animation is not None:
                animations.append(node.animation)
        return messages + animations + list(self.hud_messages().values())

    def hud_messages(self):
        """The latest overlay command per path (layout first: the others refer to its joints)."""
        stored = getattr(self, "_hud", {})
        return dict(sorted(stored.items(), key=lambda item: not item[0].endswith("/layout")))

    def page_title(self):
        layout = self.hud_messages()
        for path, message in layout.items():
            if path.endswith("/layout"):
                try:
                    return str(umsgpack.unpackb(message)["data"]["title"])
                except (KeyError, TypeError, ValueError):
                    break
        return DEFAULT_TITLE

    def send_scene(self, websocket):
        for message in self.scene_messages():
            websocket.write_message(message, binary=True)

    def handle_zmq(self, frames):
        if frames[0] == HUD_COMMAND:
            if len(frames) != 3:
                self.zmq_socket.send(b"error: expected 3 frames")
                return
            if not hasattr(self, "_hud"):
                self._hud = {}
            self._hud[frames[1].decode("utf-8")] = frames[2]
            self.forward_to_websockets(frames)
            self.zmq_socket.send(b"ok")
        elif frames[0] == b"get_scene":
            self.zmq_socket.send(self.static_html().encode("utf-8"))
        else:
            super().handle_zmq(frames)

    def static_html(self):
        with open(os.path.join(zmqserver.VIEWER_ROOT, "main.min.js"), encoding="utf-8") as f:
            mainminjs = f.read()
        commands = ",\n".join(f'"{base64.b64encode(m).decode("ascii")}"' for m in self.scene_messages())
        # str.format would parse braces inside main.min.js: substitute it last, by replace.
        page = _STATIC_HTML.format(mainminjs="@MAINMINJS@", hudjs="@HUDJS@", commands=commands,
                                   title=html.escape(self.page_title()))
        return page.replace("@HUDJS@", _hud_script()).replace("@MAINMINJS@", mainminjs)


def _exit_at_end_of_stdin():
    try:
        while sys.stdin.buffer.read(4096):
            pass
    finally:
        os._exit(0)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parent-pid", type=int, required=True)
    parser.add_argument("--http-port", type=int, default=None)
    parser.add_argument("--zmq-port", type=int, default=None)
    args = parser.parse_args(argv)

    threading.Thread(target=_exit_at_end_of_stdin, daemon=True).start()
    zmq_url = None if args.zmq_port is None else f"tcp://{LOOPBACK}:{args.zmq_port}"
    bridge = LoopbackBridge(zmq_url=zmq_url, host=LOOPBACK, port=args.http_port)
    bridge.zmq_socket.setsockopt(zmq.LINGER, 0)

    def check_parent():
        if os.getppid() != args.parent_pid:
            os._exit(0)

    tornado.ioloop.PeriodicCallback(check_parent, PARENT_POLL_MS).start()
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    bridge.run()


if __name__ == "__main__":
    main()
