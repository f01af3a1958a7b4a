"""The classroom web view (sim/web_view.py, sim/web_bind.py): where it listens, what it sends.

The network checks only ever connect to this machine's own addresses. The end-to-end test runs
``run_tour`` with ``web=...`` in a subprocess, loads the page in Debian's headless Chromium
(tests/web/classroom_view.mjs, playwright-core) and compares two screenshots.
"""

from __future__ import annotations

import contextlib
import ipaddress
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from controller.errors import ConfigError
from sim import web_bind
from sim.model import load_gimbal
from sim.web_view import WebView, exposure_warning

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


def test_web_view_frame_paces_to_real_time(gimbal) -> None:
    g = load_gimbal(("XL430-W250",) * 3)
    with WebView(g.model, g.data) as view:
        start = time.monotonic()
        for _ in range(30):  # 0.3 s of simulated time
            g.data.time += 0.01
            view.frame(g.data)
        assert time.monotonic() - start >= 0.28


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


# -------------------------------------------------------------- end to end in headless Chromium

E2E_TOUR = """
name = "web view e2e"
[[waypoint]]
euler = { seq = "ZYX", deg = [70, 0, 0] }
duration = 2.5
[[waypoint]]
euler = { seq = "ZYX", deg = [-40, 30, 0] }
duration = 2.5
[[waypoint]]
euler = { seq = "ZYX", deg = [20, -25, 40] }
duration = 2.5
[[waypoint]]
euler = { seq = "ZYX", deg = [-70, 10, -35] }
duration = 2.5
[[waypoint]]
euler = { seq = "ZYX", deg = [50, 25, 20] }
duration = 2.5
[[waypoint]]
euler = { seq = "ZYX", deg = [0, 0, 0] }
duration = 2.5
hold = 60
"""  # the long hold: on a loaded machine the browser may take a while; Ctrl-C ends it early

RUNNER = """
import sys
from controller.session import run_tour
run_tour(sys.argv[1], log=sys.argv[2], web={"port": int(sys.argv[3]), "label": "e2e tour"})
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _image(path: str) -> np.ndarray:
    from PIL import Image

    rgb = np.asarray(Image.open(path).convert("RGB"), dtype=np.int16)
    return rgb[: int(rgb.shape[0] * 0.85)]  # the scene; the viewer's status bar (FPS, KiB/s) cut


def test_web_view_end_to_end_in_headless_chromium(tmp_path: Path) -> None:
    chromium = shutil.which("chromium")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed (apt-get install -y chromium)")
    if shutil.which("node") is None or not (WEB / "node_modules" / "playwright-core").is_dir():
        pytest.skip("playwright-core is not installed (cd tests/web && npm ci)")
    tour = tmp_path / "e2e.toml"
    tour.write_text(textwrap.dedent(E2E_TOUR))
    port = _free_port()
    run = subprocess.Popen(
        [sys.executable, "-c", RUNNER, str(tour), str(tmp_path / "e2e.csv"), str(port)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.monotonic() + 20
        while not connects("127.0.0.1", port):
            assert run.poll() is None, f"the run ended early:\n{run.stdout.read()}"
            assert time.monotonic() < deadline, "the web view did not start within 20 s"
            time.sleep(0.1)
        page = subprocess.run(
            [
                "node",
                str(WEB / "classroom_view.mjs"),
                f"http://127.0.0.1:{port}/",
                str(tmp_path),
                "5",
                "2",
            ],
            capture_output=True,
            text=True,
            timeout=60,
            env={**os.environ, "CHROMIUM": chromium},
        )
        assert page.returncode == 0, page.stderr
        report = json.loads(page.stdout.strip().splitlines()[-1])
        assert run.poll() is None, "the run ended before the second screenshot"
        # Ctrl-C ends the run the usual way; the server goes with it and the port is free.
        run.send_signal(signal.SIGINT)
        run.wait(timeout=20)
        output = run.stdout.read()
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    first, second = (_image(p) for p in report["shots"])
    for shot in (first, second):  # not blank: a scene with many distinct colours
        assert shot.std() > 10 and len(np.unique(shot.reshape(-1, 3), axis=0)) > 200
    moved = np.abs(first - second).max(axis=2) > 30
    assert moved.mean() > 0.002, f"the screenshots barely differ ({moved.mean():.4%} of pixels)"
    state = [s for s in report["sockets"] if "/state" in s["url"]]
    assert state and state[-1]["open"] and state[-1]["receivedInGap"] > 10, report["sockets"]
    roster = [line for line in report["console"] if "Session roster: viewers=1" in line]
    assert roster and "max_spectators=30" in roster[-1], report["console"]
    # The run's end closed the server: nothing listens, and the next view takes the port
    # (a strict bind may still meet the closed connections' TIME_WAIT; servers reuse it).
    assert "KeyboardInterrupt" in output, output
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
