"""Gimbal lock: the middle ring toward 90°, the same small payload turn each time, and what the
joints and the planner make of it.

For the z-y-x gimbal at joints (θ₁, θ₂, θ₃) the world angular velocity is ω = J θ̇ with columns
z, R_z(θ₁) y, R_z(θ₁) R_y(θ₂) x; |det J| = |cos θ₂| (``Gimbal.singularity_measure``). A turn
about world x with the nose pitched down by θ₂ needs θ̇₁ = θ̇₃ ≈ |ω| / cos θ₂: at 88° that is
29× the payload's rate. The planner caps every joint speed, so it slows the payload down there.
"""

from __future__ import annotations

import math

import numpy as np

from controller.lessons import pictures
from controller.lessons.lab import Lab, fmt_v
from controller.lessons.result import LessonResult

#: The payload's angular speed limit this lesson sets [°/s] (the gimbal_lock tour's).
PAYLOAD_LIMIT_DEG_S = 45.0


def gimbal_lock(lab: Lab) -> LessonResult:
    """Approach the lock in steps; at each, turn the payload 10° about world x."""
    res = LessonResult("gimbal-lock", "Gimbal lock: the middle ring toward ±90°")
    pitches = (60.0, 80.0, 88.0) if lab.quick else (45.0, 70.0, 80.0, 85.0, 88.0)
    gimbal = lab.config.gimbal()
    joint_limit = math.degrees(min(lab.config.motion_limits().joint_velocity))
    limit_v = min(PAYLOAD_LIMIT_DEG_S, joint_limit)
    waypoints = []
    for p in pitches:
        waypoints.append(
            {"name": f"pitch {p:g}", "euler": {"seq": "ZYX", "deg": [0, p, 0]}, "hold": lab.hold}
        )
        waypoints.append(
            {"name": f"pitch {p:g} + x 10", "relative": True, "compose": ["x 10"], "hold": lab.hold}
        )
    waypoints.append({"name": "home", "quat": [1, 0, 0, 0], "hold": lab.hold})
    limits = {"max_angular_velocity_deg_s": PAYLOAD_LIMIT_DEG_S}
    run = lab.run_tour("gimbal-lock", {"limits": limits, "waypoint": waypoints})
    res.log = run.log_path
    res.say(
        "(beyond the lecture, which stops at Euler angles: what their singularity does to a "
        "gimbal that follows a quaternion plan)",
        "J θ̇ = ω, columns z, R_z(θ₁) y, R_z(θ₁)R_y(θ₂) x;  |det J| = |cos θ₂| → 0 at θ₂ = ±90°",
        f"limits: payload {PAYLOAD_LIMIT_DEG_S:g}°/s, every joint {joint_limit:g}°/s",
        f"{'pitch':>6s} {'|cos θ₂|':>9s} {'θ̇ per 1°/s about x':>22s} {'10° takes':>10s} "
        f"{'peak |ω| plan':>14s} {'peak joint plan / meas':>23s}",
    )
    t = run.log["t"]
    seg_col = run.log["segment"].astype(int)
    meas = run.column_joints("meas")
    # Joint speed from the quantised encoder over ±2 ticks (one tick of 0.088° per 10 ms step is
    # already 8.8°/s of noise on a single difference).
    meas_speed = np.degrees(np.abs(np.gradient(meas, t, axis=0)))
    k = 2
    meas_speed[k:-k] = (
        np.degrees(np.abs(meas[2 * k :] - meas[: -2 * k])) / (t[2 * k :] - t[: -2 * k])[:, None]
    )
    plan_all = run.trajectory.sample(t)
    table = []
    previous_duration = 0.0
    for p in pitches:
        i = next(
            n
            for n, s in enumerate(run.trajectory.segments)
            if s.kind == "move" and s.name == f"pitch {p:g} + x 10"
        )
        seg = run.trajectory.segments[i]
        theta = np.radians([0.0, p, 0.0])
        per_unit = gimbal.joint_rates(theta, [1.0, 0.0, 0.0])  # rad/s per rad/s
        rows = np.flatnonzero(seg_col == i)
        peak_w = float(np.degrees(np.linalg.norm(plan_all.omega[rows], axis=1)).max())
        peak_plan = np.degrees(seg.peak_joint_speed)
        peak_meas = meas_speed[rows].max(axis=0)
        measure = float(gimbal.singularity_measure(theta))
        res.say(
            f"{p:5g}° {measure:9.4f} {fmt_v(np.abs(per_unit), 2):>22s} {seg.duration:8.2f} s "
            f"{peak_w:11.2f}°/s {max(peak_plan):10.1f} / {max(peak_meas[[0, 2]]):5.1f}°/s"
        )
        pose = run.poses[f"pitch {p:g} + x 10"]
        # Solving J θ̇ = x at (0, θ₂, 0): θ̇₃ = 1/cos θ₂, θ̇₁ = tan θ₂ (per unit payload rate).
        res.check(
            f"pitch {p:g}°: |θ̇₃| per unit |ω| = 1/cos θ₂",
            1 / measure,
            abs(per_unit[2]),
            1e-6,
            "",
            "library",
        )
        res.check(
            f"pitch {p:g}°: |θ̇₁| per unit |ω| = tan θ₂",
            math.tan(math.radians(p)),
            abs(per_unit[0]),
            1e-6,
            "",
            "library",
        )
        res.check(f"pitch {p:g}°: pose after x 10 vs plan", 0.0, pose.error_deg)
        res.check(
            f"pitch {p:g}°: peak outer joint speed measured vs plan",
            float(peak_plan[0]),
            float(peak_meas[0]),
            max(6.0, 0.15 * peak_plan[0]),
            "°/s",
        )
        res.check(
            f"pitch {p:g}°: the planner slows down (10° takes longer than before)",
            0.0,
            max(0.0, previous_duration - seg.duration),
            1e-9,
            "s",
            "plan",
        )
        res.values[f"duration_{p:g}"] = seg.duration
        res.values[f"peak_omega_{p:g}"] = peak_w
        table.append((p, measure, seg.duration, peak_w, peak_plan, peak_meas))
        previous_duration = seg.duration
        needed = limit_v / measure
        res.values[f"needed_joint_speed_{p:g}"] = needed
    # The rates per 1°/s above are those where each turn starts. An x turn from near the lock
    # leaves it as it goes (|cos θ₂| grows along it) and the joints' rates per unit ω fall, so
    # the planner speeds up on the way, every joint within its limit throughout.
    last = next(
        n
        for n, s in enumerate(run.trajectory.segments)
        if s.kind == "move" and s.name == f"pitch {pitches[-1]:g} + x 10"
    )
    rows = np.flatnonzero(seg_col == last)
    omega = np.degrees(np.linalg.norm(plan_all.omega[rows], axis=1))
    measures = np.asarray(gimbal.singularity_measure(plan_all.joints[rows]))
    at_peak, start = float(measures[int(np.argmax(omega))]), float(measures[0])
    res.check(
        f"pitch {pitches[-1]:g}° + x 10: its peak |ω| comes away from the lock (|cos θ₂| there "
        "minus at the start, if less)",
        0.0,
        max(0.0, start - at_peak),
        1e-12,
        "",
        "plan",
    )
    res.say(
        f"at {pitches[-1]:g}° a {limit_v:g}°/s payload turn would need "
        f"{res.values[f'needed_joint_speed_{pitches[-1]:g}']:.0f}°/s of the outer and inner joints:"
        f" the planner starts it at most {joint_limit:g} · |cos θ₂| = "
        f"{joint_limit * table[-1][1]:.1f}°/s. The turn leaves the lock as it goes (|cos θ₂| "
        f"{start:.4f} at its start, {at_peak:.4f} where it is fastest), so it speeds up on the "
        f"way, to {table[-1][3]:.1f}°/s, every joint within {joint_limit:g}°/s: the rates per "
        "1°/s in the table (tan θ₂, 1/cos θ₂) are those where each turn starts",
    )
    fig, axes = pictures.figure(
        3,
        1,
        "Gimbal lock: the same 10° payload turn about world x, ever nearer pitch 90°",
        size=(11, 10),
    )
    ax = axes[0]
    ax.plot(t, np.abs(np.cos(plan_all.joints[:, 1])), "k", label="|cos θ₂| (plan): 1 far, 0 locked")
    ax.plot(
        t,
        np.degrees(np.linalg.norm(plan_all.omega, axis=1)) / PAYLOAD_LIMIT_DEG_S,
        color="tab:purple",
        label=f"payload |ω| / {PAYLOAD_LIMIT_DEG_S:g}°/s (plan)",
    )
    ax.set_ylabel("fraction"), ax.set_ylim(0, 1.1)
    ax.legend(fontsize=8, loc="lower left")
    ax = axes[1]
    for j, (name, c) in enumerate(
        zip(("outer", "middle", "inner"), ("tab:orange", "tab:cyan", "tab:olive"), strict=True)
    ):
        ax.plot(
            t,
            np.degrees(np.abs(plan_all.joint_velocity[:, j])),
            color=c,
            lw=2.5,
            alpha=0.4,
            label=f"{name} planned",
        )
        ax.plot(t, meas_speed[:, j], color=c, lw=0.8, ls="--", label=f"{name} measured")
    ax.axhline(joint_limit, color="k", ls=":", label=f"joint limit {joint_limit:g}°/s")
    ax.set_xlabel("time [s]"), ax.set_ylabel("joint speed [°/s]")
    ax.legend(fontsize=7, ncol=4, loc="upper left")
    ax = axes[2]
    x = np.arange(len(table))
    ax.bar(
        x - 0.2,
        [row[2] for row in table],
        0.4,
        color="tab:blue",
        label="time the planner takes for 10° [s]",
    )
    ax.bar(
        x + 0.2,
        [row[3] / 10 for row in table],
        0.4,
        color="tab:purple",
        label="its peak payload speed [10°/s]",
    )
    ax.set_xticks(x, [f"pitch {row[0]:g}°\n|cos θ₂| = {row[1]:.3f}" for row in table])
    ax.set_ylabel("s  /  10°/s")
    ax.legend(fontsize=8)
    res.pictures.append(pictures.save(fig, lab.path("gimbal-lock.png")))
    return res
