"""The interpolation comparison: one pair of orientations joined four ways, run one after another.

SLERP q(s) = q_a exp(s log(q_a⁻¹ q_b)); linear interpolation of intrinsic XYZ Euler angles;
per-joint linear interpolation of this z-y-x gimbal (which *is* linear interpolation of its ZYX
Euler angles, hence XYZ for the Euler path, so the two differ); NLERP normalize((1 − s) q_a +
s q_b). Every path runs with the same time law s(t) (``paths.min_jerk_law``), long enough for
the most demanding one to stay within the limits, so the differences in angular speed are the
paths' own: |ω(t)| / (L ṡ(t)) is 1 throughout for SLERP (L its angle), and varies for the rest.
Angular speeds [°/s] measured from the payload sensor: the angle between consecutive ticks / dt.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from controller import quaternion as quat
from controller.lessons import pictures
from controller.lessons.lab import Lab, fmt_q
from controller.lessons.paths import SampledPath, min_jerk_law
from controller.lessons.result import LessonResult
from controller.planner import Segment, SlerpPath, Trajectory
from controller.timing import sample_path, time_law, usage_of

Array = np.ndarray
COLOURS = {
    "SLERP": "tab:blue",
    "Euler XYZ": "tab:orange",
    "joints": "tab:green",
    "NLERP": "tab:red",
}


def _methods(lab: Lab, qa: Array, qb: Array) -> dict[str, Callable[[Array], Array]]:
    gimbal = lab.config.gimbal()
    ea, eb = quat.to_euler(qa, "XYZ"), quat.to_euler(qb, "XYZ")
    de = (eb - ea + np.pi) % (2 * np.pi) - np.pi  # each angle the short way round
    ta = gimbal.inverse(qa)
    tb = gimbal.inverse(qb, near=ta)
    qb_near = qb if float(qa @ qb) >= 0 else -qb
    return {
        "SLERP": lambda s: quat.slerp(qa, qb, s),
        "Euler XYZ": lambda s: quat.from_euler(ea + s[:, None] * de, "XYZ"),
        "joints": lambda s: gimbal.forward(ta + s[:, None] * (tb - ta)),
        "NLERP": lambda s: quat.normalize((1 - s)[:, None] * qa + s[:, None] * qb_near),
    }


def slerp(lab: Lab) -> LessonResult:
    """SLERP against three other interpolations, on the gimbal; see the module docstring."""
    res = LessonResult("slerp", "Interpolation: SLERP vs Euler angles vs joints vs NLERP")
    qa = quat.from_euler(np.radians([-50, 15, 20]), "ZYX")
    qb = quat.from_euler(np.radians([70, 35, -40]), "ZYX")
    L = float(quat.angle(qa, qb))
    v = quat.delta_body(qa, qb)
    res.say(
        f"q_a = ZYX(−50°, 15°, 20°) = {fmt_q(qa)},  q_b = ZYX(70°, 35°, −40°) = {fmt_q(qb)}",
        f"v = 2 log(q_a⁻¹ q_b) = {L * 180 / math.pi:.2f}° about {np.round(v / L, 4).tolist()};"
        "  SLERP q(t) = q_a exp(t v / 2)",
        "(the lecture writes SLERP's linear case p(t) = (1−t)p(0) + p(1): the t is missing, "
        "(1−t)p(0) + t p(1); and it leaves out the sign flip when q_a·q_b < 0, without which "
        "SLERP takes the long way round)",
        "Euler XYZ: the angles of from_euler(…, 'XYZ') (upper case, scipy's rule: intrinsic, about "
        "the moving x, then y′, then z″), each interpolated on its own the short way round",
    )
    gimbal, limits = lab.config.gimbal(), lab.config.motion_limits()
    paths = {k: SampledPath(f, L) for k, f in _methods(lab, qa, qb).items()}
    theta0 = np.zeros(3)
    segments: list[Segment] = []
    t = 0.0

    def add(kind: str, path: object, grid: object, law: object, name: str) -> None:
        nonlocal t, theta0
        q_end = tuple(grid.q[-1].tolist())  # type: ignore[attr-defined]
        theta0 = grid.theta[-1]  # type: ignore[attr-defined]
        segments.append(
            Segment(
                "move",
                t,
                t + law.duration,
                (len(segments),),
                None,
                q_end,  # type: ignore[attr-defined]
                tuple(theta0.tolist()),
                path,
                law,
                grid,
                usage_of(law, grid, limits),
            )
        )  # type: ignore[arg-type]
        t += law.duration  # type: ignore[attr-defined]
        segments.append(
            Segment("hold", t, t + lab.hold, (len(segments),), name, q_end, tuple(theta0.tolist()))
        )
        t += lab.hold

    def geodesic(q_from: Array, q_to: Array, name: str) -> None:
        path = SlerpPath.between(q_from, q_to)
        grid = sample_path(path, gimbal, theta0)
        add("move", path, grid, time_law(grid, limits), name)

    # One duration for all four: the law that keeps the most demanding path within every limit.
    ta = gimbal.inverse(qa)
    grids = {k: sample_path(p, gimbal, ta) for k, p in paths.items()}
    probe = min_jerk_law(1.0, L)
    scale = 1.0
    for grid in grids.values():
        u = usage_of(probe, grid, limits)
        scale = max(
            scale,
            u.angular_velocity,
            *u.joint_velocity,
            math.sqrt(u.angular_acceleration),
            *np.sqrt(u.joint_acceleration),
        )
    duration = 1.05 * scale
    law = min_jerk_law(duration, L)
    res.say(
        f"the same time law for all four: minimum jerk over {duration:.2f} s "
        "(the most demanding path at its limit)"
    )
    geodesic(np.asarray(quat.identity()), qa, "start")
    names = list(paths)
    for i, name in enumerate(names):
        add("move", paths[name], sample_path(paths[name], gimbal, theta0), law, name)
        if i < len(names) - 1:
            geodesic(qb, qa, f"back {i}")
    traj = Trajectory(segments, gimbal, limits, tuple(quat.identity().tolist()), (0.0, 0.0, 0.0))
    run = lab.run_trajectory("slerp", traj)
    res.log = run.log_path

    tt = run.log["t"]
    ach = run.column_q("achieved")
    seg_col = run.log["segment"].astype(int)
    dt = float(np.median(np.diff(tt)))
    meas_speed = np.degrees(np.concatenate([[0.0], quat.angle(ach[1:], ach[:-1])])) / dt
    plan_speed = np.degrees(np.linalg.norm(traj.sample(tt).omega, axis=1))
    # The servos trail the plan by a lag (their P-only position loop): fit it once, on SLERP,
    # so the measured speed can be set against the law's ṡ at the time the payload got there.
    i_slerp = next(k for k, s in enumerate(segments) if s.path is paths["SLERP"])
    rows = np.flatnonzero(seg_col == i_slerp)
    t_in = tt[rows] - segments[i_slerp].t0
    lags = np.arange(0.0, 0.2, 0.0025)
    cost = [
        np.sum((meas_speed[rows] - np.degrees(law.sample(t_in - dt / 2 - d)[1])) ** 2) for d in lags
    ]
    lag = float(lags[int(np.argmin(cost))])
    res.values["lag_s"] = lag
    curves = {}
    res.say(
        f"{'path':10s} {'turned (plan / measured)':>26s} {'peak |ω| plan / meas':>22s} "
        f"{'|ω|/(L ṡ) plan':>15s} {'measured*':>12s}  end vs q_b (measured)"
    )
    for name in names:
        i = next(k for k, s in enumerate(segments) if s.path is paths[name])
        rows = np.flatnonzero(seg_col == i)
        seg = segments[i]
        tau = (tt[rows] - seg.t0) / seg.duration
        _, ud, _ = law.sample(tt[rows] - seg.t0)
        mid = (tau > 0.1) & (tau < 0.9)
        # Measured speed at tick k is over (k−1, k]: compare with the law half a tick earlier.
        _, ud_half, _ = law.sample(tt[rows] - seg.t0 - dt / 2 - lag)
        ratio = meas_speed[rows][mid] / np.degrees(ud_half[mid])
        turned_plan = float(np.sum(plan_speed[rows]) * dt)
        turned_meas = float(np.sum(meas_speed[rows]) * dt)
        wn = np.linalg.norm(paths[name].rate(np.linspace(0, L, 400)), axis=1)
        end = run.poses[name].angle_to(qb)
        # The measured ratio over a 9-tick running mean: single-tick speeds jitter by a few %
        # in the dead band, enough to hide what the plan shows.
        smooth = np.convolve(ratio, np.ones(9) / 9, mode="valid")
        res.say(
            f"{name:10s} {turned_plan:11.2f}° / {turned_meas:7.2f}°    "
            f"{plan_speed[rows].max():8.2f} / {meas_speed[rows].max():6.2f}°/s "
            f"{wn.min():7.3f}–{wn.max():.3f} {smooth.min():6.3f}–{smooth.max():.3f}   {end:.3f}°"
        )
        res.values[f"{name}_plan_ratio"] = (float(wn.min()), float(wn.max()))
        res.check(f"{name}: end pose vs q_b", 0.0, end)
        res.check(f"{name}: angle turned, measured vs plan", turned_plan, turned_meas, 2.0)
        if name == "SLERP":
            res.check(
                "SLERP: spread of |w(u)| along the path",
                0.0,
                float(np.ptp(wn)),
                1e-3,
                "",
                "library",
            )
        res.values[f"{name}_rate_spread"] = float(np.ptp(wn))
        plan_ratio = plan_speed[rows][mid] / np.degrees(ud[mid])
        curves[name] = (tau, plan_speed[rows], meas_speed[rows], rows, ratio, tau[mid], plan_ratio)
    for name in ("SLERP", "NLERP"):
        _, _, _, _, ratio, _, plan_ratio = curves[name]
        # A 9-tick running mean: the dead band makes single-tick speeds jitter by a few %.
        smooth = np.convolve(ratio, np.ones(9) / 9, mode="valid")
        rms = float(np.sqrt(np.mean((smooth - plan_ratio[4:-4]) ** 2)))
        res.check(f"{name}: measured |ω|/(L ṡ) vs plan (RMS)", 0.0, rms, 0.05, "")
        res.values[f"{name}_measured_ratio_range"] = float(np.ptp(smooth))
    res.check(
        "SLERP: |ω|/(L ṡ) measured range (constant speed: 0)",
        0.0,
        res.values["SLERP_measured_ratio_range"],
        0.1,
        "",
    )
    if lag > 0:
        when = f"ṡ {lag * 1000:.1f} ms earlier (the servos' lag left after the goal's lead)"
    else:
        when = "ṡ at the same instant (the goal's lead cancels the servos' lag)"
    res.say(f"* measured |ω| over 9 ticks, against {when}")
    res.say(
        "SLERP turns at a constant rate along its path (|ω|/(L ṡ) = 1) and turns the least: it "
        "is the geodesic. The Euler-angle and joint paths go further; NLERP follows the same "
        f"great circle ({math.degrees(L):.2f}°) but not at a constant rate: slower "
        "at the ends, faster in the middle."
    )

    fig = pictures.figure(1, 1, "", size=(17, 5.4))[0]
    fig.clf()
    fig.suptitle(
        "The same two orientations, four interpolations, one time law s(t), "
        "on the gimbal (lines: plan, dots/dashes: measured payload)"
    )
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    pictures.unit_sphere(ax)
    for name in names:
        rows = curves[name][3]
        planned = quat.rotate(paths[name].orientation(np.linspace(0, L, 200)), [1.0, 0, 0])
        # NLERP's path is SLERP's great circle: drawn thinner, dashed, so SLERP's shows through.
        same = name == "NLERP"
        ax.plot(
            *planned.T,
            color=COLOURS[name],
            lw=1.2 if same else 2.5,
            ls="--" if same else "-",
            zorder=3 if same else 2,
            label=f"{name}: nose (x) path" + (" (SLERP's circle)" if same else ""),
        )
        up = quat.rotate(paths[name].orientation(np.linspace(0, L, 200)), [0, 0, 1.0])
        ax.plot(*up.T, color=COLOURS[name], lw=1.2, ls=":")
        got = quat.rotate(ach[rows][::4], [1.0, 0, 0])
        ax.scatter(*got.T, color=COLOURS[name], s=6)
    ax.plot([], [], "k:", label="z axis paths (dotted)")
    ax.set_title("payload axes on the unit sphere", fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    ax = fig.add_subplot(1, 3, 2)
    for name in names:
        tau, plan_s, meas_s, *_ = curves[name]
        ax.plot(
            tau * duration, plan_s, color=COLOURS[name], lw=2.5, alpha=0.5, label=f"{name} plan"
        )
        ax.plot(
            tau * duration, meas_s, color=COLOURS[name], lw=1, ls="--", label=f"{name} measured"
        )
    ax.set_xlabel("time into the move [s]"), ax.set_ylabel("angular speed |ω| [°/s]")
    ax.set_title("angular speed over time", fontsize=10)
    ax.legend(fontsize=7, ncol=2)
    ax = fig.add_subplot(1, 3, 3)
    for name in names:
        _, _, _, _, ratio, tau_mid, plan_ratio = curves[name]
        ax.plot(tau_mid, plan_ratio, color=COLOURS[name], lw=2.5, alpha=0.5, label=f"{name} plan")
        ax.plot(tau_mid, ratio, color=COLOURS[name], lw=1, ls="--", label=f"{name} measured")
    ax.axhline(1.0, color="k", lw=0.6, ls=":")
    ax.set_xlabel("fraction of the move (s)")
    ax.set_ylabel("|ω| / (L ṡ)" + (f"  (measured: lag {lag * 1000:.1f} ms removed)" if lag else ""))
    ax.set_title(f"speed per unit of s, L = {math.degrees(L):.1f}°: SLERP stays at 1", fontsize=10)
    ax.legend(fontsize=8)
    res.pictures.append(pictures.save(fig, lab.path("slerp.png")))
    return res
