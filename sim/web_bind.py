"""Start MuJoCo's web viewer on the address *we* choose, with our spectator limit.

Usage::

    from sim.web_bind import launch_bound
    handle, sock = launch_bound(config, host="127.0.0.1", port=0, spectators=30)
    handle.set_model(model, data=data); ...; handle.sync()   # then handle.close()

Why this module exists — the one place that reaches into the viewer's internals.
mujoco 4.0.1's ``web_viewer.WebViewer.__init__`` hard-codes ``self._host = '::'`` (every
interface, IPv4 and IPv6; see the TODO there) and offers no option to change it; a classroom
laptop would serve the gimbal, the model and its file paths to the whole network by default.
It binds through ``web_server.bind_public_socket(host, port)``, looked up on the module at call
time. So we bind the listening socket ourselves, on the host asked for, and while the viewer
starts we replace that function with one that hands over our socket. Likewise the spectator
limit: the server loop reads ``web_server._MAX_SPECTATORS_DEFAULT`` once as it starts (8 by
default, "deliberately no config option"; the controlling browser may later change it up to
``_MAX_SPECTATOR_HARD_CAP``, 32), so we set it for the duration of the start. The viewer's URL
banner is silenced too: it prints "Remote:" and "Ctrl+C to quit" from its hard-coded host, which
would be wrong here; :mod:`sim.web_view` prints the true URL.

Everything is checked, never assumed: if a future mujoco renames these, calls something else, or
listens on any socket but ours, :func:`launch_bound` stops the viewer and raises
:class:`controller.errors.ConfigError` naming what changed — never a silent all-interfaces server.
"""

from __future__ import annotations

import contextlib
import inspect
import ipaddress
import socket
import threading
import time
from typing import Any

from controller.errors import ConfigError

__all__ = [
    "START_TIMEOUT",
    "bind_socket",
    "browsers",
    "interface_addresses",
    "launch_bound",
    "parse_host",
]

#: How long the viewer thread may take to bind and start listening [s] (seen: ~0.1 s).
START_TIMEOUT = 10.0

# One start at a time: the replaced functions and the spectator default are process-wide.
_LOCK = threading.Lock()

_CHANGED = (
    "mujoco.studio {version} changed the web viewer's internals that sim/web_bind.py relies on "
    "to bind 127.0.0.1 instead of every interface ({what}); refusing to start a server that "
    "might listen on the whole network. Pin mujoco==4.0.1 or update sim/web_bind.py"
)


def _modules() -> tuple[Any, Any, Any]:
    """``launch_web``, ``web_viewer`` and ``web_server``, after checking what we rely on."""
    try:
        from mujoco.studio import __version__, launch_web, web_viewer
        from mujoco.studio.web import web_server
    except ImportError as exc:
        raise ConfigError(
            f"--web: MuJoCo's web viewer is not installed ({exc}); "
            "pip install mujoco-studio mujoco-studio-wasm (the same version as mujoco)"
        ) from None
    problems = []
    bind = getattr(web_server, "bind_public_socket", None)
    if not callable(bind) or list(inspect.signature(bind).parameters)[:2] != ["host", "port"]:
        problems.append("web_server.bind_public_socket(host, port) is gone")
    elif "web_server.bind_public_socket(" not in inspect.getsource(web_viewer.WebViewer.__init__):
        problems.append("WebViewer no longer binds through web_server.bind_public_socket")
    if not callable(getattr(web_viewer, "_print_url_banner", None)):
        problems.append("web_viewer._print_url_banner is gone")
    for name in ("_MAX_SPECTATORS_DEFAULT", "_MAX_SPECTATOR_HARD_CAP"):
        if not isinstance(getattr(web_server, name, None), int):
            problems.append(f"web_server.{name} is gone")
    if not callable(getattr(launch_web, "launch", None)):
        problems.append("launch_web.launch is gone")
    if not isinstance(getattr(web_server.WebServer, "viewer_count", None), property):
        problems.append("web_server.WebServer.viewer_count is gone")
    elif "self._web_server = web_server.WebServer(" not in inspect.getsource(web_viewer.WebViewer):
        problems.append("WebViewer no longer keeps its server as _web_server")
    if problems:
        raise ConfigError(_CHANGED.format(version=__version__, what="; ".join(problems)))
    return launch_web, web_viewer, web_server


def parse_host(host: str) -> str:
    """``host`` as a numeric IP address (``localhost`` means 127.0.0.1).

    Names other than ``localhost`` are refused rather than looked up: what is bound must be
    exactly what the user typed, not what a resolver answers.
    """
    if host == "localhost":
        return "127.0.0.1"
    try:
        return str(ipaddress.ip_address(host))
    except ValueError:
        raise ConfigError(
            f"--web-host: expected an IP address of this machine such as 127.0.0.1 (this "
            f"machine only), 192.168.1.20 (one network) or 0.0.0.0 (every interface), got {host!r}"
        ) from None


def browsers(viewer: Any) -> int:
    """How many browsers receive the view's state (the controlling one and the spectators):
    the server's own count, ``WebViewer._web_server.viewer_count`` (checked by
    :func:`launch_bound`); 0 before the viewer has started or after it stopped."""
    server = getattr(viewer, "_web_server", None)
    return int(server.viewer_count) if server is not None else 0


def interface_addresses(ipv6: bool = False) -> list[str]:
    """This machine's addresses on its network interfaces, as other machines reach it:
    loopback and link-local left out; IPv4 first, then global IPv6 if ``ipv6``.

    Linux: each interface's IPv4 address (``SIOCGIFADDR``) and ``/proc/net/if_inet6``. Elsewhere:
    the host name's addresses and the source address of the default route (a UDP socket
    "connected" to a documentation address: no packet is sent).
    """
    found: list[str] = []
    with contextlib.suppress(OSError):
        found += _linux_ipv4()
    if ipv6:
        with contextlib.suppress(OSError):
            found += _linux_ipv6()
    if not found:
        with contextlib.suppress(OSError):
            for info in socket.getaddrinfo(socket.gethostname(), None):
                found.append(str(info[4][0]).split("%")[0])
        for family, probe in ((socket.AF_INET, "192.0.2.1"), (socket.AF_INET6, "2001:db8::1")):
            with contextlib.suppress(OSError), socket.socket(family, socket.SOCK_DGRAM) as s:
                s.connect((probe, 9))
                found.append(str(s.getsockname()[0]))
    keep: list[str] = []
    for text in found:
        address = ipaddress.ip_address(text)
        wanted = address.version == 4 or ipv6
        usable = not (address.is_loopback or address.is_link_local or address.is_unspecified)
        if wanted and usable and text not in keep:
            keep.append(text)
    return sorted(keep, key=lambda a: ":" in a)


def _linux_ipv4() -> list[str]:
    import fcntl  # Unix only; the caller falls back elsewhere
    import struct

    siocgifaddr = 0x8915
    found = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _, name in socket.if_nameindex():
            request = struct.pack("256s", name.encode()[:15])
            try:
                reply = fcntl.ioctl(s.fileno(), siocgifaddr, request)
            except OSError:  # no IPv4 address on this interface
                continue
            found.append(socket.inet_ntoa(reply[20:24]))
    return found


def _linux_ipv6() -> list[str]:
    found = []
    with open("/proc/net/if_inet6") as table:
        for line in table:
            raw = line.split()[0]
            found.append(str(ipaddress.IPv6Address(bytes.fromhex(raw))))
    return found


def bind_socket(host: str, port: int) -> socket.socket:
    """A TCP socket bound (not yet listening) to ``host``:``port`` (0: a free port)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        # As the viewer does: a restarted run can take the port back at once (TIME_WAIT).
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if host == "::":
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 0)  # dual-stack, as asked
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        hint = (
            "another gimbal --web or program uses it; pass another port, or none for a free one"
            if port
            else "is it an address of this machine? `ip addr` lists them"
        )
        raise ConfigError(
            f"--web: cannot listen on {host} port {port}: {exc.strerror}; {hint}"
        ) from None
    return sock


def _listening(sock: socket.socket) -> bool:
    """Whether ``sock`` is listening (Linux and macOS: SO_ACCEPTCONN)."""
    return bool(sock.getsockopt(socket.SOL_SOCKET, socket.SO_ACCEPTCONN))


def launch_bound(
    config: Any, host: str, port: int, spectators: int, plugins: list[Any] | None = None
) -> tuple[Any, socket.socket]:
    """Launch the web viewer listening on ``host``:``port`` only; return (handle, socket).

    Parameters
    ----------
    config : mujoco.studio.viewer_protocol.ViewerConfig
        ``gfx="web"``; its ``http_port`` is ignored (the port is ``port``).
    host : str
        Numeric address to bind (see :func:`parse_host`).
    port : int
        TCP port; 0 picks a free one (read it from the returned socket).
    spectators : int
        Spectator limit, 0 to the viewer's own cap (``_MAX_SPECTATOR_HARD_CAP``, 32 in 4.0.1).
    plugins : list
        Viewer/sim plugins for ``launch_web.launch``.

    Raises
    ------
    ConfigError
        Port taken, bad host or spectators, or a mujoco whose viewer no longer binds through
        the socket we hand it (the viewer is stopped before raising).
    """
    launch_web, web_viewer, web_server = _modules()
    cap = int(web_server._MAX_SPECTATOR_HARD_CAP)
    whole = isinstance(spectators, int) and not isinstance(spectators, bool)
    if not (whole and 0 <= spectators <= cap):
        raise ConfigError(
            f"--spectators: expected a whole number from 0 to {cap} (the web viewer's limit), "
            f"got {spectators!r}"
        )
    sock = bind_socket(host, port)
    handed = threading.Event()

    def hand_over(host: str, port: int = 0) -> socket.socket:
        # Called by WebViewer.__init__ on the viewer thread in place of binding '::'.
        if handed.is_set():
            raise RuntimeError("sim/web_bind.py: the web viewer asked for a second socket")
        handed.set()
        return sock

    with _LOCK:
        saved = (
            web_server.bind_public_socket,
            web_viewer._print_url_banner,
            web_server._MAX_SPECTATORS_DEFAULT,
        )
        web_server.bind_public_socket = hand_over
        web_viewer._print_url_banner = lambda host, port: None
        web_server._MAX_SPECTATORS_DEFAULT = spectators
        handle = None
        try:
            handle = launch_web.launch(config, plugins=plugins)
            deadline = time.monotonic() + START_TIMEOUT
            # Listening on our socket proves the server took it; the server loop reads the
            # spectator default before it listens, so both patches can be undone after this.
            while not (handed.is_set() and _listening(sock)):
                if time.monotonic() > deadline or not handle.is_running():
                    from mujoco.studio import __version__

                    what = (
                        "the server did not start listening on the socket it was given"
                        if handed.is_set()
                        else "WebViewer did not call web_server.bind_public_socket"
                    )
                    raise ConfigError(_CHANGED.format(version=__version__, what=what))
                time.sleep(0.01)
        except BaseException:
            if handle is not None:
                _close_quietly(handle)
            sock.close()
            raise
        finally:
            (
                web_server.bind_public_socket,
                web_viewer._print_url_banner,
                web_server._MAX_SPECTATORS_DEFAULT,
            ) = saved
    return handle, sock


def _close_quietly(handle: Any) -> None:
    """Stop a viewer that failed to start; its own error, if any, is not the one to report
    (the error being raised says what went wrong)."""
    with contextlib.suppress(Exception):
        handle.close()
