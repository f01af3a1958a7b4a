"""Lessons 6-11 of the lecture: composition, the tangent space, the double cover, exp/log, the
rotation vector between two orientations, Euler angles. Each runs on the gimbal.

Conventions as :mod:`controller.quaternion`: (w, x, y, z), Hamilton product, active rotations,
world angular velocity ω = 2 q̇ q⁻¹ (vector part), body ω_b = 2 q⁻¹ q̇. Degrees in the text.
"""

from __future__ import annotations

import math

import numpy as np

from controller import quaternion as quat
from controller.lessons import pictures
from controller.lessons.basics import X, Y, Z, _wp
from controller.lessons.compose import compose_lab
from controller.lessons.lab import Lab, LabRun, fmt_q, fmt_v
from controller.lessons.result import POSE_TOLERANCE_DEG, LessonResult
from controller.quaternion import Quaternion


def composition(lab: Lab) -> LessonResult:
    """p₂ = q₂ (q₁ p q₁⁻¹) q₂⁻¹ = (q₂ q₁) p (q₂ q₁)⁻¹, and q₂ q₁ ≠ q₁ q₂ on the gimbal."""
    q1 = Quaternion.from_axis_angle(X, math.pi / 2)
    q2 = Quaternion.from_axis_angle(Y, math.pi / 2)
    twice = q2.rotate(q1.rotate(X))
    once = (q2 * q1).rotate(X)
    res = compose_lab(lab, ["x 90", "y 90"], "world", render=False, name="composition")
    res.name, res.title = "composition", "Composition: rotating p by q₁ and then by q₂ is q₂ q₁"
    res.lines[:0] = [
        f"q₁ = 90° about x = {q1}, q₂ = 90° about y = {q2}",
        f"p = nose (1, 0, 0): q₂ (q₁ p q₁⁻¹) q₂⁻¹ = {fmt_v(twice, 4)}, "
        f"(q₂ q₁) p (q₂ q₁)⁻¹ = {fmt_v(once, 4)}",
        f"q₂ q₁ = {q2 * q1},  q₁ q₂ = {q1 * q2}",
        "(the lecture's slide writes the left side as q₂ = q₂(q₁pq₁⁻¹)q₂⁻¹: it is p₂, the vector "
        "turned twice, not q₂)",
    ]
    res.check(
        "twice rotated vs rotated by q₂ q₁",
        0.0,
        float(np.abs(twice - once).max()),
        1e-12,
        "",
        "library",
    )
    return res


def _rates(run: LabRun) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Measured q (N, 4) on one side of S³, its central-difference q̇ (N, 4) [1/s], and t."""
    t = run.log["t"]
    q = run.column_q("achieved")
    # The sensor's sign is arbitrary per tick: make the samples continuous before differencing.
    flips = np.concatenate([[1.0], np.cumprod(np.sign(np.sum(q[1:] * q[:-1], axis=1)))])
    q = q * flips[:, None]
    return q, np.gradient(q, t, axis=0), t


def tangent_space(lab: Lab) -> LessonResult:
    """q·q = 1 makes every velocity q̇ tangent (q·q̇ = 0); q⁻¹ q̇ has w = 0: the Lie algebra."""
    res = LessonResult("tangent-space", "Tangent space of S³ and the Lie algebra (w = 0)")
    axis = np.array([1.0, 0.0, 1.0]) / math.sqrt(2)
    q_end = quat.from_axis_angle(axis, math.radians(60))
    run = lab.run_tour("tangent-space", {"waypoint": [_wp("end", q_end, lab.hold)]})
    res.log = run.log_path
    q, qd, t = _rates(run)
    speed = np.linalg.norm(qd, axis=1)
    moving = speed > 0.2 * speed.max()
    tangent = np.abs(np.sum(q * qd, axis=1))[moving] / speed[moving]
    body = quat.multiply(quat.conjugate(q), qd)  # q⁻¹ q̇ = (0, ω_b / 2)
    w_rel = np.abs(body[moving, 0]) / np.linalg.norm(body[moving], axis=1)
    k = int(np.argmax(speed))
    omega_world = 2 * quat.multiply(qd[k], quat.conjugate(q[k]))[1:]
    omega_body = 2 * body[k, 1:]
    # w of q⁻¹q̇ is q·q̇ itself (the scalar part of q* q̇ is the 4-D dot product): the same
    # number, so it is shown once; the body rate's direction is a second measurement.
    identity = float(np.abs(body[:, 0] - np.sum(q * qd, axis=1)).max())
    body_err = math.degrees(
        math.acos(min(1.0, abs(float(omega_body @ axis)) / float(np.linalg.norm(omega_body))))
    )
    plan = run.trajectory.sample(t[k])
    planned = plan.omega[0]
    dir_err = math.degrees(
        math.acos(min(1.0, float(omega_world @ axis / np.linalg.norm(omega_world))))
    )
    res.say(
        "|q|² = 1 for all t  ⇒  d/dt (q·q) = 2 q·q̇ = 0: every velocity is tangent to S³",
        "at the identity q = (1, 0, 0, 0): q·q̇ = ẇ = 0, so tangent vectors are (0, v): pure",
        "quaternions, the Lie algebra ℝ³. Elsewhere q⁻¹ q̇ = (0, ω_body/2) brings them back there.",
        f"on the gimbal: 60° about {fmt_v(axis, 3)}; from the payload sensor at 100 Hz:",
        f"    max |q·q̇| / |q̇| while moving = {tangent.max():.2e}",
        f"    the w of q⁻¹q̇ is that same number (w of q* q̇ = q·q̇; |q⁻¹q̇| = |q̇|): "
        f"{w_rel.max():.2e}, one identity, not a second confirmation",
        f"    at peak speed: ω = 2 q̇ q⁻¹ = {fmt_v(np.degrees(omega_world), 2, '°/s')}, planned "
        f"{fmt_v(np.degrees(planned), 2, '°/s')}; in the body, 2 q⁻¹q̇ = "
        f"{fmt_v(np.degrees(omega_body), 2, '°/s')} (a turn about a fixed axis: the same axis "
        "in the payload's frame)",
    )
    res.check("max |q·q̇|/|q̇| (tangent) ×100", 0.0, 100 * tangent.max(), 1.0, "%")
    res.check("w(q*q̇) − q·q̇, the identity (max)", 0.0, identity, 1e-12, "", "library")
    res.check("direction of measured body ω vs the axis", 0.0, body_err, 2.0)
    res.check("direction of measured ω vs the axis", 0.0, dir_err, 2.0)
    res.check(
        "measured |ω| at peak vs plan",
        float(np.degrees(np.linalg.norm(planned))),
        float(np.degrees(np.linalg.norm(omega_world))),
        5.0,
        "°/s",
    )
    fig, axes = pictures.figure(
        1, 2, "Tangent space: velocities of a unit quaternion", size=(12, 4.6)
    )
    ax = axes[0]
    ax.plot(t, np.sum(q * qd, axis=1), "k", lw=2, label="q·q̇ (measured) = 0: tangent to S³")
    for i, c in enumerate("wxyz"):
        ax.plot(
            t,
            2 * body[:, i],
            color=("0.5", *pictures.AXIS_COLOURS)[i],
            ls="--" if i == 0 else "-",
            label=f"2 q⁻¹q̇, {c} component",
        )
    ax.set_xlabel("time [s]"), ax.set_ylabel("[1/s] (ω_body components are rad/s)")
    ax.set_title("measured: 2 q⁻¹ q̇ = (0, ω_body): w stays 0")
    ax.legend(fontsize=7)
    ax = axes[1]
    plan_all = run.trajectory.sample(t)
    ax.plot(
        t, np.degrees(np.linalg.norm(plan_all.omega, axis=1)), lw=3, alpha=0.4, label="|ω| planned"
    )
    ax.plot(t, np.degrees(np.linalg.norm(2 * body[:, 1:], axis=1)), "--", label="|ω| measured")
    ax.set_xlabel("time [s]"), ax.set_ylabel("angular speed [°/s]")
    ax.set_title("the tangent vector's length is the angular speed / 2")
    ax.legend(fontsize=8)
    res.pictures.append(pictures.save(fig, lab.path("tangent-space.png")))
    return res


def double_cover(lab: Lab) -> LessonResult:
    """q and −q: one pose (two points of S³); 360° ends at −q, 720° at +q (the belt trick)."""
    res = LessonResult("double-cover", "Antipodal equivalence and the double cover: q ≡ −q")
    q = Quaternion.from_axis_angle([1, 1, 1], math.radians(120))
    p = np.array([1.0, 0.0, 0.0])
    res.say(
        f"q = {q}, −q = {-q}",
        f"    q p q⁻¹ = {fmt_v(q.rotate(p), 4)}, (−q) p (−q)⁻¹ = {fmt_v((-q).rotate(p), 4)}",
    )
    res.check(
        "q p q⁻¹ vs (−q) p (−q)⁻¹",
        0.0,
        float(np.abs(q.rotate(p) - (-q).rotate(p)).max()),
        1e-12,
        "",
        "library",
    )
    steps = [
        {
            "relative": True,
            "axis_angle": {"axis": [1, 0, 0], "deg": 90},
            "name": f"{90 * k}°",
            "hold": lab.hold if k in (4, 8) else 0.0,
        }
        for k in range(1, 9)
    ]
    run = lab.run_tour(
        "double-cover",
        {
            "waypoint": [
                _wp("q", q.array, lab.hold),
                _wp("-q", (-q).array, lab.hold),
                _wp("home", quat.identity(), lab.hold),
                *steps,
            ]
        },
    )
    res.log = run.log_path
    a, b = run.poses["q"], run.poses["-q"]
    moved = math.degrees(float(quat.angle(a.measured, b.measured)))
    res.say(
        "on the gimbal: go to q, then to −q (shortest): the planner sees a 0° move",
        f"    measured at q:  {fmt_q(a.measured)};  at −q: {fmt_q(b.measured)}  "
        f"(the same pose: {moved:.3f}° apart)",
    )
    res.check("measured pose at q vs at −q", 0.0, moved)
    for name, w in (("360°", -1.0), ("720°", 1.0)):
        pose = run.poses[name]
        fk_w = float(quat.from_axis_angle(X, pose.joints[2])[0])  # FK of the measured roll joint
        res.say(
            f"after {name} about x: planned q (continuous on S³) = {fmt_q(pose.planned)}, "
            f"measured roll joint {math.degrees(pose.joints[2]):.2f}°",
            f"    FK of the measured joints: w = {fk_w:+.4f}; payload pose "
            f"{pose.angle_to(quat.identity()):.3f}° from home (looks like home either way)",
        )
        res.check(f"planned w after {name}", w, pose.planned[0], 1e-6, "", "plan")
        res.check(f"w of FK(measured joints) after {name}", w, fk_w, 1e-3, "")
        res.check(f"measured pose after {name} vs home", 0.0, pose.angle_to(quat.identity()))
        res.values[f"w_after_{name[:-1]}"] = float(pose.planned[0])
    res.say("q = −1 after one turn: the belt is still twisted; only 720° is +1 on S³ again.")
    t = run.log["t"]
    plan_q = run.column_q("plan")
    fk_q = run.column_q("fk")
    start = run.poses["home"].t
    sel = t >= start - 0.5
    fig, axes = pictures.figure(
        2, 1, "Double cover: two full turns about x (the belt trick)", size=(10, 7.5)
    )
    ax = axes[0]
    for i, c in enumerate("wx"):
        ax.plot(
            t[sel],
            plan_q[sel, i],
            lw=3,
            alpha=0.4,
            color=("k", "tab:red")[i],
            label=f"{c} planned (continuous on S³)",
        )
        ax.plot(
            t[sel],
            fk_q[sel, i],
            "--",
            color=("k", "tab:red")[i],
            label=f"{c} of FK(measured joints)",
        )
    for name in ("360°", "720°"):
        pose = run.poses[name]
        ax.annotate(
            f"{name}: w = {pose.planned[0]:+.0f}",
            (pose.t, pose.planned[0]),
            xytext=(pose.t - 3, 0.0),
            arrowprops={"arrowstyle": "->"},
        )
    ax.set_ylabel("quaternion component"), ax.set_ylim(-1.1, 1.1)
    ax.legend(fontsize=8, loc="lower left")
    ax = axes[1]
    meas = run.column_joints("meas")
    ax.plot(t[sel], np.degrees(meas[sel, 2]), color="tab:olive", label="roll joint, measured")
    ax.plot(
        t[sel],
        [run.poses["home"].angle_to(x) for x in run.column_q("achieved")[sel]],
        color="tab:purple",
        label="payload angle from home [°] (sensor)",
    )
    ax.set_yticks(range(0, 721, 90))
    ax.set_xlabel("time [s]"), ax.set_ylabel("angle [°]")
    ax.legend(fontsize=8)
    res.pictures.append(pictures.save(fig, lab.path("double-cover.png")))
    return res


def exp_log(lab: Lab) -> LessonResult:
    """exp(n̂ θ/2) = q and log q = n̂ θ/2: a geodesic from 1 is a straight line in the algebra."""
    res = LessonResult("exp-log", "Exponential and logarithmic maps: exp(n̂ θ/2) = q")
    n = np.array([0.0, 1.0, 1.0]) / math.sqrt(2)
    theta = math.radians(100)
    tau = n * theta / 2
    q = quat.exp(tau)
    res.say(
        f"τ = n̂ θ/2 with n̂ = {fmt_v(n, 4)}, θ = 100°: τ = {fmt_v(tau, 4)} rad",
        f"    exp(τ) = (cos|τ|, τ̂ sin|τ|) = {fmt_q(q)}",
        f"    log(exp(τ)) = {fmt_v(quat.log(q), 4)};  rotation vector 2 log q = "
        f"{fmt_v(np.degrees(quat.to_rotvec(q)), 2, '°')}",
        "    (the lecture's log(e^{n̂θ}) = n̂θ holds for θ <= π only: past it, log gives the "
        "other way round; e.g. log(e^{n̂·200°}) = "
        f"{fmt_v(np.degrees(quat.log(quat.exp(n * math.radians(200)))), 1, '°')}, "
        "160° about −n̂)",
    )
    res.check(
        "|log(exp τ) − τ|", 0.0, float(np.linalg.norm(quat.log(q) - tau)), 1e-12, "rad", "library"
    )
    run = lab.run_tour("exp-log", {"waypoint": [_wp("q", q, lab.hold)]})
    res.log = run.log_path
    meas = run.column_q("achieved")
    meas = np.where(meas[:, :1] < 0, -meas, meas)
    rv = np.degrees(2 * quat.log(meas))
    off_line = np.linalg.norm(rv - np.outer(rv @ n, n), axis=1)
    m = run.poses["q"].measured
    m = m if m[0] >= 0 else -m
    res.say(
        f"measured payload q = {fmt_q(m)}: log q = {fmt_v(quat.log(m), 4)} rad "
        f"(|log q| = {math.degrees(float(np.linalg.norm(quat.log(m)))):.3f}° = θ/2)",
        "    along the move 2 log q stays on the line through 0 along n̂: "
        f"max {off_line.max():.3f}° off",
    )
    res.check(
        "θ/2 = |log q| measured",
        50.0,
        math.degrees(float(np.linalg.norm(quat.log(m)))),
        POSE_TOLERANCE_DEG / 2,
    )
    res.check("measured 2 log q off the line n̂ (max)", 0.0, float(off_line.max()), 1.0)
    fig = pictures.figure(1, 2, "", size=(12, 5))[0]
    fig.clf()
    fig.suptitle("exp/log: the move from the identity is the straight line t τ in the Lie algebra")
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    plan_rv = np.degrees(2 * quat.log(run.column_q("plan")))
    ax.plot(*plan_rv.T, lw=4, alpha=0.4, label="2 log q(t), planned")
    ax.plot(*rv.T, "--", color="tab:purple", label="2 log q(t), measured")
    ax.scatter(*np.degrees(2 * tau), color="k", label="2τ = θ n̂")
    pictures.equal_scales(ax, np.vstack([plan_rv, rv, np.zeros(3)]))
    ax.set_xlabel("r_x [°]"), ax.set_ylabel("r_y [°]"), ax.set_zlabel("r_z [°]")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(1, 2, 2)
    t = run.log["t"]
    ax.plot(
        t,
        np.degrees(np.linalg.norm(quat.log(run.column_q("plan")), axis=1)),
        lw=3,
        alpha=0.4,
        label="|log q| planned = θ(t)/2",
    )
    ax.plot(t, np.degrees(np.linalg.norm(quat.log(meas), axis=1)), "--", label="|log q| measured")
    ax.set_xlabel("time [s]"), ax.set_ylabel("|log q| [°]")
    ax.legend(fontsize=8)
    res.pictures.append(pictures.save(fig, lab.path("exp-log.png")))
    return res


def deltas(lab: Lab) -> LessonResult:
    """Body delta q₂ = q₁ exp(v_b/2), world delta q₂ = exp(v_w/2) q₁; the lecture's
    q₂ = exp(log(q₁⁻¹q₂)) q₁ puts a body delta on the world side: right only if they commute."""
    res = LessonResult("deltas", "The rotation vector from q₁ to q₂: body vs world")
    q1 = quat.from_axis_angle(Z, math.pi / 2)
    q2 = quat.multiply(q1, quat.from_axis_angle(X, math.radians(60)))
    vb, vw = quat.delta_body(q1, q2), quat.delta_world(q1, q2)
    lecture = quat.multiply(quat.exp(vb / 2), q1)
    wrong = math.degrees(float(quat.angle(lecture, q2)))
    c1, c2 = quat.from_axis_angle(Z, 0.5), quat.from_axis_angle(Z, 1.4)
    c_ok = math.degrees(
        float(
            quat.angle(
                quat.multiply(quat.exp(quat.log(quat.multiply(quat.conjugate(c1), c2))), c1), c2
            )
        )
    )
    res.say(
        f"q₁ = 90° about z = {fmt_q(q1)}, q₂ = q₁ · (60° about body x) = {fmt_q(q2)}",
        f"    body  v_b = 2 log(q₁⁻¹ q₂) = {fmt_v(np.degrees(vb), 2, '°')}: q₂ = q₁ exp(v_b/2)",
        f"    world v_w = 2 log(q₂ q₁⁻¹) = {fmt_v(np.degrees(vw), 2, '°')}: q₂ = exp(v_w/2) q₁;"
        " v_w = q₁ v_b q₁⁻¹",
        f"    lecture: exp(log(q₁⁻¹ q₂)) q₁ = {fmt_q(lecture)}: {wrong:.3f}° from q₂",
        f"    (for commuting q₁, q₂, both about z, the lecture's formula is exact: {c_ok:.1e}°)",
    )
    res.check(
        "v_w vs q₁ v_b q₁⁻¹",
        0.0,
        float(np.abs(vw - quat.rotate(q1, vb)).max()),
        1e-12,
        "rad",
        "library",
    )
    res.check("lecture's formula with commuting q's", 0.0, c_ok, 1e-9, "°", "library")
    back = _wp("back at q1", q1, 0.0)
    run = lab.run_tour(
        "deltas",
        {
            "waypoint": [
                _wp("q1", q1, lab.hold),
                {
                    "name": "body",
                    "relative": True,
                    "frame": "body",
                    "rotvec_deg": np.degrees(vb).tolist(),
                    "hold": lab.hold,
                },
                back,
                {
                    "name": "world",
                    "relative": True,
                    "frame": "world",
                    "rotvec_deg": np.degrees(vw).tolist(),
                    "hold": lab.hold,
                },
                dict(back, name="again q1"),
                {
                    "name": "lecture",
                    "relative": True,
                    "frame": "world",
                    "rotvec_deg": np.degrees(vb).tolist(),
                    "hold": lab.hold,
                },
            ]
        },
    )
    res.log = run.log_path
    res.say("on the gimbal, from q₁ each time:")
    panels = []
    for key, label, lib in (
        ("body", "q₁ exp(v_b/2)", q2),
        ("world", "exp(v_w/2) q₁", q2),
        ("lecture", "exp(v_b/2) q₁ (lecture)", lecture),
    ):
        pose = run.poses[key]
        to_q2 = pose.angle_to(q2)
        res.say(f"    {label:26s} measured {fmt_q(pose.measured)}: {to_q2:7.3f}° from q₂")
        expected = 0.0 if key != "lecture" else wrong
        res.check(f"{label}: measured angle to q₂", expected, to_q2)
        panels.append((f"{label}\n{to_q2:.1f}° from q₂ (measured)", lib, pose.measured))
    res.values["lecture_error_deg"] = wrong
    res.pictures.append(
        pictures.poses_figure(
            lab.path("deltas.png"),
            "From q₁ = 90° about z to q₂ = q₁ · (60° about body x): which formula lands on q₂?"
            "  solid: library, dashed: measured",
            panels,
        )
    )
    return res


def _zyx_matrix(yaw: float, pitch: float, roll: float, lecture: bool = False) -> np.ndarray:
    """The lecture's Z₁Y₂X₃ matrix, c₁ = cos yaw, c₂ = cos pitch, c₃ = cos roll; entry (1,3) as
    corrected (s₁s₃ + c₁c₃s₂) or, with ``lecture``, as printed (s₁s₃ + c₁c₃c₂)."""
    c1, c2, c3 = math.cos(yaw), math.cos(pitch), math.cos(roll)
    s1, s2, s3 = math.sin(yaw), math.sin(pitch), math.sin(roll)
    return np.array(
        [
            [c1 * c2, c1 * s2 * s3 - c3 * s1, s1 * s3 + c1 * c3 * (c2 if lecture else s2)],
            [c2 * s1, c1 * c3 + s1 * s2 * s3, c3 * s1 * s2 - c1 * s3],
            [-s2, c2 * s3, c2 * c3],
        ]
    )


def euler_angles(lab: Lab) -> LessonResult:
    """ZYX (yaw, pitch, roll) to q = exp(a_z z/2) exp(a_y y/2) exp(a_x x/2); on this z-y-x gimbal
    the joints are these angles."""
    res = LessonResult("euler-angles", "Euler angles to a unit quaternion (ZYX)")
    deg = np.array([30.0, 20.0, 40.0])
    a = np.radians(deg)
    qz, qy, qx = (quat.from_axis_angle(e, v) for e, v in ((Z, a[0]), (Y, a[1]), (X, a[2])))
    q = quat.multiply(quat.multiply(qz, qy), qx)
    R_formula, R_lecture, R_lib = _zyx_matrix(*a), _zyx_matrix(*a, lecture=True), quat.to_matrix(q)
    res.say(
        f"yaw a_z = {deg[0]:g}°, pitch a_y = {deg[1]:g}°, roll a_x = {deg[2]:g}°",
        f"    q = exp(a_z z/2) exp(a_y y/2) exp(a_x x/2) = {fmt_q(q)}",
        f"    library from_euler(…, 'ZYX')              = {fmt_q(quat.from_euler(a, 'ZYX'))}",
        "    Z₁Y₂X₃ = [[c₁c₂, c₁s₂s₃ − c₃s₁, s₁s₃ + c₁c₃s₂], [c₂s₁, c₁c₃ + s₁s₂s₃, c₃s₁s₂ − c₁s₃],"
        " [−s₂, c₂s₃, c₂c₃]]",
        f"    entry (1,3): corrected s₁s₃ + c₁c₃s₂ = {R_formula[0, 2]:+.5f}, to_matrix(q) = "
        f"{R_lib[0, 2]:+.5f}; the lecture's s₁s₃ + c₁c₃c₂ = {R_lecture[0, 2]:+.5f} (a slip)",
    )
    res.check(
        "matrix formula (corrected) vs to_matrix(q)",
        0.0,
        float(np.abs(R_formula - R_lib).max()),
        1e-12,
        "",
        "library",
    )
    res.values["lecture_entry_error"] = float(abs(R_lecture[0, 2] - R_lib[0, 2]))
    # The lecture calls this product the "XYZ order" (x first, then y, then z, about fixed
    # axes). In scipy's rule, which this library follows, that is "xyz" (lower case: extrinsic)
    # with (a_x, a_y, a_z), or "ZYX" (upper case: intrinsic) with (a_z, a_y, a_x); "XYZ" is
    # another rotation altogether.
    xyz = a[::-1]  # (a_x, a_y, a_z)
    q_xyz, q_XYZ = quat.from_euler(xyz, "xyz"), quat.from_euler(xyz, "XYZ")
    apart = math.degrees(float(quat.angle(q, q_XYZ)))
    res.say(
        'names: the lecture\'s "XYZ order" (x first, then y, then z, fixed axes) is this '
        "library's 'xyz' with (a_x, a_y, a_z) or 'ZYX' with (a_z, a_y, a_x):",
        f"    from_euler(({', '.join(f'{v:g}°' for v in np.degrees(xyz))}), 'xyz') = "
        f"{fmt_q(q_xyz)}",
        f"    from_euler(({', '.join(f'{v:g}°' for v in np.degrees(xyz))}), 'XYZ') = "
        f"{fmt_q(q_XYZ)}: {apart:.1f}° away (intrinsic X, Y, Z: another rotation)",
    )
    res.check(
        "lecture's XYZ order as 'xyz' vs 'ZYX'",
        0.0,
        float(quat.angle(q, q_xyz)),
        1e-12,
        "",
        "library",
    )
    res.values["xyz_vs_XYZ_deg"] = apart
    run = lab.run_tour(
        "euler-angles",
        {
            "waypoint": [
                {"name": "q", "euler": {"seq": "ZYX", "deg": deg.tolist()}, "hold": lab.hold}
            ]
        },
    )
    res.log = run.log_path
    pose = run.poses["q"]
    back = np.degrees(quat.to_euler(pose.measured, "ZYX"))
    res.say(
        f"measured joints (outer, middle, inner) = {fmt_v(np.degrees(pose.joints), 2, '°')}: on a "
        "z-y-x gimbal the joints are the ZYX angles",
        f"measured payload q = {fmt_q(pose.measured)}; to_euler(…, 'ZYX') = {fmt_v(back, 2, '°')}",
    )
    for i, name in enumerate(("yaw (outer joint)", "pitch (middle joint)", "roll (inner joint)")):
        res.check(f"measured {name}", deg[i], math.degrees(pose.joints[i]))
    res.check("measured q vs library", 0.0, pose.angle_to(q))
    fig, axes = pictures.figure(
        1,
        3,
        "ZYX Euler angles (30°, 20°, 40°): the matrix, entry by entry, and the pose",
        size=(15, 4.8),
    )
    matrices = (
        (axes[0], R_formula, "Z₁Y₂X₃ with (1,3) = s₁s₃ + c₁c₃s₂ (corrected)"),
        (axes[1], R_lecture - R_lib, "lecture's matrix − to_matrix(q)"),
    )
    for ax, M, title in matrices:
        ax.imshow(M, cmap="coolwarm", vmin=-1, vmax=1)
        for r in range(3):
            for c in range(3):
                ax.text(c, r, f"{M[r, c]:+.3f}", ha="center", va="center", fontsize=10)
        (
            ax.set_xticks(range(3), ["col 1", "col 2", "col 3"]),
            ax.set_yticks(range(3), ["row 1", "row 2", "row 3"]),
        )
        ax.set_title(title, fontsize=9)
    axes[2].remove()
    ax = fig.add_subplot(1, 3, 3, projection="3d")
    pictures.draw_axes(ax, q, pose.measured, "payload: library solid, measured dashed")
    pictures.axes_legend(ax)
    res.pictures.append(pictures.save(fig, lab.path("euler-angles.png")))
    return res
