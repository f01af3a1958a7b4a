"""Lessons 1-5 of the lecture: quaternion algebra, Euler parameters, the 2-D analogy, why θ/2,
rotating a vector. Each moves the gimbal and checks the library's numbers against the payload.

Conventions as :mod:`controller.quaternion`: (w, x, y, z), Hamilton product, active rotations,
p' = q p q⁻¹. Degrees in the text, radians in the math.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from controller import quaternion as quat
from controller.lessons import pictures
from controller.lessons.lab import Lab, fmt_q, fmt_v
from controller.lessons.result import LessonResult
from controller.quaternion import Quaternion

# Payload axes in its own frame: the nose (x), left (y), up (z).
X, Y, Z = np.eye(3)


def _wp(name: str, q: Any, hold: float, **extra: Any) -> dict[str, Any]:
    return {"name": name, "quat": [float(c) for c in np.asarray(q)], "hold": hold, **extra}


def algebra(lab: Lab) -> LessonResult:
    """Identity, the product (w₁w₂ − v₁·v₂, w₁v₂ + w₂v₁ + v₁×v₂), the inverse: q⁻¹ q = 1."""
    res = LessonResult("algebra", "Unit quaternion algebra: identity, product, inverse")
    q1 = Quaternion.from_axis_angle([0, 0, 1], math.radians(60))
    q2 = Quaternion.from_axis_angle([1, 0, 0], math.radians(45))
    # The lecture's (w₁, v₁)·(w₂, v₂) with the left factor q₂ and the right factor q₁.
    w1, v1, w2, v2 = q2.w, q2.vector, q1.w, q1.vector
    by_hand = np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])
    q = q2 * q1
    res.say(
        "identity q_I = (1, 0, 0, 0); |q|² = w² + x² + y² + z² = 1",
        f"q₁ = 60° about z = {q1}, q₂ = 45° about x = {q2}",
        "product (w₁w₂ − v₁·v₂, w₁v₂ + w₂v₁ + v₁×v₂), here q₂ q₁:",
        f"    by the formula {fmt_q(by_hand, 6)}",
        f"    library        {fmt_q(q, 6)}   |q₂ q₁| = {q.norm():.12f}",
        f"inverse q⁻¹ = (w, −x, −y, −z) = {q.inv()};  q⁻¹ q = {q.inv() * q}",
        '(the lecture writes both the quaternion product and the 4-D dot product with "·": '
        "here q₂ q₁ is the product, q₁·q₂ = w₁w₂ + v₁·v₂ the dot product, cos of half the angle "
        "between them)",
    )
    res.check(
        "formula vs library product (max component)",
        0.0,
        float(np.abs(by_hand - q.array).max()),
        1e-12,
        "",
        "library",
    )
    run = lab.run_tour(
        "algebra",
        {
            "waypoint": [
                _wp("q1", q1.array, lab.hold),
                {"name": "q2 q1", "relative": True, "quat": list(q2), "hold": lab.hold},
                {
                    "name": "inverse applied",
                    "relative": True,
                    "frame": "body",
                    "quat": list(q.inv()),
                    "hold": lab.hold,
                },
            ]
        },
    )
    res.log = run.log_path
    p1, p21, back = run.poses["q1"], run.poses["q2 q1"], run.poses["inverse applied"]
    res.say(
        "on the gimbal: go to q₁, turn by q₂ (world), then by q⁻¹ on the right (q q⁻¹ = 1):",
        f"    measured after q₁    {fmt_q(p1.measured)}  ({p1.angle_to(q1.array):.3f}° from q₁)",
        f"    measured after q₂ q₁ {fmt_q(p21.measured)}  ({p21.angle_to(q.array):.3f}° "
        "from q₂ q₁)",
        f"    measured after q q⁻¹ {fmt_q(back.measured)}  ({back.angle_to(quat.identity()):.3f}° "
        "from the identity)",
    )
    res.check("q₁ measured vs library", 0.0, p1.angle_to(q1.array))
    res.check("q₂ q₁ measured vs library", 0.0, p21.angle_to(q.array))
    res.check("q q⁻¹ measured vs identity", 0.0, back.angle_to(quat.identity()))
    fig, axes = pictures.figure(
        1, 2, "Quaternion algebra: components of q₁, q₂ q₁ and q q⁻¹", size=(12, 4.6)
    )
    ax = axes[0]
    names = ["q₁", "q₂", "q₂ q₁", "q⁻¹", "q⁻¹ q"]
    values = [q1.array, q2.array, q.array, q.inv().array, (q.inv() * q).array]
    for i, comp in enumerate("wxyz"):
        ax.bar(np.arange(5) + 0.2 * (i - 1.5), [v[i] for v in values], 0.2, label=comp)
    ax.set_xticks(range(5), names)
    ax.set_ylabel("component (library)")
    ax.set_title("library: q⁻¹ = (w, −x, −y, −z), q⁻¹ q = (1, 0, 0, 0)")
    ax.axhline(0, color="k", lw=0.5)
    ax.legend(title="component")
    ax = axes[1]
    measured = [p1.measured, p21.measured, back.measured]
    library = [q1.array, q.array, quat.identity()]
    errs = [p.angle_to(lq) for p, lq in zip((p1, p21, back), library, strict=True)]
    ax.bar(["after q₁", "after q₂ q₁", "after q⁻¹"], errs, color="tab:purple")
    ax.axhline(0.5, color="k", ls=":", label="tracking tolerance 0.5°")
    ax.set_ylabel("measured vs library [°]")
    ax.set_title("backend: payload at each pose")
    ax.legend()
    res.pictures.append(pictures.save(fig, lab.path("algebra.png")))
    res.values["measured_components"] = float(np.abs(measured[-1]).max())
    return res


def euler_parameters(lab: Lab) -> LessonResult:
    """q = (e₀, e₁, e₂, e₃) = (cos θ/2, v̂ sin θ/2), read back from the measured payload."""
    res = LessonResult(
        "euler-parameters", "Euler parameters: e₀ = cos θ/2, (e₁, e₂, e₃) = v̂ sin θ/2"
    )
    axis = np.array([1.0, 1.0, 1.0]) / math.sqrt(3)
    theta = math.radians(120)
    q = quat.from_axis_angle(axis, theta)
    res.say(
        f"θ = 120°, v̂ = {fmt_v(axis, 4)}:",
        f"    e₀ = cos(θ/2) = cos 60° = {math.cos(theta / 2):.4f}",
        f"    (e₁, e₂, e₃) = v̂ sin(θ/2) = {fmt_v(axis * math.sin(theta / 2), 4)}",
        f"    library from_axis_angle: {fmt_q(q)}",
    )
    run = lab.run_tour("euler-parameters", {"waypoint": [_wp("q", q, lab.hold)]})
    res.log = run.log_path
    m = run.poses["q"].measured
    m = m if m[0] >= 0 else -m
    m_axis, m_angle = quat.to_axis_angle(m)
    res.say(
        f"measured payload q = {fmt_q(m)}",
        f"    θ = 2 atan2(|e|, e₀) = {math.degrees(float(m_angle)):.3f}°, "
        f"v̂ = e/|e| = {fmt_v(m_axis, 4)}",
    )
    res.check("θ from the measured Euler parameters", 120.0, math.degrees(float(m_angle)))
    res.check(
        "axis direction from the measured q",
        0.0,
        math.degrees(math.acos(min(1.0, float(m_axis @ axis)))),
        1.0,
    )
    _fig, axes = pictures.figure(
        1, 2, "Euler parameters of a turn by θ about v̂ = (1, 1, 1)/√3", size=(12, 4.6)
    )
    ax = axes[0]
    th = np.linspace(0, 720, 361)
    ax.plot(th, np.cos(np.radians(th) / 2), "k", label="e₀ = cos(θ/2)")
    ax.plot(
        th, np.sin(np.radians(th) / 2) / math.sqrt(3), "tab:red", label="e₁ = e₂ = e₃ = sin(θ/2)/√3"
    )
    ax.plot([120] * 4, m, "o", mfc="none", color="tab:purple", ms=9, label="measured at θ = 120°")
    ax.set_xlabel("θ [°]"), ax.set_ylabel("Euler parameter")
    ax.set_xticks(range(0, 721, 90))
    ax.axvline(360, color="0.6", ls=":"), ax.text(362, -0.95, "θ = 360°: q = −1", fontsize=8)
    ax.legend(fontsize=8)
    axes[1].remove()  # the right panel is 3-D
    ax = axes[0].figure.add_subplot(1, 2, 2, projection="3d")
    pictures.draw_axes(ax, q, m, "payload at θ = 120° about (1,1,1): x→y→z→x")
    ax.plot([0, axis[0]], [0, axis[1]], [0, axis[2]], "k:", lw=2, label="axis v̂")
    pictures.axes_legend(ax)
    res.pictures.append(pictures.save(axes[0].figure, lab.path("euler-parameters.png")))
    return res


def complex_plane(lab: Lab) -> LessonResult:
    """The 2-D analogy: turns in the plane are unit complex numbers, e^{i(θ+φ)} = e^{iθ} e^{iφ}.

    A turn about z is q = (cos θ/2, 0, 0, sin θ/2): the complex number e^{iθ/2} in the (w, z)
    plane of S³, and the payload's heading is e^{iθ}. The outer ring alone does it.
    """
    res = LessonResult("complex-plane", "Orientation in 2-D: e^{i(θ+φ)} = e^{iθ} e^{iφ}")
    theta, phi = math.radians(30), math.radians(60)
    a, b = np.exp(1j * theta), np.exp(1j * phi)
    res.say(
        f"e^{{iθ}} = {a:.4f} (θ = 30°), e^{{iφ}} = {b:.4f} (φ = 60°)",
        f"e^{{iθ}} e^{{iφ}} = {a * b:.4f} = e^{{i·90°}} = {np.exp(1j * (theta + phi)):.4f}",
        "on the gimbal: turn 30° about z, then 60° more (outer ring only)",
    )
    run = lab.run_tour(
        "complex-plane",
        {
            "waypoint": [
                {"name": "theta", "axis_angle": {"axis": [0, 0, 1], "deg": 30}, "hold": lab.hold},
                {
                    "name": "theta+phi",
                    "relative": True,
                    "axis_angle": {"axis": [0, 0, 1], "deg": 60},
                    "hold": lab.hold,
                },
            ]
        },
    )
    res.log = run.log_path
    headings = {}
    for key in ("theta", "theta+phi"):
        nose = quat.rotate(run.poses[key].measured, X)
        headings[key] = complex(nose[0], nose[1])
    h = headings["theta+phi"]
    q = run.poses["theta+phi"].measured
    q = q if q[0] >= 0 else -q
    res.say(
        f"measured nose heading x + iy = {h:.4f}  (angle {math.degrees(np.angle(h)):.3f}°)",
        f"measured q = {fmt_q(q)}: w + iz = {complex(q[0], q[3]):.4f} = e^{{i·45°}} "
        "(the quaternion holds the half angle)",
    )
    res.check("measured heading after θ + φ", 90.0, math.degrees(np.angle(h)))
    res.check("measured half angle atan2(z, w)", 45.0, math.degrees(math.atan2(q[3], q[0])), 0.25)
    fig, axes = pictures.figure(
        1, 1, "The complex plane: multiplying unit numbers adds angles", size=(6.4, 6.2)
    )
    ax = axes[0]
    t = np.linspace(0, 2 * np.pi, 200)
    ax.plot(np.cos(t), np.sin(t), color="0.7", lw=1)
    for z, label, c in (
        (a, "e^{iθ}, θ = 30°", "tab:orange"),
        (b, "e^{iφ}, φ = 60°", "tab:green"),
        (a * b, "e^{iθ} e^{iφ} (library)", "tab:blue"),
    ):
        ax.annotate("", (z.real, z.imag), (0, 0), arrowprops={"arrowstyle": "->", "color": c})
        ax.plot(z.real, z.imag, "o", color=c, label=label)
    for key, marker in (("theta", "s"), ("theta+phi", "D")):
        z = headings[key]
        ax.plot(
            z.real,
            z.imag,
            marker,
            mfc="none",
            color="tab:purple",
            ms=11,
            label=f"measured nose heading ({key.replace('theta', 'θ').replace('phi', 'φ')})",
        )
    ax.set_xlabel("real part (world x)"), ax.set_ylabel("imaginary part (world y)")
    ax.set_aspect("equal"), ax.set_xlim(-1.2, 1.2), ax.set_ylim(-1.2, 1.2)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    res.pictures.append(pictures.save(fig, lab.path("complex-plane.png")))
    return res


def half_angle(lab: Lab) -> LessonResult:
    """Why θ/2: e^{θn} v turns a vector perpendicular to n (e^{(π/2)j} k = i) but not a general
    one; the sandwich e^{θn/2} v e^{−θn/2} = q p q⁻¹ reproduces Rodrigues for every v."""
    res = LessonResult("half-angle", "Why θ/2: Rodrigues vs e^{θn} v vs q p q⁻¹")
    i, _j, k = (Quaternion(0, *e) for e in np.eye(3))
    e = Quaternion.exp(np.array([0, 1, 0]) * math.pi / 2)  # e^{(π/2) j} = j
    one_sided = e * k
    res.say(
        "special case, v ⊥ n: v' = cos θ v + sin θ (n̂ × v) = e^{θn} v",
        f"    e^{{(π/2)j}} = {e}, e^{{(π/2)j}} k = j k = {one_sided}  (= i = {i})",
        f"    Rodrigues (0,0,1) about (0,1,0) by 90°: {fmt_v(quat.rodrigues(Z, Y, math.pi / 2))}",
    )
    n = np.array([1.0, 0.0, 1.0]) / math.sqrt(2)
    th = math.pi / 2
    rod = quat.rodrigues(Z, n, th)
    naive = Quaternion.exp(n * th) * Quaternion(0, *Z)
    q = Quaternion.from_axis_angle(n, th)
    sandwich = q * Quaternion(0, *Z) * q.conj()
    res.say(
        "general case, v = k, n̂ = (1, 0, 1)/√2, θ = 90°:",
        f"    Rodrigues            {fmt_v(rod, 4)}",
        f"    e^{{θn}} v             {naive}  (w ≠ 0: not even a vector)",
        f"    e^{{θn/2}} v e^{{−θn/2}} {sandwich}  (= q p q⁻¹)",
    )
    res.check(
        "sandwich vs Rodrigues (max component)",
        0.0,
        float(np.abs(sandwich.vector - rod).max()),
        1e-12,
        "",
        "library",
    )
    # The lecture's reason for θ/2: split v = v∥ + v⊥ along and across n̂. q commutes with v∥
    # (both are along n̂) and anticommutes past v⊥ (v⊥ q⁻¹ = q v⊥ for v⊥ ⊥ n̂), so
    # q v q⁻¹ = v∥ + q² v⊥: the part that turns is turned by q twice.
    v_par = float(Z @ n) * n
    v_perp = Z - v_par
    p_perp = Quaternion(0, *v_perp)
    twice = q * q * p_perp
    res.say(
        "why θ/2: v = v∥ + v⊥ (along n̂ and across it); q v∥ q⁻¹ = v∥, q v⊥ q⁻¹ = q² v⊥, so "
        "the sandwich turns v⊥ by q twice: q = e^{θn/2} turns it by θ",
        f"    v∥ = {fmt_v(v_par, 4)} stays: q v∥ q⁻¹ = {(q * Quaternion(0, *v_par) * q.conj())}",
        f"    v⊥ = {fmt_v(v_perp, 4)}: q v⊥ q⁻¹ = {q * p_perp * q.conj()}, q² v⊥ = {twice}",
    )
    res.check(
        "q v⊥ q⁻¹ vs q² v⊥ (max component)",
        0.0,
        float(np.abs((q * p_perp * q.conj()).array - twice.array).max()),
        1e-12,
        "",
        "library",
    )
    run = lab.run_tour(
        "half-angle",
        {
            "waypoint": [
                _wp("special", quat.from_axis_angle(Y, math.pi / 2), lab.hold),
                _wp("home", quat.identity(), 0.0),
                _wp("general", q.array, lab.hold),
            ]
        },
    )
    res.log = run.log_path
    z_special = quat.rotate(run.poses["special"].measured, Z)
    z_general = quat.rotate(run.poses["general"].measured, Z)
    err_s = math.degrees(math.acos(min(1.0, float(z_special @ X))))
    err_g = math.degrees(math.acos(min(1.0, float(z_general @ rod))))
    res.say(
        f"measured: the payload's z axis after 90° about y: {fmt_v(z_special, 4)} "
        f"({err_s:.3f}° from i)",
        f"measured: after 90° about (1,0,1)/√2: {fmt_v(z_general, 4)} "
        f"({err_g:.3f}° from Rodrigues)",
    )
    # The gimbal turned by q = e^{(π/4)j}: 90° about y is a quaternion of half that angle.
    res.check("payload z after q = e^{(π/4)j} (90° about y): angle to i", 0.0, err_s)
    res.check("payload z after the general turn: angle to Rodrigues", 0.0, err_g)
    fig, axes = pictures.figure(
        1, 2, "Why θ/2: where does v = k go when turned by θ?", size=(12, 4.8)
    )
    thetas = np.linspace(0, 2 * np.pi, 181)
    for ax, axis, title in (
        (axes[0], Y, "v ⊥ n̂: n̂ = j"),
        (axes[1], n, "v not ⊥ n̂: n̂ = (i + k)/√2"),
    ):
        rods = quat.rodrigues(np.broadcast_to(Z, (181, 3)), axis, thetas)
        qs = quat.from_axis_angle(axis, thetas)
        sand = quat.rotate(qs, Z)
        full = quat.multiply(quat.exp(axis * thetas[:, None]), [0, 0, 0, 1])
        ang = np.degrees(
            np.arccos(
                np.clip(np.sum(full[:, 1:] * rods, 1) / np.linalg.norm(full[:, 1:], axis=1), -1, 1)
            )
        )
        sand_ang = np.degrees(np.arccos(np.clip(np.sum(sand * rods, 1), -1, 1)))
        ax.plot(
            np.degrees(thetas),
            sand_ang,
            "tab:blue",
            lw=3,
            label="q p q⁻¹ (half angles): angle to Rodrigues [°]",
        )
        ax.plot(
            np.degrees(thetas),
            ang,
            "tab:red",
            label="e^{θn} v: angle of its vector part to Rodrigues [°]",
        )
        ax.plot(
            np.degrees(thetas),
            np.abs(full[:, 0]) * 90,
            "tab:orange",
            ls="--",
            label="e^{θn} v: |w| × 90 (non-zero: not a vector)",
        )
        ax.set_xlabel("θ [°]"), ax.set_ylabel("disagreement with Rodrigues [°]")
        ax.set_xticks(range(0, 361, 90))
        ax.set_title(title)
        ax.legend(fontsize=7)
    axes[0].plot(
        [90], [err_s], "D", color="tab:purple", mfc="none", ms=10, label="measured payload"
    )
    axes[1].plot(
        [90], [err_g], "D", color="tab:purple", mfc="none", ms=10, label="measured payload"
    )
    axes[1].legend(fontsize=7)
    res.pictures.append(pictures.save(fig, lab.path("half-angle.png")))
    return res


def rotate_vector(lab: Lab) -> LessonResult:
    """p₂ = q p₁ q⁻¹ with p₁ = (0, x, y, z): the payload's nose, left and up vectors."""
    res = LessonResult("rotate-vector", "Rotating a vector: p₂ = q p₁ q⁻¹")
    q = Quaternion.from_euler(np.radians([40, -30, 20]), "ZYX")
    res.say(f"q = ZYX (40°, −30°, 20°) = {q}")
    rows = []
    for name, v in (("nose x", X), ("left y", Y), ("up z", Z)):
        p2 = q * Quaternion(0, *v) * q.conj()
        res.say(
            f"    p₁ = (0, {fmt_v(v, 0)[1:-1]}) → q p₁ q⁻¹ = {p2};  R p₁ = "
            f"{fmt_v(q.to_matrix() @ v, 4)}"
        )
        rows.append((name, v, p2.vector))
    run = lab.run_tour("rotate-vector", {"waypoint": [_wp("q", q.array, lab.hold)]})
    res.log = run.log_path
    m = run.poses["q"].measured
    for name, v, p2 in rows:
        got = quat.rotate(m, v)
        err = math.degrees(math.acos(min(1.0, float(got @ p2))))
        res.say(f"    measured payload {name}: {fmt_v(got, 4)}  ({err:.3f}° from q p₁ q⁻¹)")
        res.check(f"measured {name} vs q p₁ q⁻¹", 0.0, err)
    res.pictures.append(
        pictures.poses_figure(
            lab.path("rotate-vector.png"),
            "p₂ = q p₁ q⁻¹ for the payload's axes, q = ZYX(40°, −30°, 20°): solid library, dashed "
            "measured",
            [("q p₁ q⁻¹ of x, y, z", q.array, m)],
        )
    )
    return res
