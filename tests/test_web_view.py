"""The classroom web view (sim/web_view.py, sim/web_bind.py): where it listens, what it sends.

The network checks only ever connect to this machine's own addresses. The end-to-end test runs
``run_tour`` with ``web=...`` in a subprocess, loads the page in Debian's headless Chromium
(tests/web/classroom_view.mjs, playwright-core) and compares two screenshots.
"""

from __future__ import annotations

import contextlib
import dataclasses
import ipaddress
import itertools
import json
import os
import shutil
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.errors import ConfigError
from sim import web_bind
from sim.model import load_gimbal
from sim.web_view import WebView, exposure_warning, mujoco_text
from tests.interruptible import command

ROOT = Path(__file__).resolve().parent.parent
WEB = ROOT / "tests" / "web"


# ----------------------------------------------------------------------------------- helpers


@pytest.fixture(scope="module")
def gimbal():
    return load_gimbal(("XL430-W250",) * 3)


def own_addresses() -> list[str]:
    """This machine's non-loopback addresses (``ip -j addr``; link-local left out: they need
    a scope id to connect and are covered by the listening-socket check)."""
    try:
        out = subprocess.run(["ip", "-j", "addr"], capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return []
    found = []
    for link in json.loads(out.stdout):
        for info in link.get("addr_info", []):
            a = ipaddress.ip_address(info["local"])
            if not (a.is_loopback or a.is_link_local):
                found.append(str(a))
    return found


def connects(host: str, port: int) -> bool:
    """Whether a TCP connection to host:port is accepted (refused → False)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.settimeout(2.0)
        try:
            s.connect((host, port))
        except (ConnectionRefusedError, OSError):
            return False
        return True


def listening_addresses(pid: int) -> list[str]:
    """Local addresses of every TCP socket process ``pid`` listens on (``ss -ltnpH``)."""
    out = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True, check=True).stdout
    found = []
    for line in out.splitlines():
        if f"pid={pid}," in line:
            local = line.split()[3]
            found.append(local.rsplit(":", 1)[0].strip("[]"))
    return found


def port_is_free(port: int, host: str = "127.0.0.1") -> bool:
    """Whether ``port`` can be bound again (no SO_REUSEADDR: the strict test)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
        return True


def state_frames(port: int, until, timeout: float = 5.0) -> list[bytes | str]:
    """Frames a spectator receives on /state until ``until(frames)`` holds (or timeout)."""
    from websockets.sync.client import connect

    frames: list[bytes | str] = []
    deadline = time.monotonic() + timeout
    with connect(f"ws://127.0.0.1:{port}/state?sid=pytest", open_timeout=timeout) as ws:
        while time.monotonic() < deadline and not until(frames):
            with contextlib.suppress(TimeoutError):
                frames.append(ws.recv(timeout=0.2))
                if isinstance(frames[-1], bytes):
                    ws.send("state_ack")  # the viewer's flow control: one ack per payload
    return frames


def carries(frames: list[bytes | str], wire: bytes) -> bool:
    """Whether a binary state payload among ``frames`` contains the bytes ``wire``."""
    return any(isinstance(x, bytes) and wire in x for x in frames)


# ----------------------------------------------------------------------------------- binding


def test_web_view_default_listens_on_loopback_only(gimbal) -> None:
    lines: list[str] = []
    with WebView(gimbal.model, gimbal.data, realtime=False, announce=lines.append) as view:
        assert view.url == f"http://127.0.0.1:{view.port}/"
        assert view.warning is None
        assert lines == [f"classroom view: {view.url} (this machine only)"]
        assert connects("127.0.0.1", view.port)
        others = own_addresses()
        for address in others:  # this machine's own addresses: refused on every one
            assert not connects(address, view.port), f"the view answered on {address}"
        # Every socket this process listens on, whatever its port: loopback only (catches a
        # viewer that bound '::' beside the socket we handed it).
        addresses = listening_addresses(os.getpid())
        assert addresses and all(ipaddress.ip_address(a).is_loopback for a in addresses), addresses
        if not others:
            pytest.skip("no non-loopback address here: only the bound address was checked")


def test_web_view_given_host_listens_there_and_warns(gimbal) -> None:
    ipv4 = [a for a in own_addresses() if ":" not in a]
    if not ipv4:
        pytest.skip("this machine has no non-loopback IPv4 address to listen on")
    lines: list[str] = []
    view = WebView(gimbal.model, gimbal.data, host=ipv4[0], realtime=False, announce=lines.append)
    with view:
        assert lines == [f"classroom view: {view.url} (listening on {ipv4[0]})", view.warning]
        assert view.url == f"http://{ipv4[0]}:{view.port}/"
        assert connects(ipv4[0], view.port)
        assert not connects("127.0.0.1", view.port)  # that one address, nothing else
        assert view.warning is not None and f"anyone who can reach {ipv4[0]}" in view.warning
        assert "no password" in view.warning


def test_exposure_warning_all_interfaces_and_loopback() -> None:
    assert "ANY network interface" in exposure_warning("0.0.0.0", 8080)
    assert "ANY network interface" in exposure_warning("::", 8080)
    assert exposure_warning("127.0.0.1", 8080) is None
    assert exposure_warning("::1", 8080) is None


@pytest.mark.parametrize("host", ["example.org", "", "256.1.1.1"])
def test_web_view_host_must_be_an_ip_address(gimbal, host: str) -> None:
    with pytest.raises(ConfigError, match="--web-host: expected an IP address"):
        WebView(gimbal.model, gimbal.data, host=host)


def test_web_view_port_in_use_names_the_port(gimbal) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ConfigError, match=f"cannot listen on 127.0.0.1 port {port}"):
            WebView(gimbal.model, gimbal.data, port=port).__enter__()


@pytest.mark.parametrize("ending", [None, RuntimeError, KeyboardInterrupt])
def test_web_view_releases_the_port_when_the_block_ends(gimbal, ending) -> None:
    view = WebView(gimbal.model, gimbal.data, realtime=False)
    with contextlib.suppress(RuntimeError, KeyboardInterrupt), view:
        port = view.port
        assert not port_is_free(port)
        if ending is not None:
            raise ending("stop")
    assert port_is_free(port)  # no browser connected, so no TIME_WAIT: a strict bind works
    assert not connects("127.0.0.1", port)


# --------------------------------------------------------------------- what the viewer is sent


def test_web_view_mirror_sends_the_measured_angles(gimbal) -> None:
    measured = (0.4123, -0.2871, 1.0345)
    with WebView(gimbal.model, None, realtime=False) as view:
        time.sleep(0.02)  # past the 60 Hz rate limit of the entry frame
        view.mirror(measured)
        np.testing.assert_array_equal(view.data.qpos[:3], measured)
        assert np.all(view.data.qvel == 0)
        # What a browser receives: the state payload carries qpos as float64, exactly.
        wire = np.array(measured).tobytes()
        frames = state_frames(view.port, lambda f: carries(f, wire))
        assert carries(frames, wire)


def test_web_view_mirror_rejects_bad_angles(gimbal) -> None:
    view = WebView(gimbal.model, None)
    with pytest.raises(ValueError, match="expected 3 finite joint angles"):
        view.mirror((0.0, float("nan"), 0.0))
    with pytest.raises(ValueError, match="expected 3 finite joint angles"):
        view.mirror((0.0, 0.0))


def test_web_view_frame_sends_the_sim_state_and_never_writes_back(gimbal) -> None:
    g = load_gimbal(("XL430-W250",) * 3)
    g.data.qpos[:3] = (0.7, 0.1, -0.3)
    with WebView(g.model, g.data, realtime=False) as view:
        assert view.model is not g.model and view.data is not g.data  # the browser's copy
        wire = np.array(g.data.qpos[:3]).tobytes()
        frames = state_frames(view.port, lambda f: carries(f, wire))
        assert carries(frames, wire)
        view.data.qpos[:] = 0.0  # whatever happens to the view's copy ...
        time.sleep(0.02)
        view.frame(g.data)
    np.testing.assert_array_equal(g.data.qpos[:3], (0.7, 0.1, -0.3))  # ... the run is untouched


def test_web_view_label_reaches_every_browser(gimbal) -> None:
    with WebView(gimbal.model, gimbal.data, label="step 1: yaw 45°", realtime=False) as view:
        first = "step 1: yaw 45°".encode()
        assert carries(state_frames(view.port, lambda f: carries(f, first)), first)
        view.set_label("step 2: pitch 30°")
        second = "step 2: pitch 30°".encode()
        frames = state_frames(view.port, lambda f: carries(f, second))
        assert carries(frames, second) and not carries(frames[-1:], first)


@pytest.mark.parametrize("spectators", [30, 5])
def test_web_view_spectator_limit_reaches_the_server(gimbal, spectators: int) -> None:
    with WebView(gimbal.model, gimbal.data, spectators=spectators, realtime=False) as view:
        rosters = lambda f: [x for x in f if isinstance(x, str) and x.startswith("viewers=")]  # noqa: E731
        frames = state_frames(view.port, lambda f: bool(rosters(f)))
    assert rosters(frames) and f"max_spectators={spectators}" in rosters(frames)[0]


def test_web_view_spectators_beyond_the_viewer_cap_are_refused(gimbal) -> None:
    with pytest.raises(ConfigError, match="--spectators: expected a whole number from 0 to 32"):
        WebView(gimbal.model, gimbal.data, spectators=33).__enter__()


def test_web_view_silences_the_viewers_url_banner(gimbal, capfd) -> None:
    """The viewer's own banner names localhost (refused when the view listens on one network
    address only) and "Ctrl+C to quit": not printed; the view announces the true URL. The
    banner function is the viewer's own again once the view has started."""
    from mujoco.studio import web_viewer

    banner = web_viewer._print_url_banner
    lines: list[str] = []
    with WebView(gimbal.model, gimbal.data, realtime=False, announce=lines.append) as view:
        assert web_viewer._print_url_banner is banner
        assert lines == [f"classroom view: {view.url} (this machine only)"]
    out, err = capfd.readouterr()
    for text in ("MuJoCo Web Viewer running", "Local:", "Remote:", "Ctrl+C to quit"):
        assert text not in out + err, out + err


def test_web_view_frame_paces_to_real_time(gimbal) -> None:
    g = load_gimbal(("XL430-W250",) * 3)
    with WebView(g.model, g.data) as view:
        start = time.monotonic()
        for _ in range(30):  # 0.3 s of simulated time
            g.data.time += 0.01
            view.frame(g.data)
        assert time.monotonic() - start >= 0.28


# ------------------------------------------------------------------- a classroom around it


def _latin1(text: str) -> bool:
    return all(0x20 <= ord(c) < 0x7F or 0xA0 <= ord(c) <= 0xFF for c in text)


@given(st.text(max_size=60))
def test_mujoco_text_is_always_in_the_fonts_characters(text: str) -> None:
    shown = mujoco_text(text)
    assert _latin1(shown)
    if _latin1(text):
        assert shown == text  # what the font has stays as it is


def test_mujoco_text_spells_out_what_the_font_lacks() -> None:
    assert mujoco_text("-> yaw 45° → θ₂ ≤ π") == "-> yaw 45° -> theta2 <= pi"
    assert mujoco_text("q⁻¹ · p") == "q-¹ · p"
    assert mujoco_text("中") == "?"


def test_interface_addresses_are_this_machines_own() -> None:
    """Checked against `ip addr` (an independent account of the same interfaces)."""
    expected = {a for a in own_addresses() if ":" not in a}
    assert set(web_bind.interface_addresses()) == expected
    with_v6 = web_bind.interface_addresses(ipv6=True)
    assert set(with_v6) == set(own_addresses())
    assert all(":" not in a for a in with_v6[: len(expected)])  # IPv4 first


def test_web_view_on_every_interface_prints_the_addresses_to_type(gimbal) -> None:
    lines: list[str] = []
    view = WebView(gimbal.model, gimbal.data, "0.0.0.0", realtime=False, announce=lines.append)
    with view:
        ipv4 = [a for a in own_addresses() if ":" not in a]
        assert view.urls == [f"http://{a}:{view.port}/" for a in ipv4]
        typed = [line for line in lines if "other machines type" in line]
        if ipv4:
            assert typed and all(f"http://{a}:{view.port}/" in typed[0] for a in ipv4)
            assert "127.0.0.1" not in typed[0]
        else:
            assert typed and "none found here" in typed[0]
        assert view.warning in lines


def _in_thread(call) -> tuple[threading.Thread, list[BaseException]]:  # type: ignore[no-untyped-def]
    errors: list[BaseException] = []

    def run() -> None:
        try:
            call()
        except BaseException as exc:
            errors.append(exc)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread, errors


def test_web_view_waits_for_the_first_browser(gimbal) -> None:
    lines: list[str] = []
    view = WebView(gimbal.model, gimbal.data, realtime=False, announce=lines.append, wait=True)
    with view:
        assert view.browsers == 0
        thread, errors = _in_thread(view.wait_for_browser)
        thread.join(0.5)
        assert thread.is_alive(), "returned with no browser there"
        assert any(line.startswith(f"waiting for a browser at {view.url}") for line in lines)
        state_frames(view.port, lambda f: not thread.is_alive(), timeout=10)
        thread.join(5)
        assert not thread.is_alive() and not errors
        assert lines[-1] == "a browser is watching: starting"
        start = time.monotonic()
        view.wait_for_browser()  # once only: the next runs of a lesson go on at once
        assert time.monotonic() - start < 0.5


def test_web_view_without_wait_never_waits(gimbal) -> None:
    with WebView(gimbal.model, gimbal.data, realtime=False) as view:
        start = time.monotonic()
        view.wait_for_browser()
        assert time.monotonic() - start < 0.5 and view.browsers == 0


OVERLAY_TOUR = """
name = "overlay"
[[waypoint]]
name = "yaw left"
euler = { seq = "ZYX", deg = [40, 0, 0] }
duration = 1.0
[[waypoint]]
euler = { seq = "ZYX", deg = [10, 20, -15] }
duration = 1.0
hold = 0.3
"""


def test_the_overlay_shows_the_runs_own_numbers(tmp_path: Path, monkeypatch) -> None:
    """Every overlay the run sends: its t, step, planned q and ZYX angles, measured joints and
    error agree with the plan (scipy for the angles) and with the log's row at that t."""
    from scipy.spatial.transform import Rotation

    from controller.lessons.replay import read_run_log
    from controller.session import run_tour

    shown: list[tuple[str, ...]] = []
    original = WebView.set_overlay

    def record(self, lines):  # type: ignore[no-untyped-def]
        original(self, lines)
        shown.append(self.overlay)

    monkeypatch.setattr(WebView, "set_overlay", record)
    tour = tmp_path / "overlay.toml"
    tour.write_text(OVERLAY_TOUR)
    outcome = run_tour(tour, log=tmp_path / "o.csv", web={"realtime": False})
    log = read_run_log(outcome.log)
    assert len(shown) >= 20  # ~10 a second of a 2.8 s run
    steps = set()
    for lines in shown:
        t = float(lines[0].split()[2])
        k = int(np.argmin(np.abs(log["t"] - t)))
        assert abs(log["t"][k] - t) < 0.006
        steps.add(lines[0].split("    ", 1)[1])
        q = np.array(json.loads(lines[1].split("= ", 1)[1]))
        tick = outcome.trajectory.at(float(log["t"][k]))
        np.testing.assert_allclose(q, tick.q, atol=6e-5)
        oracle = Rotation.from_quat(tick.q, scalar_first=True)
        yaw, pitch, roll = oracle.as_euler("ZYX", degrees=True)
        assert lines[2] == f"ZYX: yaw {yaw:.1f}°, pitch {pitch:.1f}°, roll {roll:.1f}°"
        joints = [float(x.split()[1].rstrip("°,")) for x in lines[3].split(": ")[1].split(", ")]
        np.testing.assert_allclose(joints, [log[f"meas_{j}"][k] for j in range(3)], atol=0.06)
        assert lines[4] == f"error: {log['err_deg'][k]:.2f}° (payload vs plan)"
    assert steps == {
        "step 1 of 3: move to yaw left",
        "step 2 of 3: move to waypoint 2",
        "step 3 of 3: hold at waypoint 2",
    }


def test_web_flags_need_web(capsys) -> None:
    from controller.cli import main

    for flag in ("--no-wait", "--web-close"):
        assert main(["run", "config/tours/basic.toml", flag]) == 2
        assert f"{flag}: expected --web as well" in capsys.readouterr().err


def _gimbal_cli(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        command("controller.cli", *args),
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def test_gimbal_run_keeps_the_view_open_until_ctrl_c(tmp_path: Path) -> None:
    tour = tmp_path / "short.toml"
    tour.write_text('[[waypoint]]\neuler = { seq = "ZYX", deg = [20, 0, 0] }\nduration = 0.8\n')
    port = _free_port()
    log = str(tmp_path / "s.csv")
    run = _gimbal_cli("run", str(tour), "--log", log, "--web", str(port), "--no-wait")
    try:
        assert run.stderr is not None
        lines = []
        deadline = time.monotonic() + 60
        while not any("stays open" in line for line in lines):
            assert time.monotonic() < deadline and run.poll() is None, lines
            lines.append(run.stderr.readline())
        assert any(line.startswith(f"classroom view: http://127.0.0.1:{port}/") for line in lines)
        time.sleep(0.5)
        assert run.poll() is None and connects("127.0.0.1", port)  # the run is over; still up
        run.send_signal(signal.SIGINT)
        out, err = run.communicate(timeout=20)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert run.returncode == 0, err
    assert "orientation error" in out and "Traceback" not in err
    assert not connects("127.0.0.1", port)


def test_gimbal_run_with_web_close_ends_with_the_run(tmp_path: Path) -> None:
    tour = tmp_path / "short.toml"
    tour.write_text('[[waypoint]]\neuler = { seq = "ZYX", deg = [20, 0, 0] }\nduration = 0.8\n')
    port = _free_port()
    log = str(tmp_path / "s.csv")
    web = ("--web", str(port), "--no-wait", "--web-close")
    run = _gimbal_cli("run", str(tour), "--log", log, *web)
    out, err = run.communicate(timeout=60)
    assert run.returncode == 0, err
    assert "stays open" not in err and "orientation error" in out


# ---------------------------------------------------------------- a future mujoco: fail closed


def test_web_bind_refuses_a_viewer_without_bind_public_socket(monkeypatch) -> None:
    from mujoco.studio.web import web_server

    monkeypatch.delattr(web_server, "bind_public_socket")
    with pytest.raises(ConfigError, match=r"bind_public_socket\(host, port\) is gone"):
        web_bind.launch_bound(None, "127.0.0.1", 0, 30)


def test_web_bind_refuses_a_viewer_that_binds_by_itself(gimbal, monkeypatch) -> None:
    """A viewer that no longer binds through the function we replace (here: it holds its own
    reference to the original) is stopped, and nothing is left listening."""
    from mujoco.studio import viewer_protocol, web_viewer
    from mujoco.studio.web import web_server

    own = SimpleNamespace(**{k: getattr(web_server, k) for k in dir(web_server)})
    monkeypatch.setattr(web_viewer, "web_server", own)
    monkeypatch.setattr(web_bind, "START_TIMEOUT", 1.0)
    config = viewer_protocol.ViewerConfig(gfx="web", open_browser=False)
    with pytest.raises(ConfigError, match=r"did not call web_server\.bind_public_socket"):
        web_bind.launch_bound(config, "127.0.0.1", 0, 30)
    assert listening_addresses(os.getpid()) == []


def test_web_bind_refuses_a_server_without_our_spectator_limit(gimbal, monkeypatch) -> None:
    """mujoco >= 4.2 hands ViewerConfig.max_spectators to its server: one that keeps another
    limit (here: its own default) is stopped, and nothing is left listening."""
    from mujoco.studio import viewer_protocol
    from mujoco.studio.web import web_server

    if "max_spectators" not in {f.name for f in dataclasses.fields(viewer_protocol.ViewerConfig)}:
        pytest.skip("this mujoco has no ViewerConfig.max_spectators (< 4.2): nothing to check")
    init = web_server.WebServer.__init__

    def own_limit(self, *args, max_spectators=0, **kwargs) -> None:  # type: ignore[no-untyped-def]
        init(self, *args, **kwargs)  # the server's default limit, not the one it was given

    monkeypatch.setattr(web_server.WebServer, "__init__", own_limit)
    config = viewer_protocol.ViewerConfig(gfx="web", open_browser=False)
    with pytest.raises(ConfigError, match=r"did not take ViewerConfig\.max_spectators"):
        web_bind.launch_bound(config, "127.0.0.1", 0, 30)
    assert listening_addresses(os.getpid()) == []


# -------------------------------------------------------------- end to end in headless Chromium

#: Six poses, twenty times over at 5 s a move: 10 minutes, so that the motion is still on
#: when a loaded machine's software-rendered page has taken its screenshots (a minute and more
#: under load: seen, against an earlier 90 s tour); the test ends the run with Ctrl-C once they
#: are taken, so its length costs nothing.
E2E_POSES = [(70, 0, 0), (-40, 30, 0), (20, -25, 40), (-70, 10, -35), (50, 25, 20), (0, 0, 0)]
E2E_TOUR = 'name = "web view e2e"\n' + "".join(
    f'[[waypoint]]\neuler = {{ seq = "ZYX", deg = [{a}, {b}, {c}] }}\nduration = 5.0\n'
    for a, b, c in E2E_POSES * 20
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _image(path: str) -> np.ndarray:
    from PIL import Image

    rgb = np.asarray(Image.open(path).convert("RGB"), dtype=np.int16)
    return rgb[: int(rgb.shape[0] * 0.9)]  # the scene; the viewer's status bar (FPS, KiB/s) cut


def _lines_of(stream) -> tuple[list[str], threading.Thread]:  # type: ignore[no-untyped-def]
    """Lines read from ``stream`` by a thread, as they come, and the thread (it ends at the
    stream's end). The only reader of that stream: a second one would take lines from it."""
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(stream), daemon=True)
    reader.start()
    return lines, reader


def _until(lines: list[str], text: str, run: subprocess.Popen[str], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not any(text in line for line in list(lines)):
        assert run.poll() is None, f"the run ended early:\n{''.join(lines)}"
        assert time.monotonic() < deadline, f"no {text!r} within {timeout} s:\n{''.join(lines)}"
        time.sleep(0.1)


#: Where the overlay panel is at 1280 x 720 (rows, columns), and sky beside it.
PANEL, SKY = (slice(0, 200), slice(0, 400)), (slice(0, 200), slice(880, 1280))


def _overlay_rows(shot: np.ndarray) -> list[int]:
    """Rows of the panel region holding text: pixels far from the region's median colour (the
    panel's background, light or dark theme alike), in at least 3 % of the region's width."""
    region = shot[PANEL]
    background = np.median(region.reshape(-1, 3), axis=0)
    ink = np.abs(region - background).sum(axis=2) > 200
    return [int(r) for r in np.flatnonzero(ink.mean(axis=1) > 0.03)]


def test_web_view_end_to_end_in_headless_chromium(tmp_path: Path) -> None:
    """`gimbal run TOUR --web PORT` as a teacher types it: it waits for the browser before
    anything moves, and the page shows the gimbal moving and the overlay's numbers changing
    at a projector's size."""
    chromium = shutil.which("chromium")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed (apt-get install -y chromium)")
    if shutil.which("node") is None or not (WEB / "node_modules" / "playwright-core").is_dir():
        pytest.skip("playwright-core is not installed (cd tests/web && npm ci)")
    tour = tmp_path / "e2e.toml"
    tour.write_text(E2E_TOUR)
    port = _free_port()
    run = _gimbal_cli("run", str(tour), "--log", str(tmp_path / "e2e.csv"), "--web", str(port))
    assert run.stderr is not None
    lines, reader = _lines_of(run.stderr)
    try:
        _until(lines, "waiting for a browser", run, 30)
        time.sleep(1.0)
        assert not any("a browser is watching" in line for line in lines)  # still waiting
        page = subprocess.run(
            [
                "node",
                str(WEB / "classroom_view.mjs"),
                f"http://127.0.0.1:{port}/",
                str(tmp_path),
                "4",
                "1.5",
            ],
            capture_output=True,
            text=True,
            # A bound on a wait, not a figure: five software-rendered 1280x720 screenshots took
            # 10-15 s each here, and past 120 s in all on a quiet machine once (seen); the run's
            # 10-minute tour is still moving then.
            timeout=300,
            env={**os.environ, "CHROMIUM": chromium, "VIEWPORT": "1280x720", "SHOTS": "5"},
        )
        assert page.returncode == 0, page.stderr
        report = json.loads(page.stdout.strip().splitlines()[-1])
        assert any("a browser is watching: starting" in line for line in lines), lines
        # Still moving (the stay-open after a run is tested without a browser, above): Ctrl-C
        # stops it the deliberate way, and the server goes with it.
        assert run.poll() is None and not any("the run is over" in line for line in lines), (
            "the run ended before the screenshots were taken"
        )
        run.send_signal(signal.SIGINT)
        run.wait(timeout=30)
        reader.join(10)  # its last lines (not communicate(): that would read them instead)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert run.returncode == 130, "".join(lines)
    assert any("gimbal run: interrupted" in line for line in lines), lines
    shots = [_image(p) for p in report["shots"]]
    assert all(shot.shape[1] == 1280 for shot in shots)

    # On a loaded machine the software-rendered page may still be starting at the first
    # screenshot (black, or the bare model with no state yet: both seen; from mujoco 4.2 the
    # overlay is up while the scene is still black, "Parsing model..."), or reconnect for a
    # moment: the checks ask for two consecutive screenshots of the page at work, among five:
    # each with the overlay and a scene (not blank: many distinct colours).
    def at_work(shot: np.ndarray) -> bool:
        scene = shot.std() > 10 and len(np.unique(shot.reshape(-1, 3), axis=0)) > 200
        return bool(_overlay_rows(shot)) and scene

    pairs = [(a, b) for a, b in itertools.pairwise(shots) if at_work(a) and at_work(b)]
    assert pairs, f"no two consecutive screenshots of the page at work: {report['timings']}"
    first, second = pairs[0]
    moved = np.abs(first - second).max(axis=2) > 30
    assert moved.mean() > 0.002, f"the screenshots barely differ ({moved.mean():.4%} of pixels)"
    # The overlay (top-left panel): its numbers changed between the shots, while the sky
    # beside it did not; and it is text in rows at a projector's size (~4 lines, > 120 px).
    changed = lambda region: (np.abs(first[region] - second[region]).max(axis=2) > 60).mean()  # noqa: E731
    assert changed(PANEL) > 0.005 and changed(SKY) < 0.0005, (changed(PANEL), changed(SKY))
    rows = _overlay_rows(first)
    assert max(rows) - min(rows) > 120, "fewer than ~4 lines of large text"
    state = [s for s in report["sockets"] if "/state" in s["url"]]
    assert state and max(s["receivedInGap"] for s in state) > 10, report["sockets"]
    roster = [line for line in report["console"] if "Session roster: viewers=1" in line]
    assert roster and "max_spectators=30" in roster[-1], report["console"]
    assert not connects("127.0.0.1", port)
    g = load_gimbal(("XL430-W250",) * 3)
    with WebView(g.model, g.data, port=port, realtime=False) as again:
        assert again.port == port


def test_web_view_paces_afresh_after_a_pause_instead_of_racing(gimbal, monkeypatch) -> None:
    """A step-through pause leaves the simulated clock behind the wall clock: the view must go
    on at real time from there, not race through the rest of the run to catch up."""
    view = WebView(gimbal.model, None)  # not entered: no server; only the pacing is tested
    monkeypatch.setattr(view, "_send", lambda: None)
    monkeypatch.setattr(view, "_copy_state", lambda data: None)
    data = mujoco.MjData(gimbal.model)
    view.frame(data)  # t = 0
    time.sleep(0.4)  # the pause: the wall clock runs on, the simulation does not
    data.time = 0.01
    view.frame(data)
    data.time = 0.21
    start = time.monotonic()
    view.frame(data)  # 0.2 s of simulated time later: about 0.2 s of wall time later
    assert time.monotonic() - start >= 0.15
