"""The printable parts (models/parts/, from models/make_parts.py) fit, move and are the model.

These tests read the committed outputs only (STL, models/gimbal.xml, the collision pieces, the
manifest): build123d is not needed. Run with ``-s`` to see the measured figures.
"""

from __future__ import annotations

import hashlib
import importlib.util
import itertools
import json
import math
import os
import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial import ConvexHull

ROOT = Path(__file__).resolve().parent.parent
PARTS = ROOT / "models" / "parts"
XML = ROOT / "models" / "gimbal.xml"  # the simulator's model (sim.model.GIMBAL_XML)
MANIFEST = json.loads((PARTS / "manifest.json").read_text())
COLLISION = json.loads((PARTS / "collision.json").read_text())
P = MANIFEST["params"]
GAP_GOAL = 2.0  # [mm] smallest clearance between parts moving against each other
HORIZON = 0.010  # [m] the sweep measures gaps up to this; farther pairs are only "farther"

_spec = importlib.util.spec_from_file_location("make_parts", ROOT / "models" / "make_parts.py")
make_parts = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_parts)


def read_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (n, 3), triangles (m, 3)) of a binary STL, vertices merged by position."""
    data = path.read_bytes()
    (n,) = np.frombuffer(data[80:84], dtype="<u4")
    rec = np.frombuffer(
        data[84 : 84 + 50 * n], dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]
    )
    tri = rec["v"].reshape(-1, 3).astype(float)
    uniq, inv = np.unique(tri, axis=0, return_inverse=True)
    return uniq, inv.reshape(-1, 3)


def stl_files() -> list[Path]:
    return sorted(PARTS.rglob("*.stl"))


def collision_spec() -> mujoco.MjSpec:
    """models/gimbal.xml with the clearance sweep's convex pieces (models/parts/collision.json)
    added to their bodies as massless group-3 mesh geoms. Only the sweep needs them: in the model
    itself ~400 more geoms would make every physics step of every run ~2.4x slower."""
    spec = mujoco.MjSpec.from_file(str(XML))
    for body, pieces in COLLISION["bodies"].items():
        b = spec.body(body)
        for name, verts in pieces.items():
            spec.add_mesh(name=name, uservert=np.ravel(verts).tolist())
            b.add_geom(
                name=name,
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=name,
                group=3,
                density=0.0,
                contype=0,
                conaffinity=0,
                rgba=[0.9, 0.2, 0.9, 0.3],
            )
    return spec


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    """The model with the collision pieces (see collision_spec)."""
    return collision_spec().compile()


# ---- the outputs are the parameters' -------------------------------------------------------------


def test_outputs_match_parameters() -> None:
    """The committed files are what models/make_parts.py makes of today's parameters."""
    assert MANIFEST["params_sha256"] == make_parts.params_hash(), (
        "models/make_parts.py's PARAMS changed since the parts were generated: run "
        "`pip install -e '.[cad]' && python models/make_parts.py` and commit models/parts/"
    )
    assert MANIFEST["script_sha256"] == make_parts.script_hash(), (
        "models/make_parts.py changed since the parts were generated: regenerate them "
        "(`python models/make_parts.py`) and commit models/parts/"
    )
    assert json.loads(json.dumps(make_parts.PARAMS)) == P
    listed = MANIFEST["outputs"]
    on_disk = {
        str(q.relative_to(PARTS))
        for q in PARTS.rglob("*")
        if q.suffix in (".step", ".stl", ".3mf", ".json", ".xml") and q.name != "manifest.json"
    }
    assert on_disk == set(listed), (
        f"files not in the manifest or missing: {sorted(on_disk ^ set(listed))}"
    )
    for rel, digest in listed.items():
        assert hashlib.sha256((PARTS / rel).read_bytes()).hexdigest() == digest, (
            f"{rel} edited by hand"
        )
    assert hashlib.sha256(XML.read_bytes()).hexdigest() == MANIFEST["model"]["gimbal.xml"], (
        "models/gimbal.xml edited by hand: edit models/make_parts.py and regenerate"
    )


# ---- meshes ------------------------------------------------------------------------------------


def watertight_problems(v: np.ndarray, f: np.ndarray) -> list[str]:
    """What keeps a triangle mesh from being closed, manifold and consistently oriented, with a
    positive enclosed volume (empty: watertight)."""
    problems = []
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    _, counts = np.unique(directed, axis=0, return_counts=True)
    if counts.max() > 1:
        problems.append(f"{int((counts > 1).sum())} edges used twice in one direction")
    _, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    if (counts != 2).any():
        problems.append(f"{int((counts != 2).sum())} edges not shared by two triangles")
    tri = v[f]
    volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6
    if volume <= 0:
        problems.append(f"enclosed volume {volume:.1f} mm^3, expected > 0 (inside out?)")
    return problems


@pytest.mark.parametrize("path", stl_files(), ids=lambda q: str(q.relative_to(PARTS)))
def test_stl_is_watertight(path: Path) -> None:
    """Every edge is shared by exactly two triangles, once in each direction (closed, manifold,
    consistently oriented), and the enclosed volume is positive."""
    v, f = read_stl(path)
    assert not watertight_problems(v, f), f"{path.name}: {watertight_problems(v, f)}"


def test_watertight_check_finds_holes_and_flips() -> None:
    """The check fails a box with a triangle missing and a box with a triangle flipped."""
    v, f = read_stl(PARTS / "mesh" / "tile_xpos.stl")  # a plain box, 12 triangles
    assert not watertight_problems(v, f)
    assert watertight_problems(v, f[1:])
    flipped = f.copy()
    flipped[0] = flipped[0][::-1]
    assert watertight_problems(v, flipped)


def _volume(path: Path) -> float:
    v, f = read_stl(path)
    tri = v[f]
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6)


@pytest.mark.parametrize(
    "part", ["base", "outer_ring", "middle_ring", "inner_ring", "payload", "dummy"]
)
def test_print_pieces_are_the_part(part: str) -> None:
    """A part's print pieces (its ring segments) add up to the part the model is made of, and to
    the CAD volume in the manifest (within 0.5 %)."""
    pieces = sorted((PARTS / "print").glob(f"{part}*.stl"))
    pieces = [q for q in pieces if "_tile_" not in q.name]
    assert pieces, f"no print piece of {part}"
    printed = sum(_volume(q) for q in pieces)
    modelled = _volume(PARTS / "mesh" / f"{part}.stl")
    cad = MANIFEST["figures"]["parts"][part]["volume_cm3"] * 1000
    assert printed == pytest.approx(modelled, rel=5e-3)
    assert modelled == pytest.approx(cad, rel=5e-3)


def test_print_pieces_fit_the_bed() -> None:
    """Every print piece's footprint fits the 220 x 220 mm bed at some turn on it."""
    rows = []
    for path in sorted((PARTS / "print").glob("*.stl")):
        v, _ = read_stl(path)
        deg, sx, sy = make_parts.bed_fit(v)
        rows.append((path.stem, deg, sx, sy, float(v[:, 2].max())))
        assert max(sx, sy) <= make_parts.BED, f"{path.name}: footprint {sx:.1f} x {sy:.1f} mm"
        assert v[:, 2].min() == pytest.approx(0.0, abs=1e-4), f"{path.name}: not on the bed"
    print("\nprint pieces: footprint on the bed [mm] (turned by), height [mm]")
    for name, deg, sx, sy, h in rows:
        print(f"  {name:22s} {sx:6.1f} x {sy:6.1f} ({deg:2.0f} deg)  h {h:5.1f}")


# ---- the collision pieces cover the printed parts ------------------------------------------------


def _hulls(model: mujoco.MjModel, part: str) -> list[np.ndarray]:
    """Halfspace equations (k, 4) of the convex collision pieces ``<part>_c<i>`` [mm]."""
    out = []
    for g in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
        if name and name.startswith(part + "_c") and name[len(part) + 2 :].isdigit():
            mesh = model.geom_dataid[g]
            a, n = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
            verts = model.mesh_vert[a : a + n].astype(float)
            # Mesh vertices are stored in the mesh frame; put them back in the part frame.
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, model.geom_quat[g])
            world = verts @ rot.reshape(3, 3).T + model.geom_pos[g]
            out.append(ConvexHull(world * 1000).equations)
    return out


@pytest.mark.parametrize("part", ["base", "outer_ring", "middle_ring", "inner_ring", "payload"])
def test_collision_pieces_cover_the_part(model: mujoco.MjModel, part: str) -> None:
    """Every vertex of the printed part's mesh lies in one of its convex collision pieces (within
    0.05 mm), so the clearance sweep measures gaps no larger than the printed parts' own."""
    v, _ = read_stl(PARTS / "mesh" / f"{part}.stl")  # the part's body frame is the centre's
    inside = np.zeros(len(v), dtype=bool)
    for eq in _hulls(model, part):
        inside |= (v @ eq[:, :3].T + eq[:, 3] <= 0.05).all(axis=1)
    assert inside.all(), (
        f"{part}: {int((~inside).sum())} vertices outside every collision piece, "
        f"e.g. {v[~inside][:3]}"
    )


# ---- clearance through the configured ranges -----------------------------------------------------


def _joint_grid(step_deg: float) -> list[np.ndarray]:
    """Grid of each joint's configured range (config/gimbal.toml); a range of a turn or more is
    one full turn."""
    cfg = tomllib.loads((ROOT / "config" / "gimbal.toml").read_text())
    grids = []
    for joint in cfg["joint"]:
        lo, hi = joint["range_deg"]
        if hi - lo >= 360:
            grids.append(np.radians(np.arange(0.0, 360.0, step_deg)))
        else:
            n = math.ceil((hi - lo) / step_deg) + 1
            grids.append(np.radians(np.linspace(lo, hi, n)))
    return grids


#: The servo's own bearing: the horn turns in its case (it sits 1.5 mm deep in the case's pocket).
OWN = {frozenset((f"servo{k}_horn", f"servo{k}_{x}")) for k in (1, 2, 3) for x in ("case", "plugs")}


def sweep(model: mujoco.MjModel, steps=(5.0, 2.5, 5.0)):
    """Smallest distance [m] between geoms of bodies that move against each other, over the joint
    grids; each body pair is swept over the joints between them only (the others stay at 0)."""
    data = mujoco.MjData(model)
    geoms = []
    for g in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        if model.geom_group[g] == 3 or name.endswith(("_case", "_horn")) or name == "counterweight":
            geoms.append(g)
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in geoms]
    chain = ["stand", "outer_ring", "middle_ring", "inner_ring"]
    level = np.array(
        [
            chain.index(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g]))
            for g in geoms
        ]
    )
    rbound = model.geom_rbound[geoms]
    grids = [_joint_grid(s)[k] for k, s in enumerate(steps)]
    # Every joint axis passes through the centre, so each geom keeps its distance to it: a pair
    # whose distances differ by more than their bounding radii (+ HORIZON) never comes near.
    mujoco.mj_kinematics(model, data)
    radius = np.linalg.norm(data.geom_xpos[geoms] - [0.0, 0.0, P["centre_height"] / 1000], axis=1)
    fromto = np.zeros(6)
    worst: dict[tuple[str, str], tuple[float, tuple[float, ...]]] = {}
    calls = 0
    for la, lb in itertools.combinations(range(4), 2):
        ia = np.nonzero(level == la)[0]
        ib = np.nonzero(level == lb)[0]
        ii, jj = (a.ravel() for a in np.meshgrid(ia, ib, indexing="ij"))
        ok = np.array(
            [frozenset((names[i], names[j])) not in OWN for i, j in zip(ii, jj, strict=True)]
        )
        ok &= np.abs(radius[ii] - radius[jj]) - rbound[ii] - rbound[jj] < HORIZON
        ii, jj = ii[ok], jj[ok]
        if len(ii) == 0:
            continue
        # Joints between the two bodies: la+1 .. lb (joint k moves body k).
        axes = [grids[k - 1] if la < k <= lb else np.zeros(1) for k in (1, 2, 3)]
        for q in itertools.product(*axes):
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            c = data.geom_xpos[geoms]
            near = np.linalg.norm(c[ii] - c[jj], axis=1) - rbound[ii] - rbound[jj] < HORIZON
            for i, j in zip(ii[near], jj[near], strict=True):
                d = mujoco.mj_geomDistance(model, data, geoms[i], geoms[j], HORIZON, fromto)
                calls += 1
                key = (names[i], names[j])
                if d < worst.get(key, (np.inf,))[0]:
                    worst[key] = (d, tuple(float(x) for x in np.degrees(q).round(1)))
    return worst, calls


def test_parts_clear_each_other_through_the_ranges(model: mujoco.MjModel) -> None:
    """Rings, servos and the stand keep >= 2 mm apart over every joint's configured range."""
    worst, calls = sweep(model)
    ranked = sorted(worst.items(), key=lambda kv: kv[1][0])
    print(
        f"\nclearance sweep ({calls} distance calls); smallest gaps [mm] and where "
        "(q1, q2, q3 [deg]):"
    )
    for (a, b), (d, q) in ranked[:10]:
        print(f"  {d * 1000:6.2f}  {a} - {b} at {q}")
    body = {}
    for g in range(model.ngeom):
        bname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g])
        body[mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)] = bname
    per_pair: dict[tuple[str, str], tuple[float, str, str, tuple[float, ...]]] = {}
    for (a, b), (d, q) in ranked:
        key = (body[a], body[b])
        if key not in per_pair:
            per_pair[key] = (d, a, b, q)
    print("  smallest gap per pair of bodies:")
    for (ba, bb), (d, a, b, q) in sorted(per_pair.items(), key=lambda kv: kv[1][0]):
        print(f"    {ba:11s} - {bb:11s} {d * 1000:6.2f} mm  ({a} - {b} at {q})")
    (a, b), (d, q) = ranked[0]
    assert d * 1000 >= GAP_GOAL - 1e-3, f"{a} and {b} are {d * 1000:.2f} mm apart at q = {q} deg"


def test_sweep_finds_a_collision_when_there_is_one() -> None:
    """The sweep is able to fail: with the inner ring moved 5 mm along +x its drive boss runs into
    servo 3's case (2 mm clearance at the horn face before)."""
    spec = collision_spec()
    spec.body("inner_ring").pos = [0.005, 0.0, 0.0]
    worst, _ = sweep(spec.compile(), steps=(90.0, 60.0, 90.0))
    (a, b), (d, _) = min(worst.items(), key=lambda kv: kv[1][0])
    assert d < 0, f"expected an overlap, smallest distance {d * 1000:.2f} mm ({a} - {b})"


# ---- servo pockets -----------------------------------------------------------------------------


def _ray_hits(
    v: np.ndarray, f: np.ndarray, origin: np.ndarray, direction: np.ndarray
) -> np.ndarray:
    """Distances along a ray to every triangle it crosses (Moller-Trumbore, vectorised)."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    e1, e2 = b - a, c - a
    h = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - a
    u = inv * np.einsum("ij,ij->i", s, h)
    qv = np.cross(s, e1)
    w = inv * (qv @ direction)
    t = inv * np.einsum("ij,ij->i", e2, qv)
    hit = ok & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 1e-9)
    return np.sort(t[hit])


SLEEVES = {"servo1": "base", "servo2": "outer_ring", "servo3": "middle_ring"}


@pytest.mark.parametrize("servo", sorted(SLEEVES))
def test_servo_pocket_fits_the_case(servo: str) -> None:
    """Each sleeve's pocket, measured on the printed mesh, is the case (ROBOTIS STEP: 28.5 x 46.5)
    plus the stated fit (0.15 mm a side): within 0.2 mm, and never smaller than the case. The side
    screws' holes are open where the case's M2.5 taps are."""
    v, f = read_stl(PARTS / "mesh" / f"{SLEEVES[servo]}.stl")
    o, u, vv, s = (np.array(x, dtype=float) for x in MANIFEST["servo_frames_mm"][servo])
    vc = P["axis_from_horn_end"] - P["case_h"] / 2
    centre = o + vc * vv - 16.0 * s  # between the screw rows (s = -11, -23)
    width = _ray_hits(v, f, centre, u)[0] + _ray_hits(v, f, centre, -u)[0]
    mid_v = o - 16.0 * vv - 16.0 * s
    length = (
        _ray_hits(v, f, mid_v + (vc + 16.0) * vv, vv)[0]
        + _ray_hits(v, f, mid_v + (vc + 16.0) * vv, -vv)[0]
    )
    fit = 2 * P["fit"]
    errors = {"W": width - (P["case_w"] + fit), "H": length - (P["case_h"] + fit)}
    print(
        f"\n{servo} pocket: W {width:.3f} mm (case {P['case_w']}), "
        f"H {length:.3f} mm (case {P['case_h']}); "
        f"error vs case + fit: {errors['W']:+.3f}, {errors['H']:+.3f} mm"
    )
    for key, err in errors.items():
        assert abs(err) <= 0.2, f"{servo} pocket {key}: {err:+.3f} mm off the case + fit"
    assert width >= P["case_w"] and length >= P["case_h"], f"{servo} pocket smaller than the case"
    # Along the shaft: the case's back rests on the ribs (servos 1, 2) or its front face on the
    # seat plate (servo 3), at the case's depth from the screw rows' middle.
    half_d = P["case_d"] / 2
    mid = o - 28.0 * vv - half_d * s  # the case centre's depth, beside the far screw row
    if servo == "servo3":
        stop = _ray_hits(v, f, mid, s)[0]
    else:
        stop = _ray_hits(v, f, mid + 13.5 * u, -s)[0]  # over a rib (|u| 12.6..14.4)
    print(f"  {servo} stop along the shaft {stop:.3f} mm from the case centre (expected {half_d})")
    assert stop == pytest.approx(half_d, abs=0.2), f"{servo}: the case stop is {stop:.3f} mm off"
    # A ray along +u through a side tap passes the wall without a hit in it.
    for tv in P["side_tap_v"]:
        for ts in P["side_tap_s"]:
            start = o + tv * vv + ts * s
            hits = _ray_hits(v, f, start, u)
            wall_in = P["case_w"] / 2 + P["fit"]
            wall_out = wall_in + P["wall"]
            assert not ((hits > wall_in + 0.01) & (hits < wall_out - 0.01)).any(), (
                f"{servo}: no screw hole at v={tv}, s={ts}"
            )


# ---- mass and balance --------------------------------------------------------------------------


def test_centres_of_mass_lie_on_the_joint_axes(model: mujoco.MjModel) -> None:
    """What each joint carries has its centre of mass on that joint's axis: within 1.5 mm for the
    horizontal axes (joints 2 and 3, where an offset is a gravity load the servo holds); joint 1 is
    vertical (no gravity load) and is reported only."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    centre = np.array([0.0, 0.0, P["centre_height"] / 1000])
    rows = []
    for body, axis in (("outer_ring", 2), ("middle_ring", 1), ("inner_ring", 0)):
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        com = data.subtree_com[b] - centre
        mass = model.body_subtreemass[b]
        off = np.delete(com, axis)
        dist = float(np.linalg.norm(off)) * 1000
        torque = (
            mass * 9.81 * float(np.linalg.norm(np.delete(com, [axis, 2]))) if axis != 2 else 0.0
        )
        rows.append((body, mass, dist, torque))
    print("\nsubtree mass [g], COM off its joint axis [mm], worst gravity torque [mN m]:")
    for body, mass, dist, torque in rows:
        print(f"  {body:12s} {mass * 1000:7.1f} g  {dist:6.2f} mm  {torque * 1000:6.2f} mN m")
    for body, _, dist, _ in rows[1:]:
        assert dist <= 1.5, f"{body}: centre of mass {dist:.2f} mm off its joint axis"


def test_masses_are_the_printed_volumes(model: mujoco.MjModel) -> None:
    """Each body's mass is its parts' CAD volumes x PLA density x infill factor plus the servo
    cases (57.2 g, e-Manual) it carries, the counterweight (as servo 3) and the IMU board (3 g)."""
    per_cm3 = P["pla_density"] * P["infill_factor"]
    vol = {k: v["volume_cm3"] for k, v in MANIFEST["figures"]["parts"].items()}
    tiles = sum(v for k, v in vol.items() if k.startswith("tile_"))
    servo = P["servo_mass"]
    expected = {
        "stand": vol["base"] * per_cm3 + servo,
        "outer_ring": vol["outer_ring"] * per_cm3 + servo,
        "middle_ring": vol["middle_ring"] * per_cm3 + 2 * servo,
        "inner_ring": (vol["inner_ring"] + vol["payload"] + tiles) * per_cm3 + 3.0,
    }
    for body, grams in expected.items():
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        assert model.body_mass[b] * 1000 == pytest.approx(grams, rel=2e-3), body


# ---- the simulator's model is the parts --------------------------------------------------------

#: What each moving body carries: its parts' meshes (drawn and weighed) and its servo-case boxes.
CARRIES = {
    "outer_ring": (("outer_ring",), ("servo2",)),
    "middle_ring": (("middle_ring",), ("servo3", "counterweight")),
    "inner_ring": (
        ("inner_ring", "payload", *(f"tile_{a}{s}" for a in "xyz" for s in ("pos", "neg"))),
        (),
    ),
}


def _mesh_inertia(path: Path, mass: float) -> tuple[np.ndarray, np.ndarray]:
    """(centre of mass [m], inertia about it [kg m^2], (3, 3)) of a closed STL [mm] of ``mass``
    [kg] spread uniformly, by signed tetrahedra from the origin (independent of MuJoCo)."""
    v, f = read_stl(path)
    a, b, c = (v[f[:, k]] / 1000 for k in range(3))
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6
    com = ((a + b + c) / 4 * vol[:, None]).sum(0) / vol.sum()
    # Second moments of each tetrahedron (0, a, b, c): V/20 (sum of the vertex products + its
    # diagonal), so C = sum over vertices of x x^T + (sum x)(sum x)^T, scaled by V/20.
    s = a + b + c
    second = (
        np.einsum("i,ij,ik->jk", vol, a, a)
        + np.einsum("i,ij,ik->jk", vol, b, b)
        + np.einsum("i,ij,ik->jk", vol, c, c)
        + np.einsum("i,ij,ik->jk", vol, s, s)
    ) / 20
    density = mass / vol.sum()
    cov = density * second - mass * np.outer(com, com)  # about the centre of mass
    return com, np.trace(cov) * np.eye(3) - cov


def _box_inertia(servo: str) -> tuple[np.ndarray, np.ndarray]:
    """(centre [m], inertia about it [kg m^2]) of a servo-case box of 57.2 g where its sleeve
    holds it (the manifest's servo frame)."""
    o, u, vv, s = (np.array(x, dtype=float) for x in MANIFEST["servo_frames_mm"][servo])
    vc = P["axis_from_horn_end"] - P["case_h"] / 2
    centre = (o + vc * vv - P["case_d"] / 2 * s) / 1000
    w, h, d = (P[k] / 1000 for k in ("case_w", "case_h", "case_d"))
    m = P["servo_mass"] / 1000
    local = m / 12 * np.diag([h * h + d * d, w * w + d * d, w * w + h * h])
    rot = np.column_stack([u, vv, s])
    return centre, rot @ local @ rot.T


def _about_centre(mass: float, com: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """Inertia about the gimbal centre (parallel axes), from one about the centre of mass."""
    return inertia + mass * (com @ com * np.eye(3) - np.outer(com, com))


@pytest.mark.parametrize("body", sorted(CARRIES))
def test_inertias_are_the_printed_parts_and_the_servos(body: str) -> None:
    """Each moving body's inertia about the gimbal centre, as the simulator compiles it
    (sim.model.load_gimbal, XL430-W250s), is the sum of its parts' meshes at their printed masses
    (CAD volume x PLA density x infill factor, uniform) and its 57.2 g case boxes where the sleeves
    hold them (+ the 3 g IMU board on the payload), computed here from the STLs: within 0.5 %."""
    from sim.model import load_gimbal

    per_cm3 = P["pla_density"] * P["infill_factor"]
    parts, servos = CARRIES[body]
    total = np.zeros((3, 3))
    mass = 0.0
    for part in parts:
        m = MANIFEST["figures"]["parts"][part]["volume_cm3"] * per_cm3 / 1000
        com, inertia = _mesh_inertia(PARTS / "mesh" / f"{part}.stl", m)
        total += _about_centre(m, com, inertia)
        mass += m
    for servo in servos:
        com, inertia = _box_inertia(servo)
        total += _about_centre(P["servo_mass"] / 1000, com, inertia)
        mass += P["servo_mass"] / 1000
    if body == "inner_ring":  # the IMU board, a 3 g box in its pocket
        bw, bh, bt = (x / 1000 for x in P["imu_board"])
        y = (-P["cube"] / 2 + P["imu_pocket_depth"] - P["imu_standoff"]) / 1000 - bt / 2
        board = 0.003 / 12 * np.diag([bt * bt + bh * bh, bw * bw + bh * bh, bw * bw + bt * bt])
        total += _about_centre(0.003, np.array([0.0, y, 0.0]), board)
        mass += 0.003
    g = load_gimbal()
    m = g.model
    b = m.body(body).id
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, m.body_iquat[b])
    rot = rot.reshape(3, 3)
    compiled = _about_centre(
        m.body_mass[b], m.body_ipos[b], rot @ np.diag(m.body_inertia[b]) @ rot.T
    )
    print(
        f"\n{body}: {mass * 1000:.1f} g, inertia about the centre [1e-3 kg m^2]: diagonal "
        f"{np.round(np.diag(compiled) * 1e3, 3)}"
    )
    assert m.body_mass[b] == pytest.approx(mass, rel=2e-3)
    np.testing.assert_allclose(compiled, total, rtol=0, atol=5e-3 * np.abs(total).max())


def test_simulated_masses_follow_the_servo_models() -> None:
    """load_gimbal puts each configured servo's mass (models/servos.toml) on the body that carries
    its case, and servo 3's on the counterweight too; the printed parts' masses stay."""
    from sim.model import load_gimbal, servo_model

    xl, xm = servo_model("XL430-W250").mass_kg, servo_model("XM430-W350").mass_kg
    raw = mujoco.MjModel.from_xml_path(str(XML))
    g = load_gimbal(("XL430-W250", "XM430-W350", "XM430-W350")).model
    servo = P["servo_mass"] / 1000

    def mass(m: mujoco.MjModel, body: str) -> float:
        return float(m.body_mass[m.body(body).id])

    assert mass(g, "stand") == pytest.approx(mass(raw, "stand") - servo + xl, abs=1e-9)
    assert mass(g, "outer_ring") == pytest.approx(mass(raw, "outer_ring") - servo + xm, abs=1e-9)
    assert mass(g, "middle_ring") == pytest.approx(
        mass(raw, "middle_ring") - 2 * servo + 2 * xm, abs=1e-9
    )
    assert mass(g, "inner_ring") == pytest.approx(mass(raw, "inner_ring"), abs=1e-12)


@pytest.mark.parametrize("part", sorted(MANIFEST["figures"]["parts"]))
def test_model_meshes_are_the_committed_parts(part: str) -> None:
    """Every part's geom in models/gimbal.xml draws models/parts/mesh/<part>.stl: the compiled
    mesh, put back in its body's frame, has the STL's vertices (to float precision), and the file
    it names is that STL."""
    spec = mujoco.MjSpec.from_file(str(XML))
    assert (XML.parent / spec.meshdir / spec.mesh(part).file).resolve() == (
        PARTS / "mesh" / f"{part}.stl"
    )
    m = spec.compile()
    g = m.geom(part)
    assert (
        m.geom_type[g.id] == mujoco.mjtGeom.mjGEOM_MESH and m.mesh(part).id == m.geom_dataid[g.id]
    )
    mesh = m.geom_dataid[g.id]
    a, n = m.mesh_vertadr[mesh], m.mesh_vertnum[mesh]
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, m.geom_quat[g.id])
    verts = m.mesh_vert[a : a + n].astype(float) @ rot.reshape(3, 3).T + m.geom_pos[g.id]
    stl, _ = read_stl(PARTS / "mesh" / f"{part}.stl")
    assert len(verts) == len(stl)
    np.testing.assert_allclose(
        np.sort(verts * 1000, axis=0), np.sort(stl, axis=0), rtol=0, atol=1e-3
    )


def test_model_carries_no_collision_pieces() -> None:
    """The collision pieces stay out of the simulator's model (collision.json, added by the
    sweep only): every geom of models/gimbal.xml is a part, a servo item, the IMU board or decor."""
    m = mujoco.MjModel.from_xml_path(str(XML))
    names = {m.geom(g).name for g in range(m.ngeom)}
    pieces = {n for body in COLLISION["bodies"].values() for n in body}
    assert pieces and not names & pieces
    assert m.ngeom <= 30, sorted(names)


def test_model_loads_from_any_working_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The meshes are found relative to models/gimbal.xml, not to the working directory: the model
    loads by an absolute and by a relative path from elsewhere, and load_gimbal works there."""
    from sim.model import load_gimbal

    monkeypatch.chdir(tmp_path)
    assert not (tmp_path / "parts").exists()
    for path in (XML, Path(os.path.relpath(XML, tmp_path))):
        assert mujoco.MjModel.from_xml_path(str(path)).nmesh == len(MANIFEST["figures"]["parts"])
    assert load_gimbal().model.nmesh == len(MANIFEST["figures"]["parts"])


def test_load_gimbal_takes_the_parts_model() -> None:
    """sim.model.load_gimbal compiles models/gimbal.xml (the parts' model) by default, with the
    joints' axes the config's through the gimbal centre."""
    from sim.model import GIMBAL_XML, MODEL_AXES, load_gimbal

    assert GIMBAL_XML.resolve() == XML.resolve()
    g = load_gimbal()
    for k, name in enumerate(("joint1", "joint2", "joint3")):
        j = mujoco.mj_name2id(g.model, mujoco.mjtObj.mjOBJ_JOINT, name)
        np.testing.assert_allclose(g.model.jnt_axis[j], MODEL_AXES[k])
        np.testing.assert_allclose(g.model.jnt_pos[j], 0.0, atol=1e-12)
    np.testing.assert_allclose(g.data.xpos[g.model.body("outer_ring").id], [0, 0, 0.3])


def test_imu_site_is_the_stated_mount(model: mujoco.MjModel) -> None:
    """The IMU pocket's board frame (site "imu"): payload <- sensor is a +90 deg turn about x
    (board x = payload x, board y = payload z, board z = payload -y), chip 21.6 mm out on -y."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    s = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "imu")
    p = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "payload")
    payload_R = data.site_xmat[p].reshape(3, 3)
    rel = payload_R.T @ data.site_xmat[s].reshape(3, 3)
    np.testing.assert_allclose(rel, [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-6)
    offset = payload_R.T @ (data.site_xpos[s] - data.site_xpos[p]) * 1000
    assert -P["cube"] / 2 < offset[1] < -P["cube"] / 2 + P["imu_pocket_depth"], offset


def test_imu_pocket_fits_the_board() -> None:
    """The IMU pocket, measured on the payload's mesh, is the Adafruit 4754 board (25.4 x 22.86 mm)
    plus 0.3 mm a side, with the board's four posts under its holes."""
    v, f = read_stl(PARTS / "mesh" / "payload.stl")
    bw, bh, _ = P["imu_board"]
    face = -P["cube"] / 2 + P["tile"]  # the core's -y face (the tile adds 0.8 mm)
    centre = np.array([0.0, face + 1.0, 0.0])  # inside the pocket, above the board
    beside = centre + np.array([8.0, 0.0, 0.0])  # clear of the cable slot (|x| < 4) towards -z
    x = (
        _ray_hits(v, f, centre, np.array([1.0, 0, 0]))[0]
        + _ray_hits(v, f, centre, np.array([-1.0, 0, 0]))[0]
    )
    z = (
        _ray_hits(v, f, beside, np.array([0, 0, 1.0]))[0]
        + _ray_hits(v, f, beside, np.array([0, 0, -1.0]))[0]
    )
    print(f"\nIMU pocket {x:.3f} x {z:.3f} mm for a {bw} x {bh} mm board")
    assert x - bw == pytest.approx(0.6, abs=0.05) and z - bh == pytest.approx(0.6, abs=0.05)
    floor = -P["cube"] / 2 + P["imu_pocket_depth"]
    for hx, hy in P["imu_holes"]:
        # Down onto each post: its top (the board's seat) is imu_standoff above the floor.
        start = np.array([hx - bw / 2 + 2.0, face - 5.0, hy - bh / 2])  # beside the pilot hole
        top = face - 5.0 + _ray_hits(v, f, start, np.array([0, 1.0, 0]))[0]
        assert top == pytest.approx(floor - P["imu_standoff"], abs=0.05), (hx, hy, top)


@pytest.mark.parametrize("path", sorted((PARTS / "print").glob("*.3mf")), ids=lambda q: q.name)
def test_3mf_is_a_coloured_mesh_in_mm(path: Path) -> None:
    """Each 3MF holds one model in millimetres whose objects are meshes with valid triangle
    indices and a colour; its first object matches the piece's STL triangle for triangle."""
    import xml.etree.ElementTree as ET
    import zipfile

    ns = {"m": "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"}
    with zipfile.ZipFile(path) as z:
        assert {"[Content_Types].xml", "_rels/.rels", "3D/3dmodel.model"} <= set(z.namelist())
        root = ET.fromstring(z.read("3D/3dmodel.model"))
    assert root.get("unit") == "millimeter"
    colours = root.findall("m:resources/m:basematerials/m:base", ns)
    objects = root.findall("m:resources/m:object", ns)
    assert objects and len(colours) == len(objects)
    for c in colours:
        assert c.get("displaycolor", "").startswith("#")
    for obj in objects:
        nv = len(obj.findall("m:mesh/m:vertices/m:vertex", ns))
        tris = obj.findall("m:mesh/m:triangles/m:triangle", ns)
        idx = np.array([[int(t.get(k)) for k in ("v1", "v2", "v3")] for t in tris])
        assert len(tris) > 0 and idx.min() >= 0 and idx.max() < nv, obj.get("name")
    _, f = read_stl(path.with_suffix(".stl"))
    first = objects[0].findall("m:mesh/m:triangles/m:triangle", ns)
    assert len(first) == len(f)


@pytest.mark.parametrize("servo", ["servo1", "servo2", "servo3", "counterweight"])
def test_servo_masses_sit_in_their_pockets(model: mujoco.MjModel, servo: str) -> None:
    """Each servo's 57.2 g case box in the MJCF is where its sleeve holds it: centred on the
    pocket of the servo frame that the meshes were cut from, W along u, H along v, D along s."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    o, u, vv, s = (np.array(x, dtype=float) for x in MANIFEST["servo_frames_mm"][servo])
    vc = P["axis_from_horn_end"] - P["case_h"] / 2
    expected = o + vc * vv - P["case_d"] / 2 * s + [0.0, 0.0, P["centre_height"]]
    g = mujoco.mj_name2id(
        model,
        mujoco.mjtObj.mjOBJ_GEOM,
        "counterweight" if servo == "counterweight" else f"{servo}_case",
    )
    np.testing.assert_allclose(data.geom_xpos[g] * 1000, expected, atol=1e-3)
    rot = data.geom_xmat[g].reshape(3, 3)
    np.testing.assert_allclose(rot, np.column_stack([u, vv, s]), atol=1e-9)
    np.testing.assert_allclose(model.geom_size[g] * 2000, [P["case_w"], P["case_h"], P["case_d"]])
