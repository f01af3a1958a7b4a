"""The classroom view: the gimbal live in any browser, through MuJoCo's web viewer.

Usage::

    from sim.web_view import WebView
    with WebView(sim.model, sim.data, label="basic tour") as view:    # 127.0.0.1, a free port
        print(view.url)
        ...; view.frame(sim.data)          # every tick of a sim run: paced to real time
        ...; view.mirror(measured_joints)   # or, on hardware: show the servos' measured angles
        view.set_label("yaw 45° left")
        view.set_overlay(["t = 1.20 s", "q = [1.0000, 0.0000, 0.0000, 0.0000]"])
        view.stay_open()                    # after the run: until Ctrl-C

or ``run_tour(..., web={"port": 8080})`` (see :mod:`controller.session`). With ``wait=True`` the
run waits for the first browser before anything moves (:meth:`WebView.wait_for_browser`).

Two kinds of text: the *label* floats above the gimbal in every browser (spectators too), drawn
by MuJoCo's font; the *overlay* is a panel in the top-left corner, large enough for a projector,
drawn by the viewer's interface layer, which goes to the controlling browser only (the first one,
e.g. the teacher's on the projector). Both fonts lack most of Unicode ("→" comes out "?"), so
every text passes through :func:`mujoco_text` first.

What the browser sees is a *copy*: the view keeps its own ``MjData`` and model, fills it from
the run (``frame``: the simulated state; ``mirror``: measured joint angles, ``mj_forward``, no
physics) and hands that to the viewer, so nothing a browser sends can touch the run's model or
data. The simulated loop runs ~80× faster than real time; a person watching needs real time, so
``frame`` waits until the wall clock has caught up with the simulated time (as
:class:`sim.render.LiveView` does) and sends at most ~60 states per second of wall time.

Safe by default: the server listens on 127.0.0.1 only (this machine). Another ``host`` exposes
the view to whoever can reach that address — no password, no encryption — and
:attr:`WebView.warning` says so. How the viewer is made to listen there: :mod:`sim.web_bind`.
The server is closed and the port released when the ``with`` block ends, also on Ctrl-C and on
errors.
"""

from __future__ import annotations

import copy
import dataclasses
import ipaddress
import time
import unicodedata
from collections.abc import Callable, Sequence
from types import TracebackType
from typing import Any, Self

import mujoco
import numpy as np

from controller.errors import ConfigError
from sim import web_bind

__all__ = [
    "CAMERA",
    "LABEL_POS",
    "SEND_HZ",
    "SPECTATORS",
    "LabelEvent",
    "OverlayEvent",
    "WebView",
    "exposure_warning",
    "mujoco_text",
]

try:
    from mujoco.studio import messages, plugin
    from mujoco.studio.dear_imgui import dear_imgui as imgui
except ImportError as _exc:  # the CLI prints this one line instead of a traceback
    raise ConfigError(
        f"--web: MuJoCo's web viewer is not installed ({_exc}); "
        "pip install mujoco-studio mujoco-studio-wasm (the same version as mujoco)"
    ) from None

#: How far [s] the simulated clock may fall behind the wall clock before pacing starts afresh.
PACE_SLACK_S = 0.25
#: At most this many states per second of wall time go to the browsers (the viewer's own rate).
SEND_HZ = 60.0
#: Default spectator limit: a classroom (the viewer's own default is 8 before mujoco 4.2 and 32
#: from 4.2, its cap 32).
SPECTATORS = 30
#: Where the label floats: above the gimbal, in world coordinates [m].
LABEL_POS = (0.0, 0.0, 0.52)
#: The free camera the page opens with: the gimbal, not the 2 m floor (lookat [m], distance [m],
#: azimuth [deg], elevation [deg]); matches the ``oblique`` camera of models/gimbal.xml.
CAMERA = ((0.0, 0.0, 0.27), 0.95, 128.0, -28.0)

#: Overlay text size: this many times the viewer's interface font (~15 px: 2.2 gives ~33 px).
OVERLAY_SCALE = 2.2
#: How often [s] :meth:`WebView.wait_for_browser` and :meth:`WebView.stay_open` look up.
POLL_S = 0.05

_SIM_TO_VIEWER_STATE = int(mujoco.mjtState.mjSTATE_INTEGRATION)

# A panel that is only text: no title, no frame to drag, never takes the mouse or keys.
_OVERLAY_FLAGS = 0
for _flag in ("NoDecoration", "AlwaysAutoResize", "NoInputs", "NoSavedSettings", "NoNav"):
    _OVERLAY_FLAGS |= int(getattr(imgui.WindowFlags, _flag))
_OVERLAY_FLAGS |= int(imgui.WindowFlags.NoFocusOnAppearing) | int(imgui.WindowFlags.NoDocking)

# What the fonts lack, spelled in what they have (Latin-1: "°", "·", "×", "²" are there).
_SPELLED = {
    "→": "->", "←": "<-", "↔": "<->", "⇒": "=>", "−": "-", "–": "-", "—": "-", "…": "...",
    "≈": "~", "≤": "<=", "≥": ">=", "≠": "!=", "∘": "o", "⊥": " perp ", "∥": "||", "√": "sqrt",
    "‘": "'", "’": "'", "“": '"', "”": '"', "θ": "theta", "φ": "phi", "ψ": "psi", "ω": "omega",
    "π": "pi", "α": "alpha", "β": "beta", "γ": "gamma", "Δ": "delta ", "ϕ": "phi",
}  # fmt: skip


def mujoco_text(text: str) -> str:
    """``text`` in the characters the viewer's fonts have: printable Latin-1.

    Arrows, Greek letters and math signs are spelled out ("→" becomes "->", "θ₂" "theta2"),
    other characters are decomposed where Unicode says how (subscripts, accents), and anything
    left becomes "?", as the font itself would show it.
    """
    out = []
    for ch in text:
        if ch in _SPELLED:
            out.append(_SPELLED[ch])
            continue
        code = ord(ch)
        if 0x20 <= code < 0x7F or 0xA0 <= code <= 0xFF:
            out.append(ch)
            continue
        simple = unicodedata.normalize("NFKD", ch)
        simple = "".join(_SPELLED.get(c, c) for c in simple if not unicodedata.combining(c))
        fits = simple and all(0x20 <= ord(c) < 0x7F or 0xA0 <= ord(c) <= 0xFF for c in simple)
        out.append(simple if fits else "?")
    return "".join(out)


def exposure_warning(host: str, port: int) -> str | None:
    """What listening on ``host`` exposes, or None for a loopback address (this machine only)."""
    address = ipaddress.ip_address(host)
    if address.is_loopback:
        return None
    who = (
        "anyone who can reach ANY network interface of this machine"
        if address.is_unspecified
        else f"anyone who can reach {host} (every device on that network)"
    )
    return (
        f"warning: the classroom view on port {port} is open to {who}: no password, no "
        "encryption. They see the gimbal, the lesson label and the model; one browser at a time "
        "controls the view (camera, spectator limit) and any page can take that over. Nothing "
        "they do moves the gimbal. Use it on a network you trust, and omit --web-host to keep "
        "the view on this machine."
    )


class WebView:
    """MuJoCo's web viewer showing the gimbal; a context manager and a per-tick hook.

    Parameters
    ----------
    model : mujoco.MjModel
        The gimbal model (copied: the browser never touches the caller's).
    data : mujoco.MjData or None
        The run's data, shown on entry; None starts from the model's default pose (hardware).
    host : str
        Address to listen on: ``127.0.0.1`` (default, this machine only), one of this machine's
        addresses (that network), or ``0.0.0.0`` / ``::`` (every interface).
    port : int or None
        TCP port; None picks a free one (see :attr:`url`).
    spectators : int
        How many browsers may watch besides the controlling one (0 to the viewer's cap, 32).
    label : str or None
        Text shown above the gimbal (e.g. the lesson's current step); see :meth:`set_label`.
    realtime : bool
        ``frame`` waits for the wall clock to catch up with ``data.time`` (default; tests of
        the plumbing turn it off).
    announce : callable or None
        Called once the server listens, with one line per call: the URL (on ``0.0.0.0`` also
        the addresses other machines use, :attr:`urls`), then the :attr:`warning` if the host
        is not loopback; and by :meth:`wait_for_browser` and :meth:`stay_open` (the CLI passes
        a print to stderr; the library itself prints nothing).
    wait : bool
        :meth:`wait_for_browser` waits (the first time it is called) until a browser shows the
        view; False (default) makes it return at once.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData | None = None,
        host: str = "127.0.0.1",
        port: int | None = None,
        spectators: int = SPECTATORS,
        label: str | None = None,
        *,
        realtime: bool = True,
        announce: Callable[[str], None] | None = None,
        wait: bool = False,
    ) -> None:
        self.host = web_bind.parse_host(host)
        if port is not None and (
            isinstance(port, bool) or not isinstance(port, int) or not 0 < port < 65536
        ):
            raise ConfigError(f"--web: expected a TCP port from 1 to 65535, got {port!r}")
        self._port_asked = port or 0
        self.spectators = spectators
        self.label = mujoco_text(label) if label else None
        self.realtime = realtime
        self.wait = wait
        self._announce = announce
        self._waited = False
        self.overlay: tuple[str, ...] = ()
        # The view's own copy: whatever a browser sends back lands here, never in the run.
        self.model = copy.deepcopy(model)
        self.data = mujoco.MjData(self.model)
        self._state = np.empty(mujoco.mj_stateSize(model, _SIM_TO_VIEWER_STATE))
        if data is not None:
            self._copy_state(data)
        mujoco.mj_forward(self.model, self.data)
        self._joint_qpos = [int(self.model.jnt_qposadr[j]) for j in range(self.model.njnt)]
        self._handle: Any = None
        self._sock: Any = None
        self.port = 0
        self._start = 0.0
        self._last_time = 0.0
        self._next_send = 0.0

    # ------------------------------------------------------------------------------ lifecycle

    def __enter__(self) -> Self:
        from mujoco.studio import viewer_protocol

        config = viewer_protocol.ViewerConfig(
            gfx="web",
            title="Gimbal: classroom view",
            http_port=self._port_asked,
            open_browser=False,
        )
        self._plugin = _GimbalScene(self.label)
        self._handle, self._sock = web_bind.launch_bound(
            config, self.host, self._port_asked, self.spectators, plugins=[self._plugin]
        )
        self.port = int(self._sock.getsockname()[1])
        try:
            self._handle.set_model(self.model, data=self.data)
            self._send()
        except BaseException:
            self._close("")
            raise
        if self._announce is not None:
            where = "this machine only" if self.warning is None else f"listening on {self.host}"
            label = f"; showing {self.label!r}" if self.label else ""
            self._announce(f"classroom view: {self.url} ({where}{label})")
            if ipaddress.ip_address(self.host).is_unspecified:
                others = " or ".join(self.urls)
                self._announce(
                    f"  other machines type: {others}"
                    if others
                    else "  other machines type this machine's address (none found here: "
                    "`ip addr` lists them)"
                )
            if self.warning is not None:
                self._announce(self.warning)
        self._start = time.monotonic() - float(self.data.time)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Close the server and release the port, whatever ended the run."""
        reason = "" if exc is None else f"the run stopped: {type(exc).__name__}: {exc}"
        self._close(reason, quiet=exc is not None)

    def _close(self, reason: str, quiet: bool = False) -> None:
        handle, sock = self._handle, self._sock
        self._handle = self._sock = None
        try:
            if handle is not None:
                handle.close(reason=reason)  # ExitEvent; joins the viewer thread (≤ 5 s)
        except Exception:
            if not quiet:  # an error already leaving the run says more than this one
                raise
        finally:
            if sock is not None:
                sock.close()  # the viewer closes it too; a second close is harmless

    # ---------------------------------------------------------------------------------- access

    @property
    def url(self) -> str:
        """Where to point a browser (``http://127.0.0.1:PORT/`` by default)."""
        host = self.host
        if ipaddress.ip_address(host).is_unspecified:
            host = "127.0.0.1" if ":" not in host else "::1"
        return _url(host, self.port)

    @property
    def urls(self) -> list[str]:
        """Where other machines point a browser: on ``0.0.0.0`` / ``::`` one URL per address of
        this machine's network interfaces (loopback and link-local left out); else :attr:`url`."""
        if not ipaddress.ip_address(self.host).is_unspecified:
            return [self.url]
        v6 = ":" in self.host  # "::" listens on IPv4 and IPv6 alike
        found = web_bind.interface_addresses(ipv6=v6)
        return [_url(a, self.port) for a in found]

    @property
    def browsers(self) -> int:
        """How many browsers show the view now (the controlling one and the spectators)."""
        return web_bind.browsers(self._plugin.viewer_or_none) if self._handle is not None else 0

    def wait_for_browser(self) -> None:
        """With ``wait``, block until a browser shows the view (once: later calls return at
        once); Ctrl-C ends the wait with KeyboardInterrupt, before anything has moved."""
        if not self.wait or self._waited or self._handle is None:
            return
        if self.browsers == 0:
            self._say(
                f"waiting for a browser at {self.urls[0] if self.urls else self.url} before "
                "anything moves (Ctrl-C to stop; --no-wait starts at once)"
            )
            while self.browsers == 0:
                if not self._handle.is_running():
                    raise ConfigError("--web: the classroom view stopped while waiting")
                time.sleep(POLL_S)
            self._say("a browser is watching: starting")
        self._waited = True
        self._start = time.monotonic() - float(self.data.time)  # pace from now, not from enter

    def stay_open(self) -> None:
        """Keep the view open (showing the last pose) until Ctrl-C; then return normally."""
        if self._handle is None:
            return
        try:  # said inside: a Ctrl-C the moment after the line is read is this one's
            self._say(
                f"the run is over; the classroom view stays open at {self.url}: Ctrl-C closes it"
            )
            while self._handle.is_running():
                time.sleep(POLL_S)
        except KeyboardInterrupt:
            pass

    @property
    def warning(self) -> str | None:
        """What the chosen host exposes, for the CLI to print; None on loopback."""
        return exposure_warning(self.host, self.port or self._port_asked)

    # ---------------------------------------------------------------------------- the hook

    def frame(self, data: mujoco.MjData) -> None:
        """Show the run's simulated state (call after every tick); paced to real time."""
        if self.realtime:
            if float(data.time) < self._last_time:
                # A new run (a lesson's next step) starts its clock at 0 again: pace from now.
                self._start = time.monotonic() - float(data.time)
            self._last_time = float(data.time)
            ahead = float(data.time) - (time.monotonic() - self._start)
            if ahead > 0:
                time.sleep(ahead)
            elif ahead < -PACE_SLACK_S:
                # Behind the wall clock (a step-through pause, a slow machine): pace from here
                # on, rather than race through the rest of the run to catch up.
                self._start = time.monotonic() - float(data.time)
        if time.monotonic() < self._next_send:
            return
        self._copy_state(data)
        self._send()

    def mirror(self, joints: Sequence[float]) -> None:
        """Show measured joint angles [rad], outer to inner (hardware): qpos := joints, zero
        velocity, ``mj_forward``; no physics step. Rate-limited like :meth:`frame`."""
        q = np.asarray(joints, dtype=np.float64)
        n = len(self._joint_qpos)
        if q.shape != (n,) or not np.isfinite(q).all():
            raise ValueError(f"mirror: expected {n} finite joint angles [rad], got {joints!r}")
        if time.monotonic() < self._next_send:
            return
        self.data.qpos[self._joint_qpos] = q
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self._send()

    def set_label(self, text: str | None) -> None:
        """Show ``text`` above the gimbal in every browser (None or "" clears it); characters
        the font lacks are spelled out (:func:`mujoco_text`)."""
        self.label = mujoco_text(text) if text else None
        if self._handle is not None:
            self._handle.send_to_viewer(LabelEvent(text=self.label or ""))

    def set_overlay(self, lines: Sequence[str]) -> None:
        """Show ``lines`` in the overlay panel of the controlling browser (empty clears it)."""
        shown = tuple(mujoco_text(str(line)) for line in lines)
        if shown == self.overlay:
            return
        self.overlay = shown
        if self._handle is not None:
            self._handle.send_to_viewer(OverlayEvent(lines=shown))

    # ------------------------------------------------------------------------------ internals

    def _copy_state(self, data: mujoco.MjData) -> None:
        # Same layout: self.model is a copy of the run's model.
        mujoco.mj_getState(self.model, data, self._state, _SIM_TO_VIEWER_STATE)
        mujoco.mj_setState(self.model, self.data, self._state, _SIM_TO_VIEWER_STATE)

    def _say(self, line: str) -> None:
        if self._announce is not None:
            self._announce(line)

    def _send(self) -> None:
        # Passing our model each time re-asserts it should anything have replaced it.
        self._handle.sync(self.model, self.data)
        self._next_send = time.monotonic() + 1.0 / SEND_HZ


def _url(host: str, port: int) -> str:
    return f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"


# --------------------------------------------------------------------- viewer-side plugin


@dataclasses.dataclass(frozen=True)
class LabelEvent(messages.Event):
    """Sim → viewer: the text shown above the gimbal ("" clears it)."""

    text: str


@dataclasses.dataclass(frozen=True)
class OverlayEvent(messages.Event):
    """Sim → viewer: the overlay panel's lines (empty: no panel)."""

    lines: tuple[str, ...]


class _GimbalScene(plugin.ViewerPlugin):
    """Runs on the viewer thread: frames the gimbal with the camera, draws the label and the
    overlay panel.

    Uses the viewer's public plugin interface: ``viewer.camera`` (the free camera the page
    opens with), ``viewer.extra_geoms`` (decor sent to every browser with each state) and the
    interface layer's frame (``BuildGuiEvent``, Dear ImGui), which reaches the controlling
    browser only.
    """

    def __init__(self, label: str | None) -> None:
        self._label = mujoco_text(label) if label else ""
        self._geom: mujoco.MjvGeom | None = None
        self._lines: tuple[str, ...] = ()

    @property
    def viewer_or_none(self) -> Any:
        """The viewer once it has started (set on its thread), else None."""
        return self._viewer

    @messages.handler
    def _on_post_model(self, event: messages.PostModelEvent) -> None:
        lookat, distance, azimuth, elevation = CAMERA
        cam = self.viewer.camera
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = lookat
        cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
        self._geom = None  # the viewer clears extra geoms on a new model
        self._show()

    @messages.handler
    def _on_label(self, event: LabelEvent) -> None:
        self._label = event.text
        self._show()

    @messages.handler
    def _on_overlay(self, event: OverlayEvent) -> None:
        self._lines = event.lines

    @messages.handler
    def _on_build_gui(self, event: messages.BuildGuiEvent) -> None:
        if not self._lines:
            return
        imgui.SetNextWindowPos(imgui.Vec2(12.0, 12.0))
        imgui.SetNextWindowBgAlpha(0.6)
        imgui.Begin("gimbal overlay", None, _OVERLAY_FLAGS)
        try:
            imgui.SetWindowFontScale(OVERLAY_SCALE)
            for line in self._lines:
                imgui.TextUnformatted(line)
        finally:
            imgui.End()

    def _show(self) -> None:
        geoms = self.viewer.extra_geoms
        if self._geom is not None:
            geoms[:] = [g for g in geoms if g is not self._geom]
            self._geom = None
        if not self._label:
            return
        geom = mujoco.MjvGeom()
        mujoco.mjv_initGeom(
            geom,
            mujoco.mjtGeom.mjGEOM_LABEL,
            np.zeros(3),
            np.array(LABEL_POS),
            np.eye(3).ravel(),
            np.ones(4, np.float32),
        )
        geom.label = self._label.encode()[:99].decode(errors="ignore")  # mjvGeom.label: 100 bytes
        geoms.append(geom)
        self._geom = geom
