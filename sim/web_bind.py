"""Start MuJoCo's web viewer on the address *we* choose, with our spectator limit.

Usage::

    from sim.web_bind import launch_bound
    handle, sock = launch_bound(config, host="127.0.0.1", port=0, spectators=30)
    handle.set_model(model, data=data); ...; handle.sync()   # then handle.close()

Why this module exists — the one place that reaches into the viewer's internals.
No mujoco so far lets us choose the interface its web viewer listens on.
``web_viewer.WebViewer.__init__`` binds ``'::'`` (every interface, IPv4 and IPv6): always in
mujoco 4.0.x; in 4.1.0 and 4.2.0 unless ``ViewerConfig.private`` is set, which binds loopback
(127.0.0.1, or ::1 without IPv4) — still no way to listen on the classroom network's address
alone. Left alone, a classroom laptop would serve the gimbal, the model and its file paths to
the whole network. The viewer binds through ``web_server.bind_public_socket(host, port)``,
looked up on the module at call time. So we bind the socket ourselves, on the host asked for,
and while the viewer starts we replace that function with one that hands over our socket:
bound, not yet listening (4.1 and 4.2 listen in that function, 4.0 does not; the server's loop
listens on it as it starts, which proves it took it, and :func:`launch_bound` returns only
then). On loopback we also set ``private`` where it exists, so that the viewer's own choice is
loopback too.

The spectator limit: mujoco 4.2.0 has a public option, ``ViewerConfig.max_spectators`` (0 to
``web_server._MAX_SPECTATOR_HARD_CAP``, 32; default 32), which the viewer hands to its
``WebServer`` and which stays fixed for the run; we set it. 4.0.x and 4.1.0 have none: their
server loop reads ``web_server._MAX_SPECTATORS_DEFAULT`` once as it starts (8, "deliberately no
config option"; the controlling browser may later change it up to the cap), so there we set
that for the duration of the start. The viewer's URL banner is silenced too: it prints "Local:
http://localhost:PORT/" also when we listen on one network address only (where localhost is
refused), "Remote:" with the host's name, and "Ctrl+C to quit"; :mod:`sim.web_view` prints the
true URLs.

Everything is checked, never assumed: before the start, that these names exist and that
``WebViewer.__init__`` still calls them; after it, that the viewer took our socket, listens on
it, printed its banner through the silenced function, announced itself to plugins and keeps its
server as ``_web_server`` (:func:`browsers` reads its ``viewer_count``) on our socket, and, on
4.2, that the server has our spectator limit. If a future mujoco renames these, calls something
else, or listens on any socket but ours, :func:`launch_bound` stops the viewer and raises
:class:`controller.errors.ConfigError` naming what changed — never a silent all-interfaces server.
Tried with mujoco 4.0.1, 4.1.0 and 4.2.0 (4.0.0's server has no ``viewer_count``: refused).
"""

from __future__ import annotations

import contextlib
import dataclasses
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
    "might listen on the whole network. Install mujoco 4.1 or 4.2, or update sim/web_bind.py"
)


@dataclasses.dataclass(frozen=True)
class _Studio:
    """The viewer's modules, after :func:`_modules` has checked what we rely on."""

    version: str
    launch_web: Any
    plugin: Any
    viewer_protocol: Any
    web_viewer: Any
    web_server: Any
    #: Whether ``ViewerConfig`` has ``max_spectators`` (mujoco 4.2) and ``private`` (4.1).
    public_spectators: bool
    has_private: bool


def _modules() -> _Studio:
    """The viewer's modules, after checking what we rely on (:class:`ConfigError` if not)."""
    try:
        from mujoco.studio import (
            __version__,
            launch_web,
            plugin,
            viewer_protocol,
            web_viewer,
        )
        from mujoco.studio.web import web_server
    except ImportError as exc:
        raise ConfigError(
            f"--web: MuJoCo's web viewer is not installed ({exc}); "
            "pip install mujoco-studio mujoco-studio-wasm (the same version as mujoco)"
        ) from None
    problems = []
    init = inspect.getsource(web_viewer.WebViewer.__init__)
    bind = getattr(web_server, "bind_public_socket", None)
    if not callable(bind) or list(inspect.signature(bind).parameters)[:2] != ["host", "port"]:
        problems.append("web_server.bind_public_socket(host, port) is gone")
    elif "web_server.bind_public_socket(" not in init:
        problems.append("WebViewer no longer binds through web_server.bind_public_socket")
    if not callable(getattr(web_viewer, "_print_url_banner", None)):
        problems.append("web_viewer._print_url_banner is gone")
    elif "_print_url_banner(" not in init:
        problems.append("WebViewer no longer prints its URL banner with _print_url_banner")
    if not isinstance(getattr(web_server, "_MAX_SPECTATOR_HARD_CAP", None), int):
        problems.append("web_server._MAX_SPECTATOR_HARD_CAP is gone")
    fields = {f.name for f in dataclasses.fields(viewer_protocol.ViewerConfig)}
    public_spectators = "max_spectators" in fields
    if not public_spectators and not isinstance(
        getattr(web_server, "_MAX_SPECTATORS_DEFAULT", None), int
    ):
        problems.append(
            "neither ViewerConfig.max_spectators nor web_server._MAX_SPECTATORS_DEFAULT exists"
        )
    if not callable(getattr(launch_web, "launch", None)):
        problems.append("launch_web.launch is gone")
    if not isinstance(getattr(plugin, "ViewerPlugin", None), type):
        problems.append("plugin.ViewerPlugin is gone")
    if not isinstance(getattr(web_server.WebServer, "viewer_count", None), property):
        problems.append("web_server.WebServer.viewer_count is gone")
    if problems:
        raise ConfigError(_CHANGED.format(version=__version__, what="; ".join(problems)))
    return _Studio(
        version=__version__,
        launch_web=launch_web,
        plugin=plugin,
        viewer_protocol=viewer_protocol,
        web_viewer=web_viewer,
        web_server=web_server,
        public_spectators=public_spectators,
        has_private="private" in fields,
    )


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
    config : mujoco.studio.viewer_protocol.ViewerConfig or None
        ``gfx="web"``; its ``http_port``, ``private`` and ``max_spectators`` are ignored (they
        follow ``port``, ``host`` and ``spectators``); not modified (a copy is launched).
    host : str
        Numeric address to bind (see :func:`parse_host`).
    port : int
        TCP port; 0 picks a free one (read it from the returned socket).
    spectators : int
        Spectator limit, 0 to the viewer's own cap (``_MAX_SPECTATOR_HARD_CAP``, 32 so far).
    plugins : list
        Viewer/sim plugins for ``launch_web.launch``.

    Raises
    ------
    ConfigError
        Port taken, bad host or spectators, or a mujoco whose viewer no longer binds through
        the socket we hand it (the viewer is stopped before raising).
    """
    studio = _modules()
    web_viewer, web_server = studio.web_viewer, studio.web_server
    cap = int(web_server._MAX_SPECTATOR_HARD_CAP)
    whole = isinstance(spectators, int) and not isinstance(spectators, bool)
    if not (whole and 0 <= spectators <= cap):
        raise ConfigError(
            f"--spectators: expected a whole number from 0 to {cap} (the web viewer's limit), "
            f"got {spectators!r}"
        )
    options: dict[str, Any] = {"http_port": port}
    if studio.public_spectators:  # mujoco >= 4.2: the public option
        options["max_spectators"] = spectators
    if studio.has_private:  # mujoco >= 4.1: the viewer's own choice is loopback too, if ours is
        options["private"] = ipaddress.ip_address(host).is_loopback
    if config is None:
        config = studio.viewer_protocol.ViewerConfig(gfx="web")
    config = dataclasses.replace(config, **options)
    sock = bind_socket(host, port)
    handed = threading.Event()
    bannered = threading.Event()

    def hand_over(host: str, port: int = 0) -> socket.socket:
        # Called by WebViewer.__init__ on the viewer thread in place of binding '::' (or, when
        # private, 127.0.0.1 on a port of its own choice).
        if handed.is_set():
            raise RuntimeError("sim/web_bind.py: the web viewer asked for a second socket")
        handed.set()
        return sock

    def no_banner(host: str, port: int) -> None:
        bannered.set()

    class Witness(studio.plugin.ViewerPlugin):
        """Holds the viewer (cached by the base class at ViewerInitEvent) for the checks."""

    witness = Witness()
    names = ["bind_public_socket"] + (
        [] if studio.public_spectators else ["_MAX_SPECTATORS_DEFAULT"]
    )
    with _LOCK:
        saved_server = {name: getattr(web_server, name) for name in names}
        saved_banner = web_viewer._print_url_banner
        web_server.bind_public_socket = hand_over
        web_viewer._print_url_banner = no_banner
        if not studio.public_spectators:  # mujoco 4.0, 4.1: the default the server loop reads
            web_server._MAX_SPECTATORS_DEFAULT = spectators
        handle = None
        try:
            handle = studio.launch_web.launch(config, plugins=[*(plugins or []), witness])
            deadline = time.monotonic() + START_TIMEOUT
            # Listening on our socket proves the server took it; the server loop reads the
            # spectator default before it listens, and WebViewer.__init__ prints its banner
            # after it started the server, so the patches can all be undone after this. The
            # viewer announces itself (ViewerInitEvent) before the banner in 4.1/4.2, after it
            # in 4.0.
            while (what := _waiting_for(handed, sock, bannered, witness)) is not None:
                if time.monotonic() > deadline or not handle.is_running():
                    raise ConfigError(_CHANGED.format(version=studio.version, what=what))
                time.sleep(0.01)
            _check_started(studio, witness, sock, spectators)
        except BaseException:
            if handle is not None:
                _close_quietly(handle)
            sock.close()
            raise
        finally:
            for name, value in saved_server.items():
                setattr(web_server, name, value)
            web_viewer._print_url_banner = saved_banner
    return handle, sock


def _waiting_for(
    handed: threading.Event, sock: socket.socket, bannered: threading.Event, witness: Any
) -> str | None:
    """What the start still waits for, as the error would say it; None once it is done."""
    if not handed.is_set():
        return "WebViewer did not call web_server.bind_public_socket"
    if not _listening(sock):
        return "the server did not start listening on the socket it was given"
    if not bannered.is_set():
        return "WebViewer did not print its URL banner with _print_url_banner"
    if witness._viewer is None:
        return "the viewer did not announce itself with ViewerInitEvent"
    return None


def _check_started(studio: _Studio, witness: Any, sock: socket.socket, spectators: int) -> None:
    """The started viewer keeps, as ``_web_server``, a server on ``sock`` (what
    :func:`browsers` reads), and on mujoco >= 4.2 that server has our spectator limit."""
    server = getattr(witness._viewer, "_web_server", None)
    if not isinstance(server, studio.web_server.WebServer):
        what = "WebViewer no longer keeps its server as _web_server"
    elif getattr(server, "http_sock", None) is not sock:
        what = "WebViewer's server does not serve the socket it was given (http_sock)"
    elif studio.public_spectators and getattr(server, "max_spectators", None) != spectators:
        what = "the server did not take ViewerConfig.max_spectators as its spectator limit"
    else:
        return
    raise ConfigError(_CHANGED.format(version=studio.version, what=what))


def _close_quietly(handle: Any) -> None:
    """Stop a viewer that failed to start; its own error, if any, is not the one to report
    (the error being raised says what went wrong)."""
    with contextlib.suppress(Exception):
        handle.close()
