"""Unit quaternions as plain numpy arrays: the algebra every other part of the project speaks.

Usage::

    from controller import quaternion as quat
    q = quat.from_axis_angle([0, 1, 0], np.pi / 2)
    quat.rotate(q, [0, 0, 1])            # -> [1, 0, 0]: the lecture's e^{(π/2) j} k = i

Conventions (stated once, here):

- **Order** (w, x, y, z): scalar first. Arrays have shape ``(..., 4)`` and every function broadcasts
  over the leading axes; a single quaternion is shape ``(4,)``. (scipy stores (x, y, z, w).)
- **Hamilton product**, ``multiply(q1, q2) = q1 q2``; ``i j = k``.
- **Active rotations**: ``rotate(q, v)`` is p' = q p q⁻¹ with p = (0, v). Rotating by q1 and then by
  q2 is rotating by ``multiply(q2, q1)`` (the later rotation stands on the left).
- **Euler parameters**: q = (cos θ/2, n̂ sin θ/2) turns by θ about the unit axis n̂ (right-hand rule).
- **Double cover**: q and −q are the same rotation. Functions that return "the" rotation between
  two orientations (``angle``, ``delta_*``, ``slerp``) take the shorter one unless told otherwise;
  ``canonical`` picks the representative with w >= 0.
- **exp/log** on the Lie algebra ℝ³ (pure quaternions): ``exp(tau) = (cos|tau|, taû sin|tau|)`` and
  ``log`` its inverse with |log q| in [0, π], so ``exp(n̂ θ/2) = q``; the rotation vector is
  ``r = 2 log(q)`` (``from_rotvec``/``to_rotvec``). ``log(-1)`` is π along x by convention: the
  axis of a full turn is arbitrary.
- **Deltas**: the body delta v = 2 log(q1⁻¹ q2) satisfies q2 = q1 exp(v/2) (v in q1's own axes);
  the world delta v = 2 log(q2 q1⁻¹) satisfies q2 = exp(v/2) q1 (v in world axes).
- **Euler angles**: ``seq`` as in scipy: three letters, upper case = intrinsic (about the moving
  axes, ``"ZYX"``: yaw, pitch, roll), lower case = extrinsic (about the fixed axes), no two
  consecutive alike: 12 sequences each. Radians. At gimbal lock (second angle within 1e-7 rad of
  its singular value) the third angle is 0 and the first carries the rotation, as in scipy.
- **Units**: radians everywhere; degrees belong to the user's edge (config files, printing).

Input rules: wrong shapes raise ``ValueError`` naming the shape. NaN or infinite input raises
``ValueError``. Where a *rotation* is meant (``rotate``, ``log``, ``slerp``, ``to_*``, ``angle``,
``delta_*``) the quaternion must have unit norm within ``UNIT_TOLERANCE`` (it is then normalized
silently); a zero quaternion or one further from unit length is rejected. The algebra
(``multiply``, ``conjugate``, ``norm``) takes any finite quaternion. Inputs are never modified.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "UNIT_TOLERANCE",
    "Quaternion",
    "angle",
    "as_rotation",
    "canonical",
    "conjugate",
    "delta_body",
    "delta_world",
    "exp",
    "from_axis_angle",
    "from_euler",
    "from_matrix",
    "from_rotvec",
    "identity",
    "inverse",
    "log",
    "multiply",
    "norm",
    "normalize",
    "rodrigues",
    "rotate",
    "slerp",
    "to_axis_angle",
    "to_euler",
    "to_matrix",
    "to_rotvec",
]

Array = NDArray[np.float64]

#: How far |q| may stray from 1 where a rotation is meant: such input is normalized, beyond it
#: rejected. Admits accumulated rounding and values printed to 7 digits; a hand-typed
#: (0.7071, 0.7071, 0, 0) is 1e-5 off and must go through normalize() on purpose.
UNIT_TOLERANCE = 1e-6

# Treat |q|² within this of 1 as exactly unit: dividing by the norm would only add rounding.
_UNIT_EXACT = 8 * np.finfo(float).eps
# Batches are processed in blocks of this many quaternions so that temporaries stay in cache.
_BLOCK = 8192
_ONES4 = np.ones(4)
_ONES4.flags.writeable = False
# Second Euler angle this close to its singular value counts as gimbal lock (scipy's choice).
_LOCK_EPS = 1e-7


# --------------------------------------------------------------------------------------------
# Input checking
# --------------------------------------------------------------------------------------------


def _as_vectors(x: ArrayLike, name: str, size: int) -> Array:
    """``x`` as float64 of shape (..., size); a view of the caller's array, never written to."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0 or a.shape[-1] != size:
        raise ValueError(f"{name}: expected shape (..., {size}), got {a.shape}")
    return a


def _where(index: tuple[int, ...]) -> str:
    return f" at index {index}" if index else ""


def _require_finite(a: Array, name: str) -> None:
    if not np.isfinite(a).all():
        bad = np.argwhere(~np.isfinite(a))[0][:-1] if a.ndim > 1 else ()
        idx = tuple(int(i) for i in bad)
        raise ValueError(f"{name}: expected finite numbers, got {a[idx].tolist()}{_where(idx)}")


def as_rotation(q: ArrayLike, name: str = "q") -> Array:
    """``q`` as unit quaternion(s), shape (..., 4), float64: normalized when its norm is within
    ``UNIT_TOLERANCE`` of 1, else ``ValueError`` naming ``name`` (a zero, NaN or far-off norm is
    never silently fixed). The check every function here that takes a rotation applies."""
    a = _as_vectors(q, name, 4)
    n2 = _norm2(a)
    if n2.size == 0:
        return a
    lo, hi = n2.min(), n2.max()
    # NaN propagates through min/max and compares False: non-finite input lands here too.
    if not (lo >= 1.0 - 2 * UNIT_TOLERANCE and hi <= 1.0 + 2 * UNIT_TOLERANCE):
        _reject_norm(a, n2, name)
    if lo < 1.0 - _UNIT_EXACT or hi > 1.0 + _UNIT_EXACT:
        a = a / np.sqrt(n2)[..., None]
    return a


def _norm2(a: Array) -> Array:
    """|q|² over the last axis; in cache-sized blocks (3x faster than einsum at 10⁶)."""
    if a.ndim == 1:
        return np.asarray(a @ a)
    flat = a.reshape(-1, 4)
    n2 = np.empty(flat.shape[0])
    squares = np.empty((min(_BLOCK, flat.shape[0]), 4))
    for s in _blocks(flat.shape[0]):
        sq = squares[: s.stop - s.start]
        np.multiply(flat[s], flat[s], out=sq)
        np.matmul(sq, _ONES4, out=n2[s])
    return n2.reshape(a.shape[:-1])


def _reject_norm(a: Array, n2: Array, name: str) -> None:
    _require_finite(a, name)
    bad = np.argwhere(~(np.abs(n2 - 1.0) <= 2 * UNIT_TOLERANCE))[0] if n2.ndim else ()
    idx = tuple(int(i) for i in bad)
    value = a[idx].tolist()
    if n2[idx] == 0:
        raise ValueError(
            f"{name}: a rotation needs a unit quaternion, got zero {value}{_where(idx)}"
        )
    raise ValueError(
        f"{name}: a rotation needs a unit quaternion (|q| = 1 ± {UNIT_TOLERANCE:g}), got |q| = "
        f"{np.sqrt(n2[idx]):.9g} for {value}{_where(idx)}; call normalize() first if it is meant "
        "as a rotation"
    )


def _blocks(n: int) -> Iterator[slice]:
    for start in range(0, n, _BLOCK):
        yield slice(start, min(start + _BLOCK, n))


# --------------------------------------------------------------------------------------------
# The algebra
# --------------------------------------------------------------------------------------------


def identity() -> Array:
    """The identity rotation (1, 0, 0, 0)."""
    return np.array([1.0, 0.0, 0.0, 0.0])


def multiply(q1: ArrayLike, q2: ArrayLike) -> Array:
    """Hamilton product q1 q2, broadcast over leading axes; any finite quaternions.

    Parameters
    ----------
    q1, q2 : array_like, shape (..., 4)
        Quaternions (w, x, y, z).

    Returns
    -------
    ndarray, shape (..., 4)
        The product. As rotations: first q2, then q1.
    """
    a = _as_vectors(q1, "q1", 4)
    b = _as_vectors(q2, "q2", 4)
    shape = np.broadcast_shapes(a.shape, b.shape)
    fa = np.broadcast_to(a, shape).reshape(-1, 4)
    fb = np.broadcast_to(b, shape).reshape(-1, 4)
    out = np.empty((fa.shape[0], 4))
    scratch = np.empty(min(_BLOCK, fa.shape[0]))
    for s in _blocks(fa.shape[0]):
        _multiply_block(fa[s], fb[s], out[s], scratch[: s.stop - s.start])
    if not np.isfinite(out).all():  # one pass catches NaN/inf in either input
        _require_finite(a, "q1")
        _require_finite(b, "q2")
        raise ValueError("multiply: the product overflowed (inputs too large to represent)")
    return out.reshape(shape)


def _multiply_block(a: Array, b: Array, out: Array, t: Array) -> None:
    """Hamilton product of (m, 4) blocks into ``out``, in place through one scratch row ``t``.

    Written with ``out=`` so that no temporary is allocated: at 10⁶ quaternions this runs at
    ~6x the memory-bandwidth floor, where the naive column-wise expression is ~13x.
    """
    mul, add, sub = np.multiply, np.add, np.subtract
    aw, ax, ay, az = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    bw, bx, by, bz = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    ow, ox, oy, oz = out[:, 0], out[:, 1], out[:, 2], out[:, 3]
    mul(aw, bw, out=ow), mul(ax, bx, out=t), sub(ow, t, out=ow)
    mul(ay, by, out=t), sub(ow, t, out=ow), mul(az, bz, out=t), sub(ow, t, out=ow)
    mul(aw, bx, out=ox), mul(ax, bw, out=t), add(ox, t, out=ox)
    mul(ay, bz, out=t), add(ox, t, out=ox), mul(az, by, out=t), sub(ox, t, out=ox)
    mul(aw, by, out=oy), mul(ax, bz, out=t), sub(oy, t, out=oy)
    mul(ay, bw, out=t), add(oy, t, out=oy), mul(az, bx, out=t), add(oy, t, out=oy)
    mul(aw, bz, out=oz), mul(ax, by, out=t), add(oz, t, out=oz)
    mul(ay, bx, out=t), sub(oz, t, out=oz), mul(az, bw, out=t), add(oz, t, out=oz)


def conjugate(q: ArrayLike) -> Array:
    """(w, −x, −y, −z): the inverse rotation for a unit quaternion."""
    a = _as_vectors(q, "q", 4)
    out = a.copy()
    np.negative(out[..., 1:], out=out[..., 1:])
    return out


def norm(q: ArrayLike) -> Array:
    """Euclidean norm |q| over the last axis, shape (...)."""
    a = _as_vectors(q, "q", 4)
    return np.sqrt(np.einsum("...i,...i->...", a, a))


def normalize(q: ArrayLike) -> Array:
    """q / |q|; zero, NaN or infinite quaternions raise ``ValueError``."""
    a = _as_vectors(q, "q", 4)
    _require_finite(a, "q")
    n = norm(a)
    if (n == 0).any():
        idx = tuple(int(i) for i in np.argwhere(n == 0)[0]) if n.ndim else ()
        raise ValueError(f"q: cannot normalize the zero quaternion{_where(idx)}")
    return a / n[..., None]


def inverse(q: ArrayLike) -> Array:
    """True inverse q⁻¹ = conj(q) / |q|², so that q⁻¹ q = 1; equals ``conjugate`` for unit q."""
    a = _as_vectors(q, "q", 4)
    _require_finite(a, "q")
    n2 = np.einsum("...i,...i->...", a, a)
    if (n2 == 0).any():
        idx = tuple(int(i) for i in np.argwhere(n2 == 0)[0]) if n2.ndim else ()
        raise ValueError(f"q: the zero quaternion has no inverse{_where(idx)}")
    return conjugate(a) / n2[..., None]


def canonical(q: ArrayLike) -> Array:
    """The representative of ±q with w > 0; for w == 0, the first non-zero component is > 0.

    Unique for every non-zero quaternion, so canonical(q) == canonical(−q) exactly.
    """
    a = _as_vectors(q, "q", 4)
    _require_finite(a, "q")
    first = np.argmax(a != 0, axis=-1)[..., None]
    lead = np.take_along_axis(a, first, axis=-1)
    return np.where(lead < 0, -a, a)


# --------------------------------------------------------------------------------------------
# Rotating vectors
# --------------------------------------------------------------------------------------------


def rotate(q: ArrayLike, v: ArrayLike) -> Array:
    """Rotate vectors: p' = q p q⁻¹, p = (0, v).

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Unit quaternions (normalized within ``UNIT_TOLERANCE``).
    v : array_like, shape (..., 3)
        Vectors, broadcast against ``q``.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    a = as_rotation(q, "q")
    b = _as_vectors(v, "v", 3)
    _require_finite(b, "v")
    shape = np.broadcast_shapes(a.shape[:-1], b.shape[:-1])
    fq = np.broadcast_to(a, (*shape, 4)).reshape(-1, 4)
    fv = np.broadcast_to(b, (*shape, 3)).reshape(-1, 3)
    out = np.empty((fq.shape[0], 3))
    m = min(_BLOCK, fq.shape[0])
    scratch = np.empty((4, m))
    for s in _blocks(fq.shape[0]):
        _rotate_block(fq[s], fv[s], out[s], scratch[:, : s.stop - s.start])
    return out.reshape(*shape, 3)


def _rotate_block(q: Array, v: Array, out: Array, scratch: Array) -> None:
    """v' = v + w t + u × t with t = 2 u × v for (m, 4) and (m, 3) blocks, in place.

    Two cross products instead of two full quaternion products; ``out=`` everywhere so that no
    temporary is allocated (scratch: (4, m), three rows for t and one for products).
    """
    mul, add, sub = np.multiply, np.add, np.subtract
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    vx, vy, vz = v[:, 0], v[:, 1], v[:, 2]
    tx, ty, tz, p = scratch
    mul(y, vz, out=tx), mul(z, vy, out=p), sub(tx, p, out=tx)
    mul(z, vx, out=ty), mul(x, vz, out=p), sub(ty, p, out=ty)
    mul(x, vy, out=tz), mul(y, vx, out=p), sub(tz, p, out=tz)
    add(scratch[:3], scratch[:3], out=scratch[:3])
    ox, oy, oz = out[:, 0], out[:, 1], out[:, 2]
    mul(w, tx, out=ox), add(ox, vx, out=ox), mul(y, tz, out=p), add(ox, p, out=ox)
    mul(z, ty, out=p), sub(ox, p, out=ox)
    mul(w, ty, out=oy), add(oy, vy, out=oy), mul(z, tx, out=p), add(oy, p, out=oy)
    mul(x, tz, out=p), sub(oy, p, out=oy)
    mul(w, tz, out=oz), add(oz, vz, out=oz), mul(x, ty, out=p), add(oz, p, out=oz)
    mul(y, tx, out=p), sub(oz, p, out=oz)


def rodrigues(v: ArrayLike, axis: ArrayLike, angle: ArrayLike) -> Array:
    """The lecture's Rodrigues formula: v cos θ + (n̂ × v) sin θ + n̂ (n̂ · v)(1 − cos θ).

    An independent route to the same rotation as ``rotate(from_axis_angle(axis, θ), v)``, for
    cross-checks and teaching. ``axis`` need not be unit length (it is normalized); θ in radians.
    """
    vec = _as_vectors(v, "v", 3)
    n = _unit_axis(axis)
    th = np.asarray(angle, dtype=np.float64)[..., None]
    _require_finite(vec, "v")
    _require_finite(th, "angle")
    c, s = np.cos(th), np.sin(th)
    return vec * c + np.cross(n, vec) * s + n * np.sum(n * vec, axis=-1, keepdims=True) * (1 - c)


# --------------------------------------------------------------------------------------------
# Axis-angle, exp/log, rotation vectors
# --------------------------------------------------------------------------------------------


def _unit_axis(axis: ArrayLike) -> Array:
    n = _as_vectors(axis, "axis", 3)
    _require_finite(n, "axis")
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    if (length == 0).any():
        raise ValueError("axis: expected a non-zero vector, got [0, 0, 0]")
    return n / length


def _vector_norm(v: Array) -> Array:
    """|v| over the last axis, exact in relative terms even for |v| < 1e-154, where the squares
    would underflow into subnormals (the rare tiny entries are rescaled and recomputed)."""
    n = np.asarray(np.linalg.norm(v, axis=-1))
    tiny = (n < 1e-150) & (n > 0)
    if tiny.any():
        w = v[tiny]
        scale = np.abs(w).max(axis=-1, keepdims=True)
        n = n.copy()
        n[tiny] = scale[:, 0] * np.linalg.norm(w / scale, axis=-1)
    return n


def from_axis_angle(axis: ArrayLike, angle: ArrayLike) -> Array:
    """Euler parameters (cos θ/2, n̂ sin θ/2).

    Parameters
    ----------
    axis : array_like, shape (..., 3)
        Rotation axis; normalized here, must be non-zero.
    angle : array_like, shape (...)
        Rotation angle θ in radians, right-hand rule about ``axis``. Any real value: 2π gives −1,
        the same rotation as the identity but the other point of S³.
    """
    n = _unit_axis(axis)
    half = 0.5 * np.asarray(angle, dtype=np.float64)
    _require_finite(half, "angle")
    half = half[..., None]
    shape = np.broadcast_shapes(n.shape, half.shape)
    out = np.empty((*shape[:-1], 4))
    out[..., :1] = np.cos(half)
    out[..., 1:] = n * np.sin(half)
    return out


def to_axis_angle(q: ArrayLike) -> tuple[Array, Array]:
    """(axis, angle) with angle in [0, π] after choosing the shorter of ±q.

    At angle 0 the axis is (1, 0, 0) by convention (any axis is correct; this one is defined).
    Returns axis of shape (..., 3) and angle of shape (...).
    """
    a = as_rotation(q, "q")
    a = np.where(a[..., :1] < 0, -a, a)
    s = _vector_norm(a[..., 1:])
    ang = 2.0 * np.arctan2(s, a[..., 0])
    safe = np.where(s > 0, s, 1.0)[..., None]
    axis = np.where(s[..., None] > 0, a[..., 1:] / safe, np.array([1.0, 0.0, 0.0]))
    return axis, ang


def exp(tau: ArrayLike) -> Array:
    """Exponential of the pure quaternion (0, tau): (cos|tau|, taû sin|tau|), shape (..., 4).

    ``tau`` is n̂ θ/2 for a rotation by θ about n̂ (the lecture's exp map, Lie algebra ≅ ℝ³).
    """
    t = _as_vectors(tau, "tau", 3)
    _require_finite(t, "tau")
    th = np.linalg.norm(t, axis=-1, keepdims=True)
    out = np.empty((*t.shape[:-1], 4))
    out[..., :1] = np.cos(th)
    # np.sinc(x) = sin(πx)/(πx), exact at 0 and accurate near it: no small-angle branch needed.
    out[..., 1:] = t * np.sinc(th / np.pi)
    return out


def log(q: ArrayLike) -> Array:
    """Logarithm of a unit quaternion: tau in ℝ³ with exp(tau) = q and |tau| in [0, π].

    No representative is chosen: log(−q) ≠ log(q) (their norms add to π). ``log(-1)`` is
    (π, 0, 0) by convention. Accurate to a few ulps at any angle: the angle comes from
    atan2(|v|, w), never from acos(w).
    """
    a = as_rotation(q, "q")
    v = a[..., 1:]
    s = _vector_norm(v)
    half = np.arctan2(s, a[..., 0])
    factor = np.where(s > 0, half / np.where(s > 0, s, 1.0), 1.0)
    out = v * factor[..., None]
    # The single point where the axis is undefined: q = −1, a full turn about any axis.
    minus_one = (s == 0) & (a[..., 0] < 0)
    if minus_one.any():
        out = np.where(minus_one[..., None], np.array([np.pi, 0.0, 0.0]), out)
    return out


def from_rotvec(r: ArrayLike) -> Array:
    """Quaternion of the rotation vector r = θ n̂ (radians): exp(r / 2)."""
    return exp(0.5 * _as_vectors(r, "r", 3))


def to_rotvec(q: ArrayLike) -> Array:
    """Rotation vector 2 log(q) of the shorter representative: |r| <= π."""
    a = as_rotation(q, "q")
    return 2.0 * log(np.where(a[..., :1] < 0, -a, a))


def delta_body(q1: ArrayLike, q2: ArrayLike, shortest: bool = True) -> Array:
    """Rotation vector v = 2 log(q1⁻¹ q2), in q1's own axes, with q2 = q1 exp(v/2).

    With ``shortest`` (default) |v| <= π and the identity holds up to the sign of q2.
    """
    rel = multiply(conjugate(as_rotation(q1, "q1")), as_rotation(q2, "q2"))
    return to_rotvec(rel) if shortest else 2.0 * log(rel)


def delta_world(q1: ArrayLike, q2: ArrayLike, shortest: bool = True) -> Array:
    """Rotation vector v = 2 log(q2 q1⁻¹), in world axes, with q2 = exp(v/2) q1.

    Equals ``rotate(q1, delta_body(q1, q2))`` (except for a full turn with ``shortest=False``,
    whose axis is arbitrary: see ``log``). With ``shortest`` (default) |v| <= π.
    """
    rel = multiply(as_rotation(q2, "q2"), conjugate(as_rotation(q1, "q1")))
    return to_rotvec(rel) if shortest else 2.0 * log(rel)


def angle(q1: ArrayLike, q2: ArrayLike) -> Array:
    """Geodesic angle in [0, π] between the orientations q1 and q2, respecting q ≡ −q.

    4 atan2(|q1 − q2|, |q1 + q2|) with q2's sign chosen to be near q1: exact for tiny angles,
    where acos of a dot product near 1 would lose half the digits.
    """
    a = as_rotation(q1, "q1")
    b = as_rotation(q2, "q2")
    d = np.linalg.norm(a - b, axis=-1)
    s = np.linalg.norm(a + b, axis=-1)
    return 4.0 * np.arctan2(np.minimum(d, s), np.maximum(d, s))


# --------------------------------------------------------------------------------------------
# SLERP
# --------------------------------------------------------------------------------------------


def slerp(q1: ArrayLike, q2: ArrayLike, t: ArrayLike, shortest: bool = True) -> Array:
    """Spherical linear interpolation q1 exp(t log(q1⁻¹ q2)), at constant angular speed.

    Parameters
    ----------
    q1, q2 : array_like, shape (..., 4)
        Unit quaternions: the path runs from q1 (t = 0) to q2 (t = 1).
    t : array_like, shape (...)
        Interpolation parameter, broadcast against the leading axes of q1 and q2 (an array of t
        with single q1, q2 gives a path). Values outside [0, 1] extrapolate along the same great
        circle.
    shortest : bool
        Take the shorter arc between the rotations (the default). ``False`` keeps the path of S³
        from q1 to q2 exactly as given, which may turn the long way (> π).

    Notes
    -----
    Deterministic edge cases: with ``shortest``, q2 is flipped only when q1 · q2 < 0, so between
    two rotations exactly π apart (q1 · q2 = 0) the path runs towards q2 as given. slerp(q, −q, t)
    is q with ``shortest`` and a full turn about q's own x axis without it (``log(-1)``).
    """
    a = as_rotation(q1, "q1")
    b = as_rotation(q2, "q2")
    tt = np.asarray(t, dtype=np.float64)
    _require_finite(tt, "t")
    shape = np.broadcast_shapes(a.shape[:-1], b.shape[:-1], tt.shape)
    fa = np.broadcast_to(a, (*shape, 4)).reshape(-1, 4)
    fb = np.broadcast_to(b, (*shape, 4)).reshape(-1, 4)
    ft = np.broadcast_to(tt, shape).reshape(-1)
    out = np.empty((fa.shape[0], 4))
    for s in _blocks(fa.shape[0]):
        out[s] = _slerp_block(fa[s], fb[s], ft[s], shortest)
    return out.reshape(*shape, 4)


def _slerp_block(a: Array, b: Array, t: Array, shortest: bool) -> Array:
    """(m, 4) blocks: sin((1−t)Ω)/sin Ω · a + sin(tΩ)/sin Ω · b, Ω the S³ angle from a to b.

    The same curve as a exp(t log(a⁻¹ b)), in one pass with no quaternion products. Ω comes from
    2 atan2(|a − b|, |a + b|) (exact when tiny); below Ω = 1e-4 the ratios use their Taylor
    series. Where sin Ω is small because Ω is near π (nearly antipodal, only without
    ``shortest``) the ratios lose digits, and those rows take the exp/log route instead.
    """
    dot = np.einsum("ij,ij->i", a, b)
    if shortest:
        flip = dot < 0
        if flip.any():
            b = np.where(flip[:, None], -b, b)
    omega = 2.0 * np.arctan2(np.linalg.norm(a - b, axis=1), np.linalg.norm(a + b, axis=1))
    sin_omega = np.sin(omega)
    small = omega < 1e-4
    near_pi = (sin_omega < 1e-3) & ~small
    safe = np.where(small | near_pi, 1.0, sin_omega)
    u = 1.0 - t
    ca = np.where(small, u * (1 + (1 - u * u) * omega * omega / 6), np.sin(u * omega) / safe)
    cb = np.where(small, t * (1 + (1 - t * t) * omega * omega / 6), np.sin(t * omega) / safe)
    out = ca[:, None] * a + cb[:, None] * b
    if near_pi.any():
        out[near_pi] = _slerp_exp_log(a[near_pi], b[near_pi], t[near_pi], shortest)
    return out


def _slerp_exp_log(a: Array, b: Array, t: Array, shortest: bool) -> Array:
    """slerp by its definition a exp(t log(a⁻¹ b)): the reference, exact near Ω = π."""
    tt = t
    rel = multiply(conjugate(a), b)
    if shortest:
        rel = np.where(rel[..., :1] < 0, -rel, rel)
    else:
        # q2 = −q1 leaves rounding noise (~1e-17) in the vector part of q1⁻¹ q2, and log would
        # take that noise as the axis of the full turn. Snap it to exactly −1 so the documented
        # axis (q1's own x, from log(−1)) holds, the same in a batch and one at a time.
        noise_only = np.abs(rel[..., 1:]).max(axis=-1, keepdims=True) <= _UNIT_EXACT
        full_turn = (rel[..., :1] < 0) & noise_only
        if full_turn.any():
            rel = np.where(full_turn, -identity(), rel)
    step = exp(tt[..., None] * log(rel))
    return multiply(a, step)


# --------------------------------------------------------------------------------------------
# Rotation matrices
# --------------------------------------------------------------------------------------------


def to_matrix(q: ArrayLike) -> Array:
    """Rotation matrix R with R v = rotate(q, v), shape (..., 3, 3)."""
    a = as_rotation(q, "q")
    w, x, y, z = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    out = np.empty((*a.shape[:-1], 3, 3))
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    out[..., 0, 0] = 1 - 2 * (yy + zz)
    out[..., 0, 1] = 2 * (xy - wz)
    out[..., 0, 2] = 2 * (xz + wy)
    out[..., 1, 0] = 2 * (xy + wz)
    out[..., 1, 1] = 1 - 2 * (xx + zz)
    out[..., 1, 2] = 2 * (yz - wx)
    out[..., 2, 0] = 2 * (xz - wy)
    out[..., 2, 1] = 2 * (yz + wx)
    out[..., 2, 2] = 1 - 2 * (xx + yy)
    return out


#: Largest deviation of RᵀR from I (and of det R from 1) accepted by ``from_matrix``.
MATRIX_TOLERANCE = 1e-6


def from_matrix(R: ArrayLike) -> Array:
    """Unit quaternion (w >= 0 where unambiguous) of proper rotation matrices, shape (..., 4).

    Shepperd/Markley: the quaternion is built from whichever of trace, R₀₀, R₁₁, R₂₂ is largest,
    so no square root of a near-zero number decides the result; exact at 180° turns.
    Matrices further than ``MATRIX_TOLERANCE`` from orthonormal, or reflections, are rejected.
    """
    m = np.asarray(R, dtype=np.float64)
    if m.ndim < 2 or m.shape[-2:] != (3, 3):
        raise ValueError(f"R: expected shape (..., 3, 3), got {m.shape}")
    _require_finite(m.reshape(*m.shape[:-2], 9), "R")
    gram = np.einsum("...ji,...jk->...ik", m, m) - np.eye(3)
    err = np.abs(gram).max(axis=(-2, -1))
    det = np.linalg.det(m)
    bad = ~((err <= MATRIX_TOLERANCE) & (np.abs(det - 1) <= MATRIX_TOLERANCE))
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0]) if bad.ndim else ()
        raise ValueError(
            f"R: expected a proper rotation matrix (RᵀR = I, det R = 1 within "
            f"{MATRIX_TOLERANCE:g}), got max|RᵀR − I| = {err[idx]:.3g}, det R = {det[idx]:.6g}"
            f"{_where(idx)}"
        )
    r00, r11, r22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    tr = r00 + r11 + r22
    choice = np.argmax(np.stack([tr, r00, r11, r22], axis=-1), axis=-1)
    d21, d02, d10 = (
        m[..., 2, 1] - m[..., 1, 2],
        m[..., 0, 2] - m[..., 2, 0],
        m[..., 1, 0] - m[..., 0, 1],
    )
    s01, s02, s12 = (
        m[..., 0, 1] + m[..., 1, 0],
        m[..., 0, 2] + m[..., 2, 0],
        m[..., 1, 2] + m[..., 2, 1],
    )
    candidates = np.stack(
        [
            np.stack([1 + tr, d21, d02, d10], axis=-1),
            np.stack([d21, 1 + 2 * r00 - tr, s01, s02], axis=-1),
            np.stack([d02, s01, 1 + 2 * r11 - tr, s12], axis=-1),
            np.stack([d10, s02, s12, 1 + 2 * r22 - tr], axis=-1),
        ],
        axis=-2,
    )
    q = np.take_along_axis(candidates, choice[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


# --------------------------------------------------------------------------------------------
# Euler angles
# --------------------------------------------------------------------------------------------

_AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


def _parse_seq(seq: Any) -> tuple[list[int], bool]:
    """Axis indices and whether the sequence is intrinsic; ``ValueError`` listing the valid form."""
    valid = (
        isinstance(seq, str)
        and len(seq) == 3
        and (set(seq) <= set("xyz") or set(seq) <= set("XYZ"))
    )
    if not valid or seq[0] == seq[1] or seq[1] == seq[2]:
        raise ValueError(
            "seq: expected 3 axes, all from 'xyz' (extrinsic) or all from 'XYZ' (intrinsic), "
            f"no two consecutive alike (e.g. 'ZYX', 'xyz', 'ZXZ'); got {seq!r}"
        )
    return [_AXIS_INDEX[c] for c in seq.lower()], seq.isupper()


def _elementary(axis: int, angles: Array) -> Array:
    out = np.zeros((*angles.shape, 4))
    out[..., 0] = np.cos(0.5 * angles)
    out[..., 1 + axis] = np.sin(0.5 * angles)
    return out


def from_euler(angles: ArrayLike, seq: str) -> Array:
    """Quaternion of Euler angles (radians), same meaning as scipy's ``Rotation.from_euler``.

    Intrinsic ``"ZYX"`` with angles (a, b, c) is q_z(a) q_y(b) q_x(c): about z, then about the
    new y, then the newest x. Extrinsic ``"xyz"`` with (a, b, c) is q_z(c) q_y(b) q_x(a): about
    the fixed x, then fixed y, then fixed z; it equals intrinsic "ZYX" with the angles reversed.
    """
    axes, intrinsic = _parse_seq(seq)
    ang = _as_vectors(angles, "angles", 3)
    _require_finite(ang, "angles")
    q1, q2, q3 = (_elementary(ax, ang[..., i]) for i, ax in enumerate(axes))
    if intrinsic:
        return multiply(multiply(q1, q2), q3)
    return multiply(q3, multiply(q2, q1))


def _euler_block(
    q: Array,
    out: Array,
    axes: tuple[int, int, int],
    symmetric: bool,
    sign: int,
    intrinsic: bool,
    scratch: Array,
    mask: NDArray[np.bool_],
) -> None:
    """Euler angles of an (m, 4) block into ``out`` (m, 3); see ``to_euler``.

    In place on contiguous scratch rows (11, m): strided operands and fresh temporaries cost
    more here than the three atan2 calls, and np.mod alone would cost as much as all of them.
    """
    i, j, k = axes
    first, third = (2, 0) if intrinsic else (0, 2)
    soa, (a, b, c, d, half_sum, half_diff, mid) = scratch[:4], scratch[4:]
    np.copyto(soa, q.T)
    w, qi, qj, qk = soa[0], soa[1 + i], soa[1 + j], soa[1 + k]
    # The permuted quaternion (a, b, c, d) of Bernardes & Viollet, eq. (16)-(17).
    if symmetric:
        np.copyto(a, w), np.copyto(b, qi), np.copyto(c, qj), np.multiply(qk, sign, out=d)
    else:
        np.subtract(w, qj, out=a), np.add(qj, w, out=c)
        if sign > 0:
            np.add(qi, qk, out=b), np.subtract(qk, qi, out=d)
        else:
            np.subtract(qi, qk, out=b), np.add(qk, qi, out=d), np.negative(d, out=d)
    np.arctan2(b, a, out=half_sum)
    np.arctan2(d, c, out=half_diff)
    # mid = 2 atan2(|(c, d)|, |(a, b)|): exact near 0 and π, unlike acos.
    np.multiply(c, c, out=c), np.multiply(d, d, out=d), np.add(c, d, out=c), np.sqrt(c, out=c)
    np.multiply(a, a, out=a), np.multiply(b, b, out=b), np.add(a, b, out=a), np.sqrt(a, out=a)
    np.arctan2(c, a, out=mid)
    np.multiply(mid, 2.0, out=mid)
    np.subtract(half_sum, half_diff, out=a)  # the first angle (in extrinsic order)
    np.add(half_sum, half_diff, out=b)  # the third
    np.less_equal(mid, _LOCK_EPS, out=mask)
    low_any = mask.any()
    high = mid >= np.pi - _LOCK_EPS
    if low_any or high.any():
        # The second angle is at its singular value: only the sum (or difference) of the other
        # two is defined. Put it all in the output's first angle, the third is 0 (scipy's rule).
        low = mask.copy()
        lock = low | high
        carried = np.where(low, 2.0 * half_sum, (2.0 if intrinsic else -2.0) * half_diff)
        first_out, third_out = (b, a) if intrinsic else (a, b)
        first_out[lock] = carried[lock]
        third_out[lock] = 0.0
    if not symmetric:
        if sign < 0:
            np.negative(b, out=b)
        np.subtract(mid, 0.5 * np.pi, out=mid)
    # Wrap into [−π, π) like scipy; the first and third angles lie in (−2π, 2π] here.
    for angle_row in (a, b):
        np.greater_equal(angle_row, np.pi, out=mask)
        np.subtract(angle_row, 2 * np.pi, out=angle_row, where=mask)
        np.less(angle_row, -np.pi, out=mask)
        np.add(angle_row, 2 * np.pi, out=angle_row, where=mask)
    out[:, first], out[:, 1], out[:, third] = a, mid, b


def to_euler(q: ArrayLike, seq: str) -> Array:
    """Euler angles (radians) of unit quaternions, same meaning and ranges as scipy's ``as_euler``.

    First and third angle in [−π, π); second in [−π/2, π/2] for sequences with three different
    axes, [0, π] for symmetric ones (``"ZXZ"``). At gimbal lock the third angle is 0: never NaN.

    The direct method of Bernardes & Viollet (PLoS ONE 17(11), 2022): no matrix, one atan2 per
    angle, accurate everywhere including the second angle near its limits.
    """
    axes, intrinsic = _parse_seq(seq)
    a = as_rotation(q, "q")
    # Solve the extrinsic problem; an intrinsic sequence is the extrinsic one reversed.
    i, j, k = axes[::-1] if intrinsic else axes
    symmetric = i == k
    if symmetric:
        k = 3 - i - j
    sign = (i - j) * (j - k) * (k - i) // 2  # +1 for a cyclic order (xyz), −1 otherwise
    flat = a.reshape(-1, 4)
    out = np.empty((flat.shape[0], 3))
    m = min(_BLOCK, flat.shape[0])
    scratch, mask = np.empty((11, m)), np.empty(m, dtype=bool)
    for s in _blocks(flat.shape[0]):
        n = s.stop - s.start
        _euler_block(
            flat[s], out[s], (i, j, k), symmetric, sign, intrinsic, scratch[:, :n], mask[:n]
        )
    return out.reshape(*a.shape[:-1], 3)


# --------------------------------------------------------------------------------------------
# A small value class for readable scalar code (lessons, the REPL)
# --------------------------------------------------------------------------------------------


class Quaternion:
    """An immutable quaternion (w, x, y, z) over the functions of this module; any finite one
    for the algebra (``*``, ``inv``, ``norm``), a unit one where a rotation is meant.

    For readable teaching code, not speed: ``q2 * q1`` is ``multiply``, ``q.rotate(v)`` is
    ``rotate``. Equality (``==``) is exact and component-wise; ``q.equivalent(p)`` compares as
    rotations (q ≡ −q).

    >>> qz = Quaternion.from_axis_angle([0, 0, 1], np.pi / 2)
    >>> qz.rotate([1, 0, 0]).round(12) + 0.0
    array([0., 1., 0.])
    """

    __slots__ = ("_q",)
    _q: Array

    def __init__(self, w: float = 1.0, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> None:
        q = np.array([w, x, y, z], dtype=np.float64)
        _require_finite(q, "Quaternion")
        q.flags.writeable = False
        object.__setattr__(self, "_q", q)

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError("Quaternion is immutable")

    @classmethod
    def from_array(cls, q: ArrayLike) -> Quaternion:
        a = _as_vectors(q, "q", 4)
        if a.shape != (4,):
            raise ValueError(f"q: expected shape (4,) for one Quaternion, got {a.shape}")
        return cls(*a.tolist())

    @classmethod
    def identity(cls) -> Quaternion:
        return cls()

    @classmethod
    def from_axis_angle(cls, axis: ArrayLike, angle: float) -> Quaternion:
        return cls.from_array(from_axis_angle(axis, angle))

    @classmethod
    def from_rotvec(cls, r: ArrayLike) -> Quaternion:
        return cls.from_array(from_rotvec(r))

    @classmethod
    def from_euler(cls, angles: ArrayLike, seq: str) -> Quaternion:
        return cls.from_array(from_euler(angles, seq))

    @classmethod
    def from_matrix(cls, R: ArrayLike) -> Quaternion:
        return cls.from_array(from_matrix(R))

    @classmethod
    def exp(cls, tau: ArrayLike) -> Quaternion:
        return cls.from_array(exp(tau))

    @property
    def w(self) -> float:
        return float(self._q[0])

    @property
    def x(self) -> float:
        return float(self._q[1])

    @property
    def y(self) -> float:
        return float(self._q[2])

    @property
    def z(self) -> float:
        return float(self._q[3])

    @property
    def array(self) -> Array:
        """The components as a read-only (4,) array."""
        return self._q

    @property
    def vector(self) -> Array:
        """The vector part (x, y, z)."""
        return self._q[1:]

    def __array__(self, dtype: Any = None, copy: Any = None) -> Array:
        return self._q.astype(dtype or np.float64, copy=True)

    def __iter__(self) -> Iterator[float]:
        return iter(self._q.tolist())

    def __mul__(self, other: Quaternion | float) -> Quaternion:
        if isinstance(other, Quaternion):
            return Quaternion.from_array(multiply(self._q, other._q))
        if isinstance(other, int | float):
            return Quaternion.from_array(self._q * float(other))
        return NotImplemented

    def __rmul__(self, other: float) -> Quaternion:
        if isinstance(other, int | float):
            return Quaternion.from_array(self._q * float(other))
        return NotImplemented

    def __neg__(self) -> Quaternion:
        return Quaternion.from_array(-self._q)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Quaternion) and bool(np.array_equal(self._q, other._q))

    def __hash__(self) -> int:
        return hash(tuple(self._q.tolist()))

    def __repr__(self) -> str:
        w, x, y, z = self._q.tolist()
        return f"Quaternion(w={w!r}, x={x!r}, y={y!r}, z={z!r})"

    def __str__(self) -> str:
        w, x, y, z = self._q.tolist()
        return f"({w:+.6f}, {x:+.6f}, {y:+.6f}, {z:+.6f})"

    def conj(self) -> Quaternion:
        return Quaternion.from_array(conjugate(self._q))

    def inv(self) -> Quaternion:
        return Quaternion.from_array(inverse(self._q))

    def norm(self) -> float:
        return float(norm(self._q))

    def normalized(self) -> Quaternion:
        return Quaternion.from_array(normalize(self._q))

    def canonical(self) -> Quaternion:
        return Quaternion.from_array(canonical(self._q))

    def rotate(self, v: ArrayLike) -> Array:
        return rotate(self._q, v)

    def log(self) -> Array:
        return log(self._q)

    def to_rotvec(self) -> Array:
        return to_rotvec(self._q)

    def to_axis_angle(self) -> tuple[Array, float]:
        axis, ang = to_axis_angle(self._q)
        return axis, float(ang)

    def to_matrix(self) -> Array:
        return to_matrix(self._q)

    def to_euler(self, seq: str) -> Array:
        return to_euler(self._q, seq)

    def angle_to(self, other: Quaternion) -> float:
        return float(angle(self._q, other._q))

    def equivalent(self, other: Quaternion, atol: float = 1e-12) -> bool:
        """Same rotation (q ≡ −q), within ``atol`` radians."""
        return self.angle_to(other) <= atol

    def slerp(self, other: Quaternion, t: float) -> Quaternion:
        return Quaternion.from_array(slerp(self._q, other._q, t))
