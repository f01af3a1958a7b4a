"""The three-axis gimbal: forward and inverse kinematics, Jacobian, distance to gimbal lock.

Usage::

    from controller.gimbal import Gimbal
    g = Gimbal()                                   # outer z, middle y, inner x; no limits
    q = g.forward([0.3, 0.2, 0.1])                 # joints [rad] -> (w, x, y, z)
    theta = g.inverse(q, near=last_theta)          # branch nearest the previous joints
    theta = g.inverse_one(q_tuple, near_tuple)     # the same on plain floats: the control tick
    path = g.inverse_path(qs, near=theta0)         # (N, 4) -> (N, 3), continuous along the path
    g = Gimbal(axes=((0, 0, 1), (1, 0, 0), (0, 0, 1)),                # a z-x-z gimbal
               limits=((-7.0, 7.0), (-1.6, 1.6), (-np.pi, np.pi)))   # [rad], multi-turn outer

Conventions (as :mod:`controller.quaternion`): quaternions (w, x, y, z), Hamilton product,
active rotations; radians; angular velocity ω in the world frame.

- **Joints** θ = (θ₁, θ₂, θ₃), outer to inner. ``axes`` are the joint axes in the zero pose
  (world = base frame, where all frames coincide); orientation of the payload
  q = q_a1(θ₁) q_a2(θ₂) q_a3(θ₃), q_a(θ) = (cos θ/2, â sin θ/2). The default z, y, x gimbal is
  intrinsic "ZYX" Euler angles (yaw, pitch, roll).
- **Axes**: unit vectors (within ``AXIS_TOLERANCE``; snapped to an exact orthonormal set),
  a1 ⊥ a2, a2 ⊥ a3, and a3 either ⊥ a1 (Tait-Bryan type, lock at θ₂ = ±π/2) or ∥ a1 (proper
  Euler type, lock at θ₂ = 0, π). Internally a constant frame change C maps them to z, y, ±x (or
  z, y, ±z), so every gimbal is solved by the ZYX (ZYZ) formulas.
- **Kinematic angles only**: servo zero offsets, direction signs and tick scaling are not part of
  the Gimbal; each backend maps its servo positions to these angles.
- **Limits** (min, max) per joint [rad], inclusive, may span more than 2π (multi-turn servos in
  extended position mode); ``±inf`` means unlimited (the default).

The inverse, its rules (chosen here, tested in ``tests/test_gimbal.py``):

1. Two exact branches (ZYX type): (a, b, c) and (a + π, π − b, c + π); ZYZ type: (a + π, −b, c + π).
2. Each joint is unwrapped by 2π to the representative nearest ``near``, or, if that one is
   outside the limits, the nearest one inside them (multi-turn).
3. The reachable branch closest to ``near`` in Euclidean joint distance wins (the servos move
   together, and the sum of squares rarely ties; an exact tie goes to branch 1).
4. Near gimbal lock the split of the common rotation between the two aligned joints (1 and 3)
   is ill-defined. The split is moved toward ``near``'s as far as an orientation error of at most
   ``lock_tolerance`` allows (the error of a split change δ at lock distance d is
   4 asin(|sin(δ/2)| sin(d/2))); within d <= lock_tolerance / 2 the split is entirely ``near``'s,
   chosen to minimise the motion (both joints move by the same amount). So FK(IK(q)) = q within
   ``lock_tolerance`` everywhere, exactly (to rounding) away from lock, and the joints are
   continuous and never NaN through lock.
5. ``near=None``: branch 1 (middle joint in the principal range [−π/2, π/2], or [0, π] for a
   proper-Euler gimbal) if reachable, joints wrapped into (−π, π] (in limits: nearest to 0);
   at lock both aligned joints share the rotation equally.
6. No reachable branch: :class:`~controller.errors.UnreachableError` naming the target and the
   limit each branch breaks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controller.errors import UnreachableError

# The module's one rotation validator, so that IK accepts exactly what the rest of the math does.
from controller.quaternion import as_rotation

__all__ = ["AXIS_TOLERANCE", "DEFAULT_AXES", "Gimbal"]

Array = NDArray[np.float64]
Joints = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]

#: The default gimbal: outer z, middle y, inner x (intrinsic "ZYX").
DEFAULT_AXES: tuple[Vec3, Vec3, Vec3] = ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0))
#: How far axes may be from unit length and from perpendicular (|cos|) / parallel (1 − |cos|).
AXIS_TOLERANCE = 1e-9

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_HALF_PI = 0.5 * math.pi
_SQRT_HALF = math.sqrt(0.5)
_UNLIMITED = (-math.inf, math.inf)
# The lock window opens once it allows a split change of 2 asin(_GATE): below that the exact
# solution is kept untouched (no needless nudging), and subtracting it keeps the window continuous.
_GATE = 1e-3
_ASIN_GATE = math.asin(_GATE)
_JOINT_NAMES = ("joint 1 (outer)", "joint 2 (middle)", "joint 3 (inner)")


def _wrap(v: Array) -> Array:
    """Into [−π, π)."""
    return (v + np.pi) % (2 * np.pi) - np.pi


def _wrap_upper(v: Array) -> Array:
    """Into (−π, π]."""
    return np.pi - (np.pi - v) % (2 * np.pi)


class Gimbal:
    """Kinematics of a three-joint gimbal with perpendicular consecutive axes.

    Parameters
    ----------
    axes : three 3-vectors
        Joint axes outer to inner in the zero pose (unit, a1 ⊥ a2 ⊥ a3, a3 ∥ or ⊥ a1).
    limits : three (min, max) pairs [rad], or None
        Inclusive joint ranges; None = unlimited. Ranges may exceed 2π (multi-turn).
    lock_tolerance : float
        Orientation error [rad] the inverse may trade near gimbal lock to keep the aligned joints
        at ``near``'s split (rule 4 of the module docstring). 1e-9 rad is far below any servo's
        resolution (a 4096-tick servo: 1.5e-3 rad) and far above rounding.
    """

    __slots__ = (
        "_asin_t4",
        "_c",
        "_c_rows",
        "_identity_frame",
        "_limited",
        "_limits_flat",
        "_s",
        "_zone",
        "axes",
        "limits",
        "lock_tolerance",
        "symmetric",
    )

    def __init__(
        self,
        axes: Sequence[ArrayLike] = DEFAULT_AXES,
        limits: Sequence[tuple[float, float]] | None = None,
        lock_tolerance: float = 1e-9,
    ) -> None:
        a1, a2, a3, symmetric, s = _check_axes(axes)
        self.symmetric: bool = symmetric
        self.axes: tuple[Vec3, Vec3, Vec3] = tuple(tuple(a.tolist()) for a in (a1, a2, a3))  # type: ignore[assignment]
        self.limits: tuple[tuple[float, float], ...] = _check_limits(limits)
        if not (math.isfinite(lock_tolerance) and 0 < lock_tolerance < 1e-3):
            raise ValueError(
                f"lock_tolerance: expected 0 < tolerance < 1e-3 rad, got {lock_tolerance!r}"
            )
        self.lock_tolerance = float(lock_tolerance)
        # Frame change: columns of C are the images of the canonical axes x, y, z, so that
        # q_ai(θ) = c q_canon_i(θ) c⁻¹ with canonical axes z, y, s·x (or s·z for proper Euler).
        x_img = np.cross(a2, a1)
        c = np.column_stack([x_img, a2, a1])
        c.flags.writeable = False
        self._c = c
        self._s = float(s)
        self._c_rows = tuple(float(v) for v in c.T.ravel())  # Cᵀ row-major: world -> canonical
        self._identity_frame = bool(np.array_equal(c, np.eye(3)))
        self._limited = self.limits != (_UNLIMITED,) * 3
        self._limits_flat = tuple(v for lim in self.limits for v in lim)
        # Rule 4 in the normalised B-V quantities, where min(r_ab, r_cd) = sin(d/2) (d = lock
        # distance): lim = sin(τ/4) / sin(d/2); the window opens when lim > _GATE.
        self._asin_t4 = math.sin(0.25 * self.lock_tolerance)
        self._zone = self._asin_t4 / _GATE

    def __setattr__(self, name: str, value: object) -> None:
        # Immutable once built (``_zone`` is set last): the precomputed frame and limits must
        # not drift from ``axes``/``limits``.
        if hasattr(self, "_zone"):
            raise AttributeError(
                f"Gimbal is immutable; build a new one instead of setting {name!r}"
            )
        object.__setattr__(self, name, value)

    def __repr__(self) -> str:
        return (
            f"Gimbal(axes={self.axes!r}, limits={self.limits!r}, "
            f"lock_tolerance={self.lock_tolerance!r})"
        )

    # ----------------------------------------------------------------------------------------
    # Limits
    # ----------------------------------------------------------------------------------------

    def within_limits(self, joints: ArrayLike) -> NDArray[np.bool_]:
        """Whether each joint vector (..., 3) [rad] lies inside all three (inclusive) ranges."""
        th = _as_joints(joints)
        lo = np.array([lim[0] for lim in self.limits])
        hi = np.array([lim[1] for lim in self.limits])
        return np.all((th >= lo) & (th <= hi), axis=-1)

    # ----------------------------------------------------------------------------------------
    # Forward kinematics
    # ----------------------------------------------------------------------------------------

    def forward(self, joints: ArrayLike) -> Array:
        """Payload orientation q = q_a1(θ₁) q_a2(θ₂) q_a3(θ₃), joints (..., 3) [rad] -> (..., 4)."""
        th = _as_joints(joints)
        h1, h2, h3 = 0.5 * th[..., 0], 0.5 * th[..., 1], 0.5 * self._s * th[..., 2]
        c1, s1, c2, s2, c3, s3 = (
            np.cos(h1),
            np.sin(h1),
            np.cos(h2),
            np.sin(h2),
            np.cos(h3),
            np.sin(h3),
        )
        out = np.empty((*th.shape[:-1], 4))
        if self.symmetric:  # q_z(a) q_y(b) q_z(c) in the canonical frame
            out[..., 0] = c2 * (c1 * c3 - s1 * s3)
            out[..., 1] = s2 * (c1 * s3 - s1 * c3)
            out[..., 2] = s2 * (c1 * c3 + s1 * s3)
            out[..., 3] = c2 * (s1 * c3 + c1 * s3)
        else:  # q_z(a) q_y(b) q_x(c)
            out[..., 0] = c1 * c2 * c3 + s1 * s2 * s3
            out[..., 1] = c1 * c2 * s3 - s1 * s2 * c3
            out[..., 2] = c1 * s2 * c3 + s1 * c2 * s3
            out[..., 3] = s1 * c2 * c3 - c1 * s2 * s3
        if not self._identity_frame:
            out[..., 1:] = out[..., 1:] @ self._c.T
        return out

    def forward_one(self, joints: Joints) -> Quat:
        """:meth:`forward` of one joint tuple on plain floats (no checks): the hot path."""
        h1 = 0.5 * joints[0]
        h2 = 0.5 * joints[1]
        h3 = 0.5 * self._s * joints[2]
        c1, s1 = math.cos(h1), math.sin(h1)
        c2, s2 = math.cos(h2), math.sin(h2)
        c3, s3 = math.cos(h3), math.sin(h3)
        if self.symmetric:
            w = c2 * (c1 * c3 - s1 * s3)
            x = s2 * (c1 * s3 - s1 * c3)
            y = s2 * (c1 * c3 + s1 * s3)
            z = c2 * (s1 * c3 + c1 * s3)
        else:
            w = c1 * c2 * c3 + s1 * s2 * s3
            x = c1 * c2 * s3 - s1 * s2 * c3
            y = c1 * s2 * c3 + s1 * c2 * s3
            z = s1 * c2 * c3 - c1 * s2 * s3
        if self._identity_frame:
            return (w, x, y, z)
        r00, r10, r20, r01, r11, r21, r02, r12, r22 = self._c_rows  # C column-major = Cᵀ rows
        return (
            w,
            r00 * x + r01 * y + r02 * z,
            r10 * x + r11 * y + r12 * z,
            r20 * x + r21 * y + r22 * z,
        )

    # ----------------------------------------------------------------------------------------
    # Inverse kinematics
    # ----------------------------------------------------------------------------------------

    def _canonical_terms(self, q: Array) -> tuple[Array, Array, Array, Array]:
        """Bernardes-Viollet terms (A, B, C, D), each (n,), of q (n, 4) in the canonical frame.

        Tait-Bryan: (w − y', x' + z', w + y', z' − x')/√2; proper Euler: (w, z', y', −x'); both
        with A² + B² + C² + D² = 1, half sum = atan2(B, A), half difference = atan2(D, C).
        """
        w = q[:, 0]
        v = q[:, 1:] if self._identity_frame else q[:, 1:] @ self._c  # Cᵀ v, row-wise
        x, y, z = v[:, 0], v[:, 1], v[:, 2]
        if self.symmetric:
            return w, z, y, -x
        k = _SQRT_HALF
        return k * (w - y), k * (x + z), k * (w + y), k * (z - x)

    def _exact_branches(self, q: Array) -> tuple[Array, Array, Array, Array]:
        """Both exact branches (n, 3), unwrapped; lock side ρ; sine of half the lock distance."""
        A, B, C, D = self._canonical_terms(q)
        r_ab = np.hypot(A, B)
        r_cd = np.hypot(C, D)
        hs = np.arctan2(B, A)
        hd = np.arctan2(D, C)
        mid = 2.0 * np.arctan2(r_cd, r_ab)
        b1 = mid if self.symmetric else mid - _HALF_PI
        t1 = np.stack([hs + hd, b1, self._s * (hs - hd)], axis=-1)
        t2 = np.stack(
            [t1[:, 0] + np.pi, (0.0 if self.symmetric else np.pi) - b1, t1[:, 2] + np.pi], axis=-1
        )
        # Free direction at lock in joints: (1, 0, ρ) with ρ = s σ; σ = −1 where r_cd -> 0.
        rho = np.where(r_cd < r_ab, -self._s, self._s)
        return t1, t2, rho, np.minimum(r_ab, r_cd)

    def inverse(self, q: ArrayLike, near: ArrayLike | None = None) -> Array:
        """Joint angles (..., 3) [rad] reaching the orientations q (..., 4), by the module's rules.

        Parameters
        ----------
        q : array_like, shape (..., 4)
            Unit quaternions (w, x, y, z); ±q give the same joints.
        near : array_like, shape (..., 3), or None
            Reference joints (usually the previous solution) [rad], broadcast against q.

        Raises
        ------
        ValueError
            q not unit within ``quaternion.UNIT_TOLERANCE``, NaN, wrong shape.
        UnreachableError
            No branch is inside the limits (the first such target is named).
        """
        qa = as_rotation(q, "q")
        lead = qa.shape[:-1]
        if near is None:
            flat_near = None
        else:
            nr = _as_joints(near, "near")
            lead = np.broadcast_shapes(lead, nr.shape[:-1])
            flat_near = np.broadcast_to(nr, (*lead, 3)).reshape(-1, 3)
        flat_q = np.broadcast_to(qa, (*lead, 4)).reshape(-1, 4)
        return self._solve(flat_q, flat_near).reshape(*lead, 3)

    def _solve(self, q: Array, near: Array | None) -> Array:
        t1, t2, rho, sin_d = self._exact_branches(q)
        principal = near is None
        ref = np.zeros_like(t1) if near is None else near
        wrap = _wrap_upper if principal else _wrap
        e1 = wrap(t1 - ref)
        e2 = wrap(t2 - ref)
        cands = []
        zone = sin_d < self._zone
        if zone.any():
            dmax = self._window(sin_d[zone])
            cands += [
                self._split(e1, zone, rho[zone], dmax),
                self._split(e2, zone, rho[zone], dmax),
            ]
        cands += [e1, e2]
        lo = np.array([lim[0] for lim in self.limits])
        hi = np.array([lim[1] for lim in self.limits])
        n = q.shape[0]
        best = np.full((n, 3), np.nan)
        best_d = np.full(n, np.inf)
        done = np.zeros(n, dtype=bool)
        # Priority groups: the lock-adjusted branches first, the exact ones as a fallback (where
        # the adjusted split would break a limit); within a group the nearest reachable wins.
        groups = [cands[:2], cands[2:]] if len(cands) == 4 else [cands]
        for group in groups:
            g_best = np.full((n, 3), np.nan)
            g_d = np.full(n, np.inf)
            for e in group:
                theta, ok = _into_limits(ref + e, ref, lo, hi)
                if principal:  # branch order, not distance, decides
                    d = np.where(ok, 0.0, np.inf)
                else:
                    d = np.where(ok, np.sum((theta - ref) ** 2, axis=-1), np.inf)
                better = d < g_d
                g_best[better] = theta[better]
                g_d[better] = d[better]
            take = ~done & np.isfinite(g_d)
            best[take] = g_best[take]
            best_d[take] = g_d[take]
            done |= take
        if not done.all():
            i = int(np.argmin(done))
            raise UnreachableError(self._unreachable_message(q[i], t1[i], t2[i], ref[i], lo, hi))
        return best

    def _window(self, sin_d: Array) -> Array:
        """Largest split change [rad] keeping the orientation error within ``lock_tolerance``."""
        lim = self._asin_t4 / np.maximum(sin_d, 1e-300)
        return np.where(lim >= 1.0, np.pi, 2.0 * (np.arcsin(np.minimum(lim, 1.0)) - _ASIN_GATE))

    @staticmethod
    def _split(e: Array, zone: NDArray[np.bool_], rho: Array, dmax: Array) -> Array:
        """Move the aligned joints' split (joints 1, 3 by (δ, ρδ)) toward near's, |δ| <= dmax."""
        out = e.copy()
        e1, e3 = e[zone, 0], e[zone, 2]
        g = _wrap(e1 - rho * e3)  # the part of the offset the split cannot change
        delta = np.clip(_wrap(0.5 * g - e1), -dmax, dmax)
        out[zone, 0] = _wrap(e1 + delta)
        out[zone, 2] = _wrap(e3 + rho * delta)
        return out

    def _unreachable_message(
        self, q: Array, t1: Array, t2: Array, ref: Array, lo: Array, hi: Array
    ) -> str:
        def deg(v: Array) -> str:
            return "(" + ", ".join(f"{x:.3f}°" for x in np.degrees(v)) + ")"

        reasons = []
        for name, t in (("branch 1", t1), ("branch 2", t2)):
            theta = ref + _wrap(t - ref)
            for j in range(3):
                _, ok = _into_limits(
                    theta[None, j : j + 1], ref[None, j : j + 1], lo[j : j + 1], hi[j : j + 1]
                )
                if not ok[0]:
                    reasons.append(
                        f"{name} {deg(_wrap_upper(t))} needs {_JOINT_NAMES[j]} = "
                        f"{math.degrees(theta[j]):.3f}° (mod 360°), outside its range "
                        f"[{math.degrees(lo[j]):.3f}°, {math.degrees(hi[j]):.3f}°]"
                    )
                    break
        qs = ", ".join(f"{v:.6f}" for v in q)
        return (
            f"target q = ({qs}) is unreachable within the joint limits: "
            + "; ".join(reasons)
            + ". Choose another target or widen the limits."
        )

    def inverse_one(self, q: Quat, near: Joints) -> Joints:
        """:meth:`inverse` of one unit quaternion on plain floats (no checks): the control tick.

        Same rules and results as ``inverse(q, near)``; falls back to it only where the nearest
        branch breaks a limit.
        """
        w, x, y, z = q
        if not self._identity_frame:
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = self._c_rows
            x, y, z = (
                r00 * x + r01 * y + r02 * z,
                r10 * x + r11 * y + r12 * z,
                r20 * x + r21 * y + r22 * z,
            )
        if self.symmetric:
            A, B, C, D = w, z, y, -x
        else:  # unnormalised by √2: only the lock test below needs the scale
            A, B, C, D = w - y, x + z, w + y, z - x
        r_ab = math.sqrt(A * A + B * B)
        r_cd = math.sqrt(C * C + D * D)
        hs = math.atan2(B, A)
        hd = math.atan2(D, C)
        mid = 2.0 * math.atan2(r_cd, r_ab)
        s = self._s
        n1, n2, n3 = near
        if self.symmetric:
            b = mid
            b2 = -b
        else:
            b = mid - _HALF_PI
            b2 = _PI - b
        e1 = (hs + hd - n1 + _PI) % _TWO_PI - _PI
        e2 = (b - n2 + _PI) % _TWO_PI - _PI
        e3 = (s * (hs - hd) - n3 + _PI) % _TWO_PI - _PI
        # Branch 2 = (θ₁ + π, b2, θ₃ + π): joints 1 and 3 are the same offsets shifted by π.
        f1 = e1 - _PI if e1 >= 0.0 else e1 + _PI
        f2 = (b2 - n2 + _PI) % _TWO_PI - _PI
        f3 = e3 - _PI if e3 >= 0.0 else e3 + _PI
        sin_d = r_cd if r_cd < r_ab else r_ab
        if not self.symmetric:
            sin_d *= _SQRT_HALF
        if sin_d < self._zone:
            lim = self._asin_t4 / sin_d if sin_d > 0.0 else 2.0
            dmax = _PI if lim >= 1.0 else 2.0 * (math.asin(lim) - _ASIN_GATE)
            rho = -s if r_cd < r_ab else s
            e1, e3 = _split_one(e1, e3, rho, dmax)
            f1, f3 = _split_one(f1, f3, rho, dmax)
        if e1 * e1 + e2 * e2 + e3 * e3 <= f1 * f1 + f2 * f2 + f3 * f3:
            out = (n1 + e1, n2 + e2, n3 + e3)
        else:
            out = (n1 + f1, n2 + f2, n3 + f3)
        if self._limited:
            lo1, hi1, lo2, hi2, lo3, hi3 = self._limits_flat
            if not (lo1 <= out[0] <= hi1 and lo2 <= out[1] <= hi2 and lo3 <= out[2] <= hi3):
                return tuple(self.inverse(q, near).tolist())  # type: ignore[return-value]
        return out

    def inverse_path(self, qs: ArrayLike, near: ArrayLike | None = None) -> Array:
        """Joints (N, 3) along a sampled path qs (N, 4), each sample solved near the previous.

        The first sample is ``inverse(qs[0], near)``. Vectorised (branch tracking by cumulative
        flips, unwrapping by cumulative wrapped differences) where the path stays out of the
        lock window and inside the limits; otherwise solved sample by sample, which gives the
        same result. An unreachable sample raises ``UnreachableError`` naming its index.
        """
        qa = as_rotation(qs, "qs")
        if qa.ndim != 2:
            raise ValueError(f"qs: expected shape (N, 4), got {qa.shape}")
        n = qa.shape[0]
        if n == 0:
            return np.empty((0, 3))
        first = self.inverse(qa[0], near)
        t1, t2, _, sin_d = self._exact_branches(qa)
        fast = not (sin_d < self._zone).any()
        if fast:
            # Flip where the next sample's other branch is nearer than its same-labelled one; the
            # branch map is an isometry of the joint torus, so this does not depend on the label.
            same = np.sum(_wrap(np.diff(t1, axis=0)) ** 2, axis=-1)
            cross = np.sum(_wrap(t2[1:] - t1[:-1]) ** 2, axis=-1)
            flips = np.concatenate([[0], np.cumsum(cross < same) % 2])
            d0 = np.sum(_wrap(t1[0] - first) ** 2) <= np.sum(_wrap(t2[0] - first) ** 2)
            use1 = (flips == 0) == d0
            theta = np.where(use1[:, None], t1, t2)
            steps = _wrap(np.diff(theta, axis=0))
            out = first + np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
            out[0] = first
            if self.within_limits(out).all():
                return out
        out = np.empty((n, 3))
        out[0] = first
        prev = tuple(first.tolist())
        rows = qa.tolist()
        for i in range(1, n):
            try:
                prev = self.inverse_one(tuple(rows[i]), prev)  # type: ignore[arg-type]
            except UnreachableError as err:
                raise UnreachableError(f"path sample {i}: {err}") from None
            out[i] = prev
        return out

    # ----------------------------------------------------------------------------------------
    # Differential kinematics
    # ----------------------------------------------------------------------------------------

    def jacobian(self, joints: ArrayLike) -> Array:
        """J (..., 3, 3) with ω_world = J θ̇: column i is joint i's axis in the world, at θ."""
        th = _as_joints(joints)
        c1, s1 = np.cos(th[..., 0]), np.sin(th[..., 0])
        c2, s2 = np.cos(th[..., 1]), np.sin(th[..., 1])
        zero = np.zeros_like(c1)
        j1 = np.stack([zero, zero, zero + 1.0], axis=-1)  # canonical z
        j2 = np.stack([-s1, c1, zero], axis=-1)  # R_z(θ₁) y
        if self.symmetric:  # R_z(θ₁) R_y(θ₂) (s z)
            j3 = self._s * np.stack([c1 * s2, s1 * s2, c2], axis=-1)
        else:  # R_z(θ₁) R_y(θ₂) (s x)
            j3 = self._s * np.stack([c1 * c2, s1 * c2, -s2], axis=-1)
        jc = np.stack([j1, j2, j3], axis=-1)
        return jc if self._identity_frame else self._c @ jc

    def singularity_measure(self, joints: ArrayLike) -> Array:
        """|det J| in [0, 1]: 1 with the three axes perpendicular, 0 at gimbal lock.

        |cos θ₂| for a Tait-Bryan gimbal (the default), |sin θ₂| for a proper-Euler one; also the
        sine of the angle between axis 3 and the line of axis 1 (the lock distance). Shape (...).
        """
        th = _as_joints(joints)
        return np.abs(np.sin(th[..., 1]) if self.symmetric else np.cos(th[..., 1]))

    def joint_rates(self, joints: ArrayLike, omega_world: ArrayLike) -> Array:
        """θ̇ [rad/s] (..., 3) with J(θ) θ̇ = ω_world [rad/s], broadcast.

        Grows like |ω|/measure near lock. Within the inverse's free lock zone (measure <=
        lock_tolerance / 2, so also at θ₂ = ±π/2 in floating point) the rates are the
        minimum-norm ones: the aligned joints share their common rate equally, as the inverse
        keeps the split; if ω has a component along the lost direction (a1 × a2 at θ) beyond
        lock_tolerance·|ω|, joints 1 and 3 get +inf (no finite rate exists: a planner treats it as
        "must not move this way here"). Never NaN for finite input.
        """
        th = _as_joints(joints)
        om = _as_vectors3(omega_world, "omega_world")
        J = self.jacobian(th)
        shape = np.broadcast_shapes(J.shape[:-2], om.shape[:-1])
        J = np.broadcast_to(J, (*shape, 3, 3))
        om = np.broadcast_to(om, (*shape, 3))
        j1, j2, j3 = J[..., 0], J[..., 1], J[..., 2]
        # Cramer's rule: rows of J⁻¹ are the cross products of the other columns / det.
        c23, c31, c12 = np.cross(j2, j3), np.cross(j3, j1), np.cross(j1, j2)
        det = np.sum(j1 * c23, axis=-1)
        lock = np.abs(det) <= 0.5 * self.lock_tolerance
        safe = np.where(lock, 1.0, det)[..., None]
        rates = np.stack([np.sum(c * om, axis=-1) for c in (c23, c31, c12)], axis=-1) / safe
        if lock.any():
            along1 = np.sum(j1 * om, axis=-1)
            locked = np.stack(
                [0.5 * along1, np.sum(j2 * om, axis=-1), 0.5 * np.sum(j3 * om, axis=-1)], axis=-1
            )
            lost = np.abs(np.sum(c12 * om, axis=-1)) > self.lock_tolerance * np.linalg.norm(
                om, axis=-1
            )
            locked[..., 0] = np.where(lost, np.inf, locked[..., 0])
            locked[..., 2] = np.where(lost, np.inf, locked[..., 2])
            rates = np.where(lock[..., None], locked, rates)
        return rates


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------


def _split_one(e1: float, e3: float, rho: float, dmax: float) -> tuple[float, float]:
    """Scalar :meth:`Gimbal._split`."""
    g = (e1 - rho * e3 + _PI) % _TWO_PI - _PI
    delta = (0.5 * g - e1 + _PI) % _TWO_PI - _PI
    if delta > dmax:
        delta = dmax
    elif delta < -dmax:
        delta = -dmax
    return (e1 + delta + _PI) % _TWO_PI - _PI, (e3 + rho * delta + _PI) % _TWO_PI - _PI


def _into_limits(theta: Array, ref: Array, lo: Array, hi: Array) -> tuple[Array, NDArray[np.bool_]]:
    """theta + 2πk nearest ``ref`` inside [lo, hi] per joint, and whether every joint has one."""
    k = np.round((ref - theta) / (2 * np.pi))
    with np.errstate(invalid="ignore"):  # inf limits give ±inf bounds, which clip handles
        k_lo = np.ceil((lo - theta) / (2 * np.pi))
        k_hi = np.floor((hi - theta) / (2 * np.pi))
    inside = np.all(k_lo <= k_hi, axis=-1)
    k = np.clip(k, k_lo, k_hi)
    out = theta + 2 * np.pi * k
    # Rounding in theta + 2πk may step just outside an exact limit; the nearest float inside is
    # the same rotation to 1e-16 rad.
    out = np.clip(out, lo, hi)
    return out, inside


def _as_vectors3(x: ArrayLike, name: str) -> Array:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ValueError(f"{name}: expected shape (..., 3), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: expected finite numbers, got {a.tolist()}")
    return a


def _as_joints(x: ArrayLike, name: str = "joints") -> Array:
    return _as_vectors3(x, name)


def _check_axes(axes: Sequence[ArrayLike]) -> tuple[Array, Array, Array, bool, float]:
    """Validated, snapped axes (a1, a2, a3), whether a3 ∥ a1, and s = ±1 (a3 = s·canonical)."""
    try:
        arr = np.asarray(axes, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"axes: expected three 3-vectors, got {axes!r}") from err
    if arr.shape != (3, 3):
        raise ValueError(f"axes: expected three 3-vectors (shape (3, 3)), got shape {arr.shape}")
    for i, a in enumerate(arr):
        n = float(np.linalg.norm(a))
        if not (np.isfinite(a).all() and abs(n - 1.0) <= AXIS_TOLERANCE):
            raise ValueError(
                f"axes: axis {i + 1} must be a unit vector (|a| = 1 ± {AXIS_TOLERANCE:g}), got "
                f"{a.tolist()} with |a| = {n:.9g}"
            )
    a1, a2, a3 = arr / np.linalg.norm(arr, axis=-1, keepdims=True)
    for (i, u), (j, v) in (((1, a1), (2, a2)), ((2, a2), (3, a3))):
        c = float(u @ v)
        if abs(c) > AXIS_TOLERANCE:
            raise ValueError(
                f"axes: axis {i} and axis {j} must be perpendicular, got an angle of "
                f"{math.degrees(math.acos(max(-1.0, min(1.0, c)))):.6g}° between {u.tolist()} and "
                f"{v.tolist()}"
            )
    # Snap to an exact orthonormal set so the frame change is a rotation to rounding.
    a2 = a2 - (a1 @ a2) * a1
    a2 /= np.linalg.norm(a2)
    normal = np.cross(a1, a2)
    c13 = float(a1 @ a3)
    if abs(abs(c13) - 1.0) <= AXIS_TOLERANCE:
        s = 1.0 if c13 > 0 else -1.0
        return a1, a2, s * a1, True, s
    if abs(c13) <= AXIS_TOLERANCE:
        # Canonical inner axis x = a2 × a1 = −normal, so a3 = s x with s = −sign(a3 · normal).
        s = -1.0 if float(a3 @ normal) > 0 else 1.0
        return a1, a2, -s * normal, False, s
    raise ValueError(
        f"axes: axis 1 and axis 3 must be parallel or perpendicular, got an angle of "
        f"{math.degrees(math.acos(max(-1.0, min(1.0, c13)))):.6g}° between {a1.tolist()} and "
        f"{a3.tolist()}"
    )


def _check_limits(limits: Sequence[tuple[float, float]] | None) -> tuple[tuple[float, float], ...]:
    if limits is None:
        return (_UNLIMITED,) * 3
    try:
        pairs = [tuple(float(v) for v in lim) for lim in limits]
    except (TypeError, ValueError) as err:
        raise ValueError(f"limits: expected three (min, max) pairs in rad, got {limits!r}") from err
    if len(pairs) != 3 or any(len(p) != 2 for p in pairs):
        raise ValueError(f"limits: expected three (min, max) pairs in rad, got {limits!r}")
    for i, (lo, hi) in enumerate(pairs):
        if math.isnan(lo) or math.isnan(hi) or not lo <= hi:
            raise ValueError(
                f"limits: {_JOINT_NAMES[i]}: expected min <= max [rad] (±inf allowed), "
                f"got ({lo}, {hi})"
            )
    return tuple(pairs)  # type: ignore[return-value]
