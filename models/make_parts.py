"""Generate the printable reference gimbal: ``python models/make_parts.py`` (needs the ``cad`` extra:
``pip install -e '.[cad]'``; deterministic; commit what it writes).

One parametric geometry (build123d, OpenCascade) gives

- ``models/parts/step/<part>.step``   each part in the assembly frame, for editing;
- ``models/parts/print/<piece>.stl`` and ``.3mf``   each print piece on its bed face, for printing;
- ``models/parts/mesh/<part>.stl``   the parts as MuJoCo visual meshes (assembly frame, mm);
- ``models/gimbal.xml``   the simulator's model (``sim.model.GIMBAL_XML``), made of those meshes:
  masses from the printed volumes, the servo cases where the sleeves hold them;
- ``models/parts/collision.json``   convex collision pieces covering the parts, which only the
  clearance sweep of ``tests/test_parts.py`` adds to the model (hundreds of geoms would slow
  every physics step of every run);
- ``models/parts/manifest.json``   the parameters, their hash, every output's sha256, the figures;
- ``models/pictures/parts-exploded.png``, ``parts-assembled.png``, ``gimbal.png``   an exploded
  and an assembled view of the parts and the README's picture of the model, rendered from the MJCF
  (``--no-render`` skips them).

Design: servo 1 stands in the stand's column, shaft up, and turns the outer ring (a vertical band)
from below; servo 2 hangs inside the outer ring at +y and turns the middle ring (a horizontal band)
about y, which pivots on an M4 axle in the outer ring's bearing block at -y; servo 3 sits outside
the middle ring at +x, its horn through a bored seat, and turns the inner ring about x, which pivots
on an M4 axle at -x, where a 57.2 g dummy in a twin sleeve balances servo 3. Each servo sits in a
sleeve (its case + 0.15 mm a side) fixed by the case's side taps, its plugs in 12 mm behind it.
The bands are as wide as the sleeves, so every ring prints flat; rings too big for a 220 mm bed are
cut at radial planes and joined with dowels.

Frames: the assembly frame is the one of ``models/gimbal.xml`` with its origin at the gimbal
centre (0.30 m above the floor): joint 1 about z, joint 2 about y, joint 3 about x in the zero pose.
Lengths are in mm here; the MJCF scales the meshes to metres, and ``collision.json`` is in metres.

Sources of the bought parts' dimensions (each value below names its source):

- [STEP] ROBOTIS XL430-W250-T STEP model, as mirrored in the open Koch v1.1 arm
  (github jess-moss/koch-v1-1, hardware/follower/STEP/Robotis_DYNAMIXEL_XL430_W250_T.STEP and
  Robotis_HN11_I101.STEP, commit 1a553e1), measured with build123d: faces, cylinder radii and
  positions relative to the output axis.
- [EM] ROBOTIS e-Manual XL430-W250 (docs/en/dxl/x/xl430-w250): case 28.5 x 46.5 x 34 mm,
  weight 57.2 g; the horn/frame assembly pages (hinge frames need the HN11-I101 idler).
- [KIT] the XL430-W250-T kit's item list (ROBOTIS shop item 902-0135-000, as quoted by open builds
  using it): the HN11-N101 horn comes fitted; the HN11-I101 idler is a separate set.
- [BNO] Adafruit BNO085 breakout (product 4754) board file Adafruit_BNO08x.brd (github
  adafruit/Adafruit-BNO08x-PCB, commit be9dc99): outline, mounting holes, silkscreen axes.
"""

# ruff: noqa: E501 - the long lines are single MJCF elements, kept whole so they read like the XML

from __future__ import annotations

import hashlib
import json
import math
import struct
import sys
import zipfile
from pathlib import Path

MODELS_DIR = Path(__file__).resolve().parent
PARTS_DIR = MODELS_DIR / "parts"
PICTURE = MODELS_DIR / "pictures" / "parts-exploded.png"
PICTURE_ASSEMBLED = MODELS_DIR / "pictures" / "parts-assembled.png"
#: The README's picture of the simulated gimbal (640 x 480, the ``oblique`` camera).
PICTURE_MODEL = MODELS_DIR / "pictures" / "gimbal.png"
#: The joint angles [deg] of the model's picture: every ring turned, the payload's +x, +y and +z
#: faces (red, green, blue) towards the camera.
MODEL_POSE = (-40.0, 35.0, 45.0)
#: The simulator's model, and the collision pieces that only the clearance sweep adds to it.
GIMBAL_XML = MODELS_DIR / "gimbal.xml"
COLLISION = PARTS_DIR / "collision.json"
#: Where the model finds the meshes, relative to itself (MuJoCo resolves ``meshdir`` against the
#: MJCF's own folder, so the model loads from any working directory).
MESHDIR = "parts/mesh"
#: The joint angles [deg] of the assembled picture: every ring turned, so each shows.
ASSEMBLED_POSE = (25.0, 35.0, 50.0)
MANIFEST = PARTS_DIR / "manifest.json"

# ------------------------------------------------------------------------------------------------
# Parameters [mm, g/cm^3, g]. Everything the geometry depends on is in PARAMS, so its hash says
# whether the committed outputs are up to date (tests/test_parts.py recomputes it).
# ------------------------------------------------------------------------------------------------
PARAMS: dict[str, object] = {
    # --- XL430-W250 case, servo frame: u across W, v along H (from the far end to the horn end),
    # s along the shaft towards the horn; origin on the output axis in the case's front face. ---
    "case_w": 28.5,  # [EM] [STEP] 28.5 across
    "case_h": 46.5,  # [EM] [STEP] 46.5 long
    "case_d": 34.0,  # [EM] [STEP] front face to back face
    "axis_from_horn_end": 11.25,  # [STEP] output axis 11.25 from the near end (35.25 from the far end)
    "horn_d": 20.5,  # [STEP] the output horn fitted at the factory (HN11-N101 [KIT]): disc 20.5 across
    "horn_proud": 2.0,  # [STEP] horn face 2.0 above the front face (the disc sits 1.5 deep in a 20.8 pocket)
    "horn_boss_d": 8.0,  # [STEP] raised centre of the horn, 8.0 across ...
    "horn_boss_proud": 3.9,  # [STEP] ... 3.9 above the front face (1.9 above the horn face)
    "horn_pcd": 16.0,  # [STEP] 8 holes on PCD 16: 4 x 2.0 at 0/90 deg and 4 x 1.7 (3.5 deep) at 45 deg; the STEP does not say which set is the M2 tapped one, so the bosses have screw tunnels at all 8
    "horn_screw_clear_d": 2.4,  # M2 clearance
    # [STEP] 4 x M2.5 taps per W face (2.1 drill, 3.8 deep) at v = -4, -28 and s = -11, -23
    "side_tap_v": (-4.0, -28.0),
    "side_tap_s": (-11.0, -23.0),
    "side_screw_clear_d": 2.8,  # M2.5 clearance
    # [STEP] the two JST EH sockets: |u| 8.55..12.35, v -19.1..-9.1, open to the back face
    "plug_u": (8.55, 12.35),
    "plug_v": (-19.1, -9.1),
    "plug_space": 12.0,  # room behind the back face for the plugs and the cables' bend
    # --- fits and clearances ---
    "fit": 0.15,  # per side: each pocket is 0.3 mm larger than the case in W and H
    "axle_fit": 0.3,  # diametral: an M4 axle in a 4.3 bore
    "wall": 3.0,  # sleeve walls
    # --- rings: band centre radius, radial thickness, axial width ---
    "r_outer": 159.0,
    "r_middle": 89.0,
    "r_inner": 60.0,
    "band_radial": 6.0,
    "band_axial_outer": 34.8,  # = case W + 2 fit + 2 walls: the sleeves are as wide as the band
    "band_axial_middle": 34.8,
    "band_axial_inner": 22.0,  # = the bosses' diameter, so the ring prints flat
    "boss_d": 22.0,  # drive and pivot bosses
    "bore_d": 26.5,  # clearance bore for a drive boss passing through a ring (2.25 radial)
    "groove_w": 4.0,  # cable groove on the outer face of the outer and middle rings
    "groove_depth": 2.5,
    "dowel_d": 3.3,  # split joints: 2 x 3 mm steel dowels, glued
    "dowel_depth": 8.0,
    # --- layout (from the centre outwards; derived below and stated in the manifest) ---
    "centre_height": 300.0,  # gimbal centre above the floor, as models/gimbal.xml
    "joint_gap": 3.0,  # axial gap between a pivot boss and the bearing block / ring facing it
    "base_plate": (180.0, 180.0, 6.0),
    # --- payload: 50 mm cube, coloured face tiles, IMU pocket on -y ---
    "cube": 50.0,
    "tile": 0.8,  # coloured tiles, part of the 50 mm
    "strut": 6.0,  # struts along +-z to the inner ring: plates 6 thick (x), the cube's depth (y) wide, so the payload prints on its +y face with the struts on the bed
    "imu_board": (25.4, 22.86, 1.6),  # [BNO] outline 1.0 x 0.9 in, 1.6 mm FR4
    # [BNO] four 2.5 mm plated holes, board coordinates
    "imu_holes": ((2.54, 2.54), (22.86, 2.54), (2.54, 20.32), (22.86, 20.32)),
    "imu_chip": (12.7, 12.2555),  # [BNO] U1 (BNO08x) centre, board coordinates
    "imu_standoff": 2.0,
    "imu_pocket_depth": 7.0,
    # --- materials ---
    "pla_density": 1.25,  # g/cm^3, solid PLA (filament datasheets)
    "infill_factor": 0.6,  # printed mass / solid mass: 3 perimeters + 4 top/bottom + 30 % gyroid on these thin parts (ESTIMATE)
    "servo_mass": 57.2,  # [EM] XL430-W250
    "steel_density": 7.85,  # g/cm^3, the counterweight's filling
    # --- tessellation ---
    "print_tolerance": 0.02,
    "mesh_tolerance": 0.1,
    "angular_tolerance": 0.2,
    "ring_pieces": 96,  # convex collision pieces per ring band
}

#: The ROBOTIS HN11-I101 idler (sold separately), [STEP] Robotis_HN11_I101.STEP measured where the
#: Koch assembly places it on the case's back: not used here (each ring's far side turns on an M4
#: axle instead), but it fits in a sleeve's 12 mm plug space if someone wants it.
HN11_I101 = {"disc_d": 20.5, "disc_proud": 2.0, "hub_d": 10.4, "hub_proud": 3.0}

#: Colours (RGBA) shared by the 3MF files, the MJCF and the picture.
COLOURS = {
    "base": (0.25, 0.27, 0.30, 1.0),
    "outer_ring": (0.93, 0.55, 0.20, 1.0),
    "middle_ring": (0.85, 0.86, 0.88, 1.0),
    "inner_ring": (0.97, 0.97, 0.95, 1.0),
    "payload": (0.35, 0.35, 0.37, 1.0),
    "dummy": (0.55, 0.5, 0.3, 1.0),
    "tile_xpos": (1.0, 0.1, 0.1, 1.0),
    "tile_xneg": (0.45, 0.08, 0.08, 1.0),
    "tile_ypos": (0.1, 0.85, 0.15, 1.0),
    "tile_yneg": (0.06, 0.35, 0.10, 1.0),
    "tile_zpos": (0.15, 0.3, 1.0, 1.0),
    "tile_zneg": (0.08, 0.12, 0.45, 1.0),
    "servo": (0.12, 0.12, 0.13, 1.0),
    "horn": (0.7, 0.7, 0.72, 1.0),
    "steel": (0.55, 0.5, 0.3, 1.0),
}


def params_hash(params: dict[str, object] | None = None) -> str:
    """sha256 of the parameters (canonical JSON) and of this script's geometry code version."""
    p = PARAMS if params is None else params
    text = json.dumps(p, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256((GEOMETRY_VERSION + text).encode()).hexdigest()


#: Bump when the geometry code changes in a way the parameters do not show.
GEOMETRY_VERSION = "parts-v1"


def script_hash() -> str:
    """sha256 of this script's text: the outputs record which generator made them."""
    return hashlib.sha256(Path(__file__).read_bytes()).hexdigest()


def layout(p: dict[str, object] = PARAMS) -> dict[str, float]:
    """Derived positions along each joint's axis [mm from the centre], outer to inner.

    Each servo's front face (s = 0) sits ``horn_proud`` beyond the face of the boss it drives.
    """
    br = p["band_radial"] / 2
    L = {}
    L["outer_in"], L["outer_out"] = p["r_outer"] - br, p["r_outer"] + br
    L["middle_in"], L["middle_out"] = p["r_middle"] - br, p["r_middle"] + br
    L["inner_in"], L["inner_out"] = p["r_inner"] - br, p["r_inner"] + br
    # Joint 1: servo 1 below the outer ring, shaft up; a 10 mm boss from the ring to its horn.
    L["horn1"] = L["outer_out"] + 10.0
    L["front1"] = L["horn1"] + p["horn_proud"]
    # Joint 2: servo 2 inside the outer ring at +y, back towards the ring, plugs between.
    L["front2"] = L["outer_in"] - 4.0 - p["plug_space"] - p["case_d"]
    L["horn2"] = L["front2"] - p["horn_proud"]
    # Joint 3: servo 3 outside the middle ring at +x, its front face on a 2 mm seat plate.
    L["front3"] = L["middle_out"] + p["horn_proud"]
    L["horn3"] = L["middle_out"]
    L["block2"] = L["horn2"] + p["joint_gap"]  # the -y bearing block's face (outer ring)
    L["pivot3"] = L["middle_in"] - 4.0  # the inner ring's -x pivot boss tip
    return L


# ------------------------------------------------------------------------------------------------
# Geometry (build123d imported inside, so that tests can import this module without it).
# ------------------------------------------------------------------------------------------------


#: How far below a seated case's front face the seat's bore cuts the sleeve walls [mm]: the horn's
#: rim is 1.0 mm inside the case's horn end (axis 11.25 from it, horn radius 10.25), so a wall
#: flush with that end must stop 2.5 mm short of the horn to clear it by 2 mm.
SEAT_CUT = 2.5


class Geometry:
    """The parts as build123d solids (mm, assembly frame) and their convex collision pieces."""

    def __init__(self, p: dict[str, object] = PARAMS) -> None:
        import build123d as bd

        self.bd, self.p, self.L = bd, p, layout(p)
        self.parts: dict[str, object] = {}  # name -> build123d solid
        self.tiles: dict[str, object] = {}  # the payload's coloured face tiles
        # name -> convex collision pieces ("hull", vertices [mm]) that together cover the part
        self.pieces: dict[str, list[tuple[str, list[tuple[float, float, float]]]]] = {}
        # servo item -> its frame (origin, u, v, s), see PARAMS
        self.servos: dict[str, tuple[tuple[float, float, float], ...]] = {}
        self._build()

    # --- helpers -------------------------------------------------------------------------------
    def box(self, lo, hi):
        """Axis-aligned box from corner ``lo`` to corner ``hi`` [mm]."""
        bd = self.bd
        size = [h - lo_ for lo_, h in zip(lo, hi, strict=True)]
        c = [(h + lo_) / 2 for lo_, h in zip(lo, hi, strict=True)]
        return bd.Box(*size).moved(bd.Location(tuple(c)))

    def cyl(self, d, a, b, axis):
        """Cylinder of diameter d along world ``axis`` (0, 1, 2) from coordinate a to b, on it."""
        bd = self.bd
        lo, hi = min(a, b), max(a, b)
        c = bd.Cylinder(d / 2, hi - lo)
        rot = {0: (0, 90, 0), 1: (-90, 0, 0), 2: (0, 0, 0)}[axis]
        pos = [0.0, 0.0, 0.0]
        pos[axis] = (lo + hi) / 2
        return c.moved(bd.Location(tuple(pos), rot))

    def frame_box(self, frame, lo, hi):
        """A box given in a servo frame (u, v, s) ranges -> world solid."""
        bd = self.bd
        size = [h - lo_ for lo_, h in zip(lo, hi, strict=True)]
        c = [(h + lo_) / 2 for lo_, h in zip(lo, hi, strict=True)]
        return bd.Box(*size).moved(self._frame_loc(frame) * bd.Location(tuple(c)))

    def frame_cyl(self, frame, d, u0, v0, s0, s1, along="s"):
        """Cylinder of diameter d in a servo frame: ``along="s"`` at (u0, v0) from s0 to s1;
        ``along="u"`` at (v = u0, s = v0) from u = s0 to s1."""
        bd = self.bd
        lo, hi = min(s0, s1), max(s0, s1)
        c = bd.Cylinder(d / 2, hi - lo)
        if along == "s":
            loc = bd.Location((u0, v0, (lo + hi) / 2))
        elif along == "u":  # axis along u at (v0, s0..)
            c = bd.Cylinder(d / 2, hi - lo)
            loc = bd.Location(((lo + hi) / 2, u0, v0), (0, 90, 0))
        else:
            raise ValueError(f"along: expected 's' or 'u', got {along!r}")
        return c.moved(self._frame_loc(frame) * loc)

    def _frame_loc(self, frame):
        bd = self.bd
        o, u, v, s = frame
        plane = bd.Plane(origin=o, x_dir=u, z_dir=s)
        # Plane's y = z x x = s x u must equal v (a right-handed u, v, s frame).
        yv = plane.y_dir
        if max(abs(a - b) for a, b in zip((yv.X, yv.Y, yv.Z), v, strict=True)) > 1e-9:
            raise ValueError(f"servo frame: expected v = s x u, got u={u}, v={v}, s={s}")
        return bd.Location(plane)

    def band(self, radius, axis, width):
        """Ring band about world ``axis`` (its normal), rectangular section."""
        br = self.p["band_radial"] / 2
        outer = self.cyl(2 * (radius + br), -width / 2, width / 2, axis)
        inner = self.cyl(2 * (radius - br), -width / 2 - 1, width / 2 + 1, axis)
        return outer - inner

    def band_pieces(self, radius, axis, width, skip=()):
        """Convex prisms covering the band (hulls of sectors); ``skip(angle)`` -> True leaves a
        sector out (it is covered by pieces the caller adds instead)."""
        n = self.p["ring_pieces"]
        br = self.p["band_radial"] / 2
        r_in, r_out = radius - br, radius + br
        out = []
        a_idx, b_idx = [(1, 2), (2, 0), (0, 1)][axis]
        half = math.pi / n
        # Outer corners pushed out so the flat chord covers the arc: r_out / cos(half).
        r_o = r_out / math.cos(half)
        for i in range(n):
            phi = 2 * math.pi * i / n
            if any(f(phi) for f in skip):
                continue
            pts = []
            for ang, rr in (
                (phi - half, r_in),
                (phi + half, r_in),
                (phi + half, r_o),
                (phi - half, r_o),
            ):
                pts.append((rr * math.cos(ang), rr * math.sin(ang)))
            out.append(self._prism(pts, axis, a_idx, b_idx, width))
        return out

    def _prism(self, pts2d, axis, a_idx, b_idx, width):
        """Convex prism: polygon ``pts2d`` in the (a, b) plane, extruded +-width/2 along axis."""
        verts = []
        for h in (-width / 2, width / 2):
            for pa, pb in pts2d:
                v = [0.0, 0.0, 0.0]
                v[a_idx], v[b_idx], v[axis] = pa, pb, h
                verts.append(tuple(v))
        return ("hull", verts)

    def hull_of_box(self, lo, hi):
        return (
            "hull",
            [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])],
        )

    def hull_of_cyl(self, d, a, b, axis, n=32):
        verts = []
        r = d / 2 / math.cos(math.pi / n)
        ai, bi = [(1, 2), (2, 0), (0, 1)][axis]
        for h in (a, b):
            for k in range(n):
                t = 2 * math.pi * k / n
                v = [0.0, 0.0, 0.0]
                v[ai], v[bi], v[axis] = r * math.cos(t), r * math.sin(t), h
                verts.append(tuple(v))
        return ("hull", verts)

    def hull_frame_box(self, frame, lo, hi):
        o, u, v, s = frame
        out = []
        for a in (lo[0], hi[0]):
            for b in (lo[1], hi[1]):
                for c in (lo[2], hi[2]):
                    out.append(tuple(o[k] + a * u[k] + b * v[k] + c * s[k] for k in range(3)))
        return ("hull", out)

    # --- servo sleeve ---------------------------------------------------------------------------
    def sleeve(self, frame, s_lo, s_hi, back_plate: bool, seat: bool, screws: bool = True):
        """Sleeve walls around a case (servo frame), open or closed at the back, with the side
        screws' holes; returns (solid, hull pieces)."""
        p = self.p
        w2 = p["case_w"] / 2 + p["fit"]
        v0 = -(p["case_h"] - p["axis_from_horn_end"]) - p["fit"]
        v1 = p["axis_from_horn_end"] + p["fit"]
        t = p["wall"]
        outer = self.frame_box(frame, (-w2 - t, v0 - t, s_lo), (w2 + t, v1 + t, s_hi))
        pocket = self.frame_box(frame, (-w2, v0, s_lo - 1), (w2, v1, s_hi + 1))
        solid = outer - pocket
        # With a seat, the walls from s = -SEAT_CUT on are in the seat plate's bored hulls (the
        # bore cuts the walls there too, 2.75 mm clear of the horn's rim).
        sh = -SEAT_CUT if seat else s_hi
        hulls = [
            self.hull_frame_box(frame, (-w2 - t, v0 - t, s_lo), (-w2, v1 + t, sh)),
            self.hull_frame_box(frame, (w2, v0 - t, s_lo), (w2 + t, v1 + t, sh)),
            self.hull_frame_box(frame, (-w2, v0 - t, s_lo), (w2, v0, sh)),
            self.hull_frame_box(frame, (-w2, v1, s_lo), (w2, v1 + t, sh)),
        ]
        back = -p["case_d"]
        if back_plate:
            plate_lo = back - p["plug_space"] - 4.0
            plate = self.frame_box(frame, (-w2, v0, plate_lo), (w2, v1, plate_lo + 4.0))
            window = self.frame_box(frame, (-12.0, -24.0, plate_lo - 1), (12.0, -4.0, plate_lo + 5))
            solid = solid + (plate - window)
            hulls.append(self.hull_frame_box(frame, (-w2, v0, plate_lo), (w2, v1, plate_lo + 4.0)))
            # Cable windows in both W walls, level with the plugs (the cables leave sideways).
            solid = solid - self.frame_box(
                frame, (-w2 - t - 1, -20.0, back - 11.0), (w2 + t + 1, -8.0, back - 3.0)
            )
            # Two ribs the case's back rests on, clear of the plugs (|u| <= 12.35 for v > -19.1).
            for sgn in (1, -1):
                rib_lo = (min(sgn * 12.6, sgn * w2), v0, back - 2.0)
                rib_hi = (max(sgn * 12.6, sgn * w2), -22.0, back)
                solid = solid + self.frame_box(frame, rib_lo, rib_hi)
                hulls.append(self.hull_frame_box(frame, rib_lo, rib_hi))
        if seat:
            # Seat plate the case's front face rests on, bored for the drive boss.
            plate = self.frame_box(frame, (-w2 - t, v0 - t, 0.0), (w2 + t, v1 + t, p["horn_proud"]))
            bore = self.frame_cyl(frame, p["bore_d"], 0.0, 0.0, -SEAT_CUT, p["horn_proud"] + 1.0)
            solid = solid - bore
            solid = solid + (plate - bore)
        if screws:
            for vv in p["side_tap_v"]:
                for ss in p["side_tap_s"]:
                    hole = self.frame_cyl(
                        frame, p["side_screw_clear_d"], vv, ss, -w2 - t - 1, w2 + t + 1, along="u"
                    )
                    solid = solid - hole
        return solid, hulls

    def bored_hulls(self, frame, u_rng, v_rng, s_rng, radius: float, n: int = 24):
        """Convex pieces covering a box (servo-frame ranges) minus a round hole of ``radius`` on
        the s axis: the hole is taken as the inscribed n-gon (the pieces reach into it by
        radius (1 - cos(pi/n)), 0.11 mm for 13.25 and n = 24: conservative)."""
        o, u, v, s = frame
        corners = [(a, b) for a in u_rng for b in v_rng]
        out = []
        for k in range(n):
            t0, t1 = 2 * math.pi * k / n, 2 * math.pi * (k + 1) / n
            pts = [(radius * math.cos(t), radius * math.sin(t)) for t in (t0, t1)]
            for t in (t0, t1):  # where the rays leave the box
                c, sn = math.cos(t), math.sin(t)
                lam = min(
                    (lim / c for lim in u_rng if abs(c) > 1e-12 and lim / c > 0),
                    default=math.inf,
                )
                lam = min(
                    lam,
                    min(
                        (lim / sn for lim in v_rng if abs(sn) > 1e-12 and lim / sn > 0),
                        default=math.inf,
                    ),
                )
                pts.append((lam * c, lam * sn))
            for a, b in corners:  # box corners inside the wedge
                ang = math.atan2(b, a) % (2 * math.pi)
                if t0 - 1e-12 <= ang <= t1 + 1e-12:
                    pts.append((a, b))
            verts = [
                tuple(o[i] + a * u[i] + b * v[i] + c * s[i] for i in range(3))
                for a, b in pts
                for c in s_rng
            ]
            out.append(("hull", verts))
        return out

    def seat_hulls(self, frame, bore: float, s0: float | None = None, s1: float | None = None):
        """Hulls of a bored plate (s0..s1, default the seat plate) round a hole of ``bore``."""
        p = self.p
        w2 = p["case_w"] / 2 + p["fit"] + p["wall"]
        v0 = -(p["case_h"] - p["axis_from_horn_end"]) - p["fit"] - p["wall"]
        v1 = p["axis_from_horn_end"] + p["fit"] + p["wall"]
        b = bore / 2
        s0 = 0.0 if s0 is None else s0
        s1 = p["horn_proud"] if s1 is None else s1
        if b <= 0:
            return [self.hull_frame_box(frame, (-w2, v0, s0), (w2, v1, s1))]
        return self.bored_hulls(frame, (-w2, w2), (v0, v1), (s0, s1), b)

    def rib_box(self, axis, a, b, rib):
        """(lo, hi) of a block along ``axis`` from a to b, ``boss_d`` wide, and as wide as the band
        (``rib`` = (index of the ring's axial direction, half width)) in the axial direction."""
        lo, hi = [-self.p["boss_d"] / 2] * 3, [self.p["boss_d"] / 2] * 3
        lo[axis], hi[axis] = min(a, b), max(a, b)
        lo[rib[0]], hi[rib[0]] = -rib[1], rib[1]
        return tuple(lo), tuple(hi)

    def drive_boss(self, axis, sign, r_from, r_tip, screw_access, rib=None):
        """Boss on a ring along ``sign`` * ``axis`` from radius r_from to the horn face at r_tip,
        with 8 M2 screw tunnels (counterbored from ``screw_access``) and a recess for the horn's
        raised centre. With ``rib`` it is a block as wide as the band (so it stands on the bed
        when the ring prints flat, instead of a cylinder lying on its side)."""
        p = self.p
        a, b = sign * r_from, sign * r_tip
        boss = self.cyl(p["boss_d"], a, b, axis)
        if rib is not None:
            boss = boss + self.box(*self.rib_box(axis, a, b, rib))
        recess = self.cyl(
            p["horn_boss_d"] + 0.6,
            b - sign * (p["horn_boss_proud"] - p["horn_proud"] + 0.3),
            b + sign,
            axis,
        )
        boss = boss - recess
        ai, bi = [(1, 2), (2, 0), (0, 1)][axis]
        for k in range(8):
            t = k * math.pi / 4  # all 8 horn holes (which 4 are tapped M2: see PARAMS)
            pos = [0.0, 0.0, 0.0]
            pos[ai] = p["horn_pcd"] / 2 * math.cos(t)
            pos[bi] = p["horn_pcd"] / 2 * math.sin(t)
            shank = self._cyl_at(p["horn_screw_clear_d"], pos, b - sign * 6.0, b + sign, axis)
            head = self._cyl_at(4.5, pos, sign * screw_access, b - sign * 5.0, axis)
            boss = boss - shank - head
        if rib is not None:
            return boss, [self.hull_of_box(*self.rib_box(axis, a, b, rib))]
        return boss, [self.hull_of_cyl(p["boss_d"], a, b, axis)]

    def _cyl_at(self, d, pos, a, b, axis):
        bd = self.bd
        c = self.cyl(d, a, b, axis)
        off = list(pos)
        off[axis] = 0.0
        return c.moved(bd.Location(tuple(off)))

    # --- the parts ------------------------------------------------------------------------------
    def _build(self) -> None:
        p, L = self.p, self.L
        zc = -p["centre_height"]  # the floor in the centre frame
        X, Y, Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
        nX, nY, nZ = (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0)
        # Servo frames (origin, u, v, s): s points from the case to its horn.
        f1 = ((0.0, 0.0, -L["front1"]), X, Y, Z)  # base, shaft up, far end towards -y
        f2 = ((0.0, L["front2"], 0.0), X, Z, nY)  # outer ring +y, shaft towards the centre
        f3 = ((L["front3"], 0.0, 0.0), Z, Y, nX)  # middle ring +x, shaft towards the centre
        fcw = ((-L["front3"], 0.0, 0.0), nZ, Y, X)  # the dummy (counterweight) at -x, mirrored
        self.servos = {"servo1": f1, "servo2": f2, "servo3": f3, "counterweight": fcw}

        back = -p["case_d"]
        s_plate = back - p["plug_space"] - 4.0
        w2 = p["case_w"] / 2 + p["fit"] + p["wall"]
        v0 = -(p["case_h"] - p["axis_from_horn_end"]) - p["fit"] - p["wall"]
        v1 = p["axis_from_horn_end"] + p["fit"] + p["wall"]
        self._frame = {
            "zc": zc,
            "f1": f1,
            "f2": f2,
            "f3": f3,
            "fcw": fcw,
            "back": back,
            "s_plate": s_plate,
            "w2": w2,
            "v0": v0,
            "v1": v1,
        }
        self._base()
        self._outer_ring()
        self._middle_ring()
        self._inner_ring()
        self._payload()
        self._dummy()

    def _base(self) -> None:
        """Base: plate, column, servo 1 sleeve."""
        p = self.p
        L = self.L
        bd = self.bd
        zc = self._frame["zc"]
        f1 = self._frame["f1"]
        s_plate = self._frame["s_plate"]
        w2 = self._frame["w2"]
        v0 = self._frame["v0"]
        v1 = self._frame["v1"]
        sl1, h_sl1 = self.sleeve(f1, s_plate, -6.0, back_plate=True, seat=False)
        col_top = -L["front1"] + s_plate
        px, py, pt = p["base_plate"]
        plate = self.box(
            (-px / 2, -py / 2 + (v0 + v1) / 2, zc), (px / 2, py / 2 + (v0 + v1) / 2, zc + pt)
        )
        col_o = self.box((-w2, v0, zc + pt - 0.5), (w2, v1, col_top))
        col_i = self.box((-w2 + 3, v0 + 3, zc + pt), (w2 - 3, v1 - 3, col_top + 1))
        slot = self.box((-8.0, v0 - 1, zc + pt), (8.0, v0 + 4, zc + pt + 20.0))  # cable exit
        base = plate + (col_o - col_i - slot) + sl1
        for sx in (-1, 1):
            for sy in (-1, 1):
                hole = self.cyl(4.5, zc - 1, zc + pt + 1, 2).moved(
                    bd.Location((sx * (px / 2 - 10), (v0 + v1) / 2 + sy * (py / 2 - 10), 0))
                )
                base = base - hole
        # 45 deg gussets (printable) from the plate to the column on the four sides.
        g = 30.0
        for sgn, ax in ((1, 0), (-1, 0), (1, 1), (-1, 1)):
            if ax == 0:
                x0 = sgn * w2
                pts = [(x0, zc + pt), (x0 + sgn * g, zc + pt), (x0, zc + pt + g)]
                prof = bd.Polygon(*[(a, b) for a, b in pts], align=None)
                gus = bd.extrude(bd.Plane.XZ * prof, amount=4.0, both=True).moved(
                    bd.Location((0, (v0 + v1) / 2, 0))
                )
            else:
                y0 = v1 if sgn > 0 else v0
                pts = [(y0, zc + pt), (y0 + sgn * g, zc + pt), (y0, zc + pt + g)]
                prof = bd.Polygon(*[(a, b) for a, b in pts], align=None)
                gus = bd.extrude(bd.Plane.YZ * prof, amount=4.0, both=True)
            base = base + gus
        self.parts["base"] = base
        self.pieces["base"] = [
            self.hull_of_box(
                (-px / 2, -py / 2 + (v0 + v1) / 2, zc), (px / 2, py / 2 + (v0 + v1) / 2, zc + pt)
            ),
            self.hull_of_box((-w2, v0, zc + pt), (w2, v1, col_top)),
            *h_sl1,
        ]

    def _outer_ring(self) -> None:
        """Outer ring: band (+groove), servo 2 sleeve at +y, bearing block at -y, drive boss at -z."""
        p = self.p
        L = self.L
        f2 = self._frame["f2"]
        s_plate = self._frame["s_plate"]
        wo = p["band_axial_outer"]
        ring = self.band(p["r_outer"], 0, wo)
        groove = self.cyl(
            2 * L["outer_out"] + 1, -p["groove_w"] / 2, p["groove_w"] / 2, 0
        ) - self.cyl(2 * (L["outer_out"] - p["groove_depth"]), -p["groove_w"], p["groove_w"], 0)
        ring = ring - groove
        sl2, h_sl2 = self.sleeve(f2, s_plate, -6.0, back_plate=True, seat=False)
        # The sleeve's back plate is flat; fill from it to the curved band.
        # The back plate's face (y = outer_in) touches the band's inner face on the axis and runs
        # into the band away from it, so the union needs no fill.
        ring = ring + sl2
        # Cable slot through the band behind servo 2's back plate, into the outer groove.
        ring = ring - self.frame_box(f2, (-5.0, -17.0, s_plate - 10.0), (5.0, -11.0, s_plate + 1.0))
        blk = self.box((-wo / 2, -(L["outer_in"] + 1.0), -12.0), (wo / 2, -L["block2"], 12.0))
        blk = blk & self.cyl(2 * L["outer_in"] + 1.0, -wo, wo, 0)
        axle = self.cyl(4.0 + p["axle_fit"], -(L["outer_out"] + 1), -(L["block2"] - 1), 1)
        boss1, h_boss1 = self.drive_boss(
            2, -1, L["outer_in"] - 1.0, L["horn1"], L["outer_in"], rib=(0, wo / 2)
        )
        ring = ring + blk + boss1 - axle
        ring = self._dowel_cut(ring, p["r_outer"], 0, wo, (45, 135, 225, 315))
        self.parts["outer_ring"] = ring
        self.pieces["outer_ring"] = [
            *self.band_pieces(p["r_outer"], 0, wo),
            *h_sl2,
            self.hull_of_box((-wo / 2, -L["outer_in"] - 1.0, -12.0), (wo / 2, -L["block2"], 12.0)),
            *h_boss1,
        ]

    def _middle_ring(self) -> None:
        """Middle ring: band (+groove), servo 3 seat/sleeve at +x, dummy holder at -x, bosses +-y."""
        p = self.p
        L = self.L
        f3 = self._frame["f3"]
        fcw = self._frame["fcw"]
        w2 = self._frame["w2"]
        v0 = self._frame["v0"]
        v1 = self._frame["v1"]
        wm = p["band_axial_middle"]
        ring = self.band(p["r_middle"], 2, wm)
        groove = self.cyl(
            2 * L["middle_out"] + 1, -p["groove_w"] / 2, p["groove_w"] / 2, 2
        ) - self.cyl(2 * (L["middle_out"] - p["groove_depth"]), -p["groove_w"], p["groove_w"], 2)
        ring = ring - groove
        s_back3 = (
            p["side_tap_s"][1] - 7.0
        )  # the sleeve covers the case to 7 mm past the far screw row
        sl3, h_sl3 = self.sleeve(f3, s_back3, p["horn_proud"], back_plate=False, seat=True)
        slc, h_slc = self.sleeve(
            fcw, s_back3, p["horn_proud"], back_plate=False, seat=True, screws=True
        )
        # Fill between the flat seat plates and the curved band.
        # (outside the band's inner face: nothing reaches into the ring's opening).
        depth = L["middle_out"] - L["middle_in"]
        inside = self.cyl(2 * L["middle_in"], -wm, wm, 2)
        fill3 = (
            self.frame_box(f3, (-w2, v0, p["horn_proud"]), (w2, v1, p["horn_proud"] + depth))
            - inside
        )
        fillc = (
            self.frame_box(fcw, (-w2, v0, p["horn_proud"]), (w2, v1, p["horn_proud"] + depth))
            - inside
        )
        bore3 = self.cyl(p["bore_d"], L["middle_in"] - 2.0, L["front3"] + 1.0, 0)
        axle3 = self.cyl(4.0 + p["axle_fit"], -(L["front3"] + 1.0), -(L["middle_in"] - 1.0), 0)
        boss2, h_boss2 = self.drive_boss(
            1, 1, L["middle_in"] + 1.0, L["horn2"], L["middle_in"], rib=(2, wm / 2)
        )
        piv2_box = self.rib_box(1, -(L["middle_in"] + 1.0), -L["horn2"], (2, wm / 2))
        piv2 = self.box(*piv2_box)
        insert2 = self.cyl(5.6, -(L["horn2"] + 1.0), -(L["horn2"] - 8.0), 1)  # M4 heat-set insert
        ring = ring + sl3 + slc + fill3 + fillc + boss2 + (piv2 - insert2)
        ring = ring - bore3 - axle3
        ring = self._dowel_cut(ring, p["r_middle"], 2, wm, (45, 225))
        self.parts["middle_ring"] = ring
        bore_half = math.asin((p["bore_d"] / 2) / L["middle_in"]) + math.pi / p["ring_pieces"]

        def near_x(phi: float) -> bool:
            d = (phi + math.pi) % (2 * math.pi) - math.pi
            return abs(d) < bore_half

        pieces = self.band_pieces(p["r_middle"], 2, wm, skip=(near_x,))
        # The band sectors round +x, as slabs above and below the bore.
        b = p["bore_d"] / 2
        x_in = (
            math.sqrt(L["middle_in"] ** 2 - (b + 2.0) ** 2) - 0.3
        )  # the inner face's lowest x there
        pieces += self.bored_hulls(
            ((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0)),
            (-b - 2.0, b + 2.0),
            (-wm / 2, wm / 2),
            (x_in, L["middle_out"] + 0.5),
            b,
        )
        pieces += (
            h_sl3
            + self.seat_hulls(f3, p["bore_d"], -SEAT_CUT)
            + h_slc
            + self.seat_hulls(fcw, 0.0, -SEAT_CUT)
        )
        depth = L["middle_out"] - L["middle_in"]
        pieces += self.seat_hulls(f3, p["bore_d"], p["horn_proud"], p["horn_proud"] + depth)
        pieces += [
            self.hull_frame_box(fcw, (-w2, v0, p["horn_proud"]), (w2, v1, p["horn_proud"] + depth))
        ]
        pieces += [*h_boss2, self.hull_of_box(*piv2_box)]
        self.pieces["middle_ring"] = [pc for pc in pieces if pc[1]]

    def _inner_ring(self) -> None:
        """Inner ring: band, drive boss +x, pivot boss -x, strut screw holes +-z."""
        p = self.p
        L = self.L
        wi = p["band_axial_inner"]
        ring = self.band(p["r_inner"], 1, wi)
        boss3, h_boss3 = self.drive_boss(0, 1, L["inner_in"] + 1.0, L["horn3"], L["inner_in"])
        piv3 = self.cyl(p["boss_d"], -(L["inner_in"] + 1.0), -L["pivot3"], 0)
        insert3 = self.cyl(5.6, -(L["pivot3"] + 1.0), -(L["pivot3"] - 8.0), 0)
        ring = ring + boss3 + (piv3 - insert3)
        for sgn in (1, -1):
            ring = ring - self.cyl(3.4, sgn * (L["inner_in"] - 1), sgn * (L["inner_out"] + 1), 2)
        self.parts["inner_ring"] = ring
        self.pieces["inner_ring"] = [
            *self.band_pieces(p["r_inner"], 1, wi),
            *h_boss3,
            self.hull_of_cyl(p["boss_d"], -(L["inner_in"] + 1.0), -L["pivot3"], 0),
        ]

    def _payload(self) -> None:
        """Payload: core cube + struts, IMU pocket on -y; six coloured tiles."""
        p = self.p
        L = self.L
        bd = self.bd
        c2 = p["cube"] / 2
        t = p["tile"]
        core = self.box((-c2 + t, -c2 + t, -c2 + t), (c2 - t, c2 - t, c2 - t))
        s2 = p["strut"] / 2
        d2 = c2 - t  # the struts are as deep (y) as the core
        # The struts end 2 x fit short of the ring's inner face, so the payload slides into the
        # ring along y (their corners would touch the curved face); the screws pull them on.
        end = L["inner_in"] - 2 * p["fit"]
        for sgn in (1, -1):
            strut = self.box(
                (-s2, -d2, min(sgn * (c2 - t), sgn * end)),
                (s2, d2, max(sgn * (c2 - t), sgn * end)),
            )
            insert = self.cyl(4.0, sgn * (end + 0.1), sgn * (end - 7.0), 2)  # M3 heat-set insert
            core = core + strut - insert
        bw, bh, _ = p["imu_board"]
        # Pocket: board x along payload +x, board y along payload +z, component side facing -y.
        pk = self.box(
            (-bw / 2 - 0.3, -c2 - 1, -bh / 2 - 0.3),
            (bw / 2 + 0.3, -c2 + p["imu_pocket_depth"], bh / 2 + 0.3),
        )
        core = core - pk
        floor_y = -c2 + p["imu_pocket_depth"]
        for hx, hy in p["imu_holes"]:
            x, z = hx - bw / 2, hy - bh / 2
            post = self.cyl(5.0, floor_y - p["imu_standoff"], floor_y, 1).moved(
                bd.Location((x, 0, z))
            )
            pilot = self.cyl(2.1, floor_y - p["imu_standoff"] - 0.1, floor_y + 4.0, 1).moved(
                bd.Location((x, 0, z))
            )
            core = core + post - pilot  # 2 mm posts, 6 mm M2.5 self-tapping pilots
        # Cable slot from the pocket to the -z strut side.
        core = core - self.box((-4.0, -c2 - 1, -c2 - 1), (4.0, floor_y - 2.0, -bh / 2))
        self.parts["payload"] = core
        tiles = {}
        for axis, name in ((0, "x"), (1, "y"), (2, "z")):
            for sgn, sfx in ((1, "pos"), (-1, "neg")):
                lo, hi = [-c2 + t, -c2 + t, -c2 + t], [c2 - t, c2 - t, c2 - t]
                lo[axis], hi[axis] = (c2 - t, c2) if sgn > 0 else (-c2, -c2 + t)
                tile = self.box(tuple(lo), tuple(hi))
                if axis == 2:
                    # Two strips, one each side of the strut plate.
                    tile = tile - self.box(
                        (-s2 - 0.3, -c2 - 1, -c2 - 1), (s2 + 0.3, c2 + 1, c2 + 1)
                    )
                if axis == 1 and sgn < 0:
                    tile = (
                        tile
                        - pk
                        - self.box((-4.0, -c2 - 1, -c2 - 1), (4.0, floor_y - 2.0, -bh / 2))
                    )
                tiles[f"tile_{name}{sfx}"] = tile
        self.tiles = tiles
        self.pieces["payload"] = [
            self.hull_of_box((-c2, -c2, -c2), (c2, c2, c2)),
            self.hull_of_box((-s2, -d2, c2), (s2, d2, end)),
            self.hull_of_box((-s2, -d2, -end), (s2, d2, -c2)),
        ]

    def _dummy(self) -> None:
        """Counterweight dummy: a case-sized box for servo 3's twin sleeve at -x, filled with
        steel to the servo's weight; a recess in its front face for the joint-3 axle's head."""
        p = self.p
        fcw = self._frame["fcw"]
        cw, ch, cd = p["case_w"] / 2, p["case_h"], p["case_d"]
        vh = p["axis_from_horn_end"]
        dummy = self.frame_box(fcw, (-cw, vh - ch, -cd), (cw, vh, 0.0))
        dummy = dummy - self.frame_box(
            fcw, (-cw + 2.0, vh - ch + 2.0, -cd - 1.0), (cw - 2.0, vh - 2.0, -5.0)
        )
        dummy = dummy - self.frame_cyl(fcw, 8.0, 0.0, 0.0, -4.5, 0.5)
        for vv in p["side_tap_v"]:
            for ss in p["side_tap_s"]:
                for sgn in (1, -1):  # M2.5 self-tapping pilots where the servo has its taps
                    dummy = dummy - self.frame_cyl(
                        fcw, 2.1, vv, ss, sgn * (cw - 5.0), sgn * (cw + 1.0), along="u"
                    )
        self.parts["dummy"] = dummy

    def _dowel_cut(self, ring, radius, axis, width, angles_deg):
        """Holes for two dowels across each split plane at ``angles_deg`` (in the ring plane)."""
        bd = self.bd
        p = self.p
        ai, bi = [(1, 2), (2, 0), (0, 1)][axis]
        for ang in angles_deg:
            t = math.radians(ang)
            for h in (-width / 4, width / 4):
                pos = [0.0, 0.0, 0.0]
                pos[ai], pos[bi], pos[axis] = radius * math.cos(t), radius * math.sin(t), h
                tang = [0.0, 0.0, 0.0]
                tang[ai], tang[bi] = -math.sin(t), math.cos(t)
                c = bd.Cylinder(p["dowel_d"] / 2, 2 * p["dowel_depth"])
                plane = bd.Plane(origin=tuple(pos), z_dir=tuple(tang))
                ring = ring - c.moved(bd.Location(plane))
        return ring

    def split(self, name: str) -> dict[str, object]:
        """Print pieces of a part: rings cut at their split planes (radial planes through the axis)."""
        bd = self.bd
        part = self.parts[name]
        if name == "outer_ring":
            axis, cuts = 0, (45, 135, 225, 315)
        elif name == "middle_ring":
            axis, cuts = 2, (45, 225)
        else:
            return {name: part}
        ai, bi = [(1, 2), (2, 0), (0, 1)][axis]
        out = {}
        big = 400.0
        for k, a0 in enumerate(cuts):
            a1 = cuts[(k + 1) % len(cuts)]
            if a1 <= a0:
                a1 += 360
            pts = [(0.0, 0.0)]
            n = 8
            for j in range(n + 1):
                t = math.radians(a0 + (a1 - a0) * j / n)
                pts.append((big * math.cos(t), big * math.sin(t)))
            verts3 = []
            for h in (-big, big):
                for pa, pb in pts:
                    v = [0.0, 0.0, 0.0]
                    v[ai], v[bi], v[axis] = pa, pb, h
                    verts3.append(bd.Vector(*v))
            wedge = _convex_solid(bd, verts3)
            piece = part & wedge
            mid = (a0 + a1) / 2 % 360
            out[f"{name}_{round(mid):03d}"] = piece
        return out


def _convex_solid(bd, verts):
    """A solid from the convex hull of ``verts`` (build123d Vectors) via scipy's hull."""
    import numpy as np
    from scipy.spatial import ConvexHull

    pts = np.array([[v.X, v.Y, v.Z] for v in verts])
    hull = ConvexHull(pts)
    faces = []
    for simplex, eq in zip(hull.simplices, hull.equations, strict=True):
        tri = pts[simplex]
        n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
        if np.dot(n, eq[:3]) < 0:
            tri = tri[::-1]
        faces.append(bd.Face(bd.Wire.make_polygon([bd.Vector(*q) for q in tri], close=True)))
    shell = bd.Shell(faces)
    return bd.Solid(shell).clean()


# ------------------------------------------------------------------------------------------------
# Mesh output: deterministic binary STL and 3MF written here (no timestamps).
# ------------------------------------------------------------------------------------------------


def tessellate(shape, tol: float, ang: float):
    """(vertices (n, 3), triangles (m, 3)) of a build123d shape, vertices merged."""
    import numpy as np

    verts, tris = shape.tessellate(tol, ang)
    v = np.array([[q.X, q.Y, q.Z] for q in verts], dtype=float)
    f = np.array(tris, dtype=np.int64).reshape(-1, 3)
    # Merge coincident vertices (tessellation duplicates them along face edges).
    key = np.round(v, 5)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    f = inv.reshape(-1)[f]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    return uniq, f


def write_stl(path: Path, v, f) -> None:
    """Binary STL, fixed header (deterministic)."""
    import numpy as np

    tri = v[f].astype(np.float32)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    n = (n / np.where(ln > 0, ln, 1)).astype(np.float32)
    rec = np.zeros(len(f), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["n"], rec["v"] = n, tri
    header = b"models/make_parts.py binary STL [mm]".ljust(80, b" ")
    path.write_bytes(header + struct.pack("<I", len(f)) + rec.tobytes())


def write_3mf(path: Path, objects: list[tuple[str, object, object, tuple[float, ...]]]) -> None:
    """3MF (mm) with one object per (name, vertices, triangles, rgba); colours as base materials."""
    mats = "".join(
        f'<base name="{name}" displaycolor="#{int(r * 255):02X}{int(g * 255):02X}{int(b * 255):02X}"/>'
        for name, _, _, (r, g, b, _a) in objects
    )
    objs, items = [], []
    for i, (name, v, f, _) in enumerate(objects, start=1):
        vs = "".join(f'<vertex x="{x:.4f}" y="{y:.4f}" z="{z:.4f}"/>' for x, y, z in v)
        ts = "".join(f'<triangle v1="{a}" v2="{b}" v3="{c}"/>' for a, b, c in f)
        objs.append(
            f'<object id="{i + 1}" name="{name}" type="model" pid="1" pindex="{i - 1}"><mesh><vertices>{vs}</vertices><triangles>{ts}</triangles></mesh></object>'
        )
        items.append(f'<item objectid="{i + 1}"/>')
    model = (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<model unit="millimeter" xml:lang="en-US" xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02">'
        f'<resources><basematerials id="1">{mats}</basematerials>{"".join(objs)}</resources>'
        f"<build>{''.join(items)}</build></model>"
    )
    ctypes = (
        '<?xml version="1.0" encoding="UTF-8"?>\n<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
        '<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>'
        '<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/></Types>'
    )
    rels = (
        '<?xml version="1.0" encoding="UTF-8"?>\n<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
        '<Relationship Target="/3D/3dmodel.model" Id="rel0" Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/></Relationships>'
    )
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, text in (
            ("[Content_Types].xml", ctypes),
            ("_rels/.rels", rels),
            ("3D/3dmodel.model", model),
        ):
            info = zipfile.ZipInfo(name, date_time=(2026, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, text)


# ------------------------------------------------------------------------------------------------
# Print pieces: orientation on the bed, bed fit and overhang figures.
# ------------------------------------------------------------------------------------------------

#: Rotation assembly -> print frame per part (rows: the print x, y, z in assembly coordinates).
PRINT_ROTATION = {
    "base": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),  # on the base plate
    "outer_ring": ((0, 1, 0), (0, 0, 1), (1, 0, 0)),  # on a band face (x down)
    "middle_ring": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),  # on a band face (z down)
    "inner_ring": ((0, 0, 1), (1, 0, 0), (0, 1, 0)),  # on a band face (y down)
    "payload": ((1, 0, 0), (0, 0, 1), (0, -1, 0)),  # on its +y face, the IMU pocket up
    "dummy": ((0, 0, 1), (0, 1, 0), (-1, 0, 0)),  # on its front face, the cavity open upwards
}
BED = 220.0  # [mm] square bed


def to_print(v, rot):
    """Vertices (n, 3) in the assembly frame -> print frame, on the bed (z >= 0), centred."""
    import numpy as np

    r = np.array(rot, dtype=float)
    w = v @ r.T
    w -= [(w[:, 0].max() + w[:, 0].min()) / 2, (w[:, 1].max() + w[:, 1].min()) / 2, w[:, 2].min()]
    return w


def bed_fit(v) -> tuple[float, float, float]:
    """(angle [deg], x, y) of the footprint of print-frame vertices turned on the bed so that its
    larger side is smallest; fits when both sides <= BED."""
    import numpy as np

    best = None
    for deg in range(0, 90):
        t = math.radians(deg)
        c, s = math.cos(t), math.sin(t)
        x = v[:, 0] * c - v[:, 1] * s
        y = v[:, 0] * s + v[:, 1] * c
        size = (float(np.ptp(x)), float(np.ptp(y)))
        if best is None or max(size) < max(best[1:]):
            best = (float(deg), *size)
    return best


def overhang_area(v, f, limit_deg: float = 45.0) -> float:
    """Area [mm^2] of downward faces steeper than ``limit_deg`` from vertical, off the bed."""
    import numpy as np

    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(n, axis=1) / 2
    nz = n[:, 2] / np.maximum(2 * area, 1e-12)
    off_bed = tri[:, :, 2].min(axis=1) > 0.2
    return float(area[(nz < -math.cos(math.radians(limit_deg))) & off_bed].sum())


# ------------------------------------------------------------------------------------------------
# MJCF
# ------------------------------------------------------------------------------------------------


def _f(*xs: float) -> str:
    return " ".join(f"{x:.6g}" for x in xs)


def _look_at(pos, target) -> str:
    f = [t - p for t, p in zip(target, pos, strict=True)]
    n = math.sqrt(sum(x * x for x in f))
    f = [x / n for x in f]
    right = [f[1], -f[0], 0.0]
    n = math.sqrt(sum(x * x for x in right))
    right = [x / n for x in right]
    up = [
        right[1] * f[2] - right[2] * f[1],
        right[2] * f[0] - right[0] * f[2],
        right[0] * f[1] - right[1] * f[0],
    ]
    return _f(*right, *up)


#: Which MJCF body carries each part and servo item (the assembly's kinematic tree).
BODY_OF = {
    "base": "stand",  # a body without a joint: welded to the world
    "servo1": "stand",
    "outer_ring": "outer_ring",
    "servo2": "outer_ring",
    "horn1": "outer_ring",
    "middle_ring": "middle_ring",
    "servo3": "middle_ring",
    "counterweight": "middle_ring",
    "horn2": "middle_ring",
    "inner_ring": "inner_ring",
    "payload": "inner_ring",
    "horn3": "inner_ring",
}


def servo_geoms(name: str, frame, p=PARAMS) -> dict[str, str]:
    """MJCF geoms of one servo item: case box (the servo's mass), horn (child side)."""
    o, u, v, s = frame
    h = p["case_h"]
    vc = p["axis_from_horn_end"] - h / 2  # case centre along v
    sc = -p["case_d"] / 2

    def at(du, dv, ds):
        return tuple((o[k] + du * u[k] + dv * v[k] + ds * s[k]) / 1000 for k in range(3))

    ax = f'xyaxes="{_f(*u, *v)}"'
    out = {}
    cname = "counterweight" if name == "counterweight" else f"{name}_case"
    rgba = COLOURS["steel"] if name == "counterweight" else COLOURS["servo"]
    # The counterweight (printed dummy + steel, 57.2 g in all) is drawn by the dummy's mesh.
    group = ' group="3"' if name == "counterweight" else ""
    out["case"] = (
        f'<geom name="{cname}" type="box" size="{_f(p["case_w"] / 2000, h / 2000, p["case_d"] / 2000)}" '
        f'pos="{_f(*at(0, vc, sc))}" {ax} mass="{p["servo_mass"] / 1000:g}" rgba="{_f(*rgba)}"{group}/>'
    )
    if name != "counterweight":
        out["horn"] = (
            f'<geom name="{name}_horn" type="cylinder" size="{_f(p["horn_d"] / 2000, p["horn_proud"] / 2000)}" '
            f'pos="{_f(*at(0, 0, p["horn_proud"] / 2))}" {ax} density="0" rgba="{_f(*COLOURS["horn"])}"/>'
        )
    return out


def plug_keepout(frame, p=PARAMS) -> list[tuple[float, float, float]]:
    """The 8 corners [mm, assembly frame] of the box behind a servo's back face that its plugs and
    their cables' bend need (both sockets, across the case's W), kept clear by the sweep."""
    o, u, v, s = frame
    pu1 = p["plug_u"][1]
    pv0, pv1 = p["plug_v"]
    s0, s1 = -p["case_d"] - p["plug_space"], -p["case_d"]
    return [
        tuple(o[k] + du * u[k] + dv * v[k] + ds * s[k] for k in range(3))
        for du in (-pu1, pu1)
        for dv in (pv0, pv1)
        for ds in (s0, s1)
    ]


def collision_pieces(pieces: dict[str, list], servos) -> dict[str, object]:
    """The clearance sweep's geometry, per MJCF body: convex pieces covering each printed part
    (``<part>_c<k>``) and each servo's plug keep-out (``servo<k>_plugs``), as vertex lists [m] in
    the body's frame (the assembly frame: every body's origin is the gimbal centre in the zero
    pose). ``tests/test_parts.py`` adds them to ``models/gimbal.xml`` as convex mesh geoms."""
    bodies: dict[str, dict[str, list]] = {}

    def add(body: str, name: str, verts) -> None:
        bodies.setdefault(body, {})[name] = [[float(_f(c / 1000)) for c in q] for q in verts]

    for part, plist in pieces.items():
        for k, (_, verts) in enumerate(plist):
            add(BODY_OF[part], f"{part}_c{k}", verts)
    for name in ("servo1", "servo2", "servo3"):
        add(BODY_OF[name], f"{name}_plugs", plug_keepout(servos[name]))
    return {
        "generated_by": "models/make_parts.py",
        "what": "convex collision pieces [m] per body of models/gimbal.xml, in the body frame",
        "bodies": bodies,
    }


def build_mjcf(meshes: dict[str, str], masses: dict[str, float], servos, explode=None) -> str:
    """``models/gimbal.xml``: the gimbal made of the parts' meshes, masses [kg] from their printed
    volumes, each servo case's mass where its sleeve holds it; ``explode`` (body -> offset [m])
    moves parts apart for the exploded picture.

    ``meshes`` maps a part to its mesh file in ``MESHDIR`` (mm, assembly frame), ``masses`` a
    part to its printed mass [g]. Names the rest of the code uses (joints ``joint1..3``,
    actuators ``servo1..3``, the case geoms ``servo<k>_case`` and ``counterweight`` whose masses
    ``sim.model.load_gimbal`` sets per servo model, the ``payload`` site and ``payload_quat``
    sensor, the ``oblique`` and ``front`` cameras, the ring bodies) are fixed here.
    """
    p = PARAMS
    zc = p["centre_height"] / 1000
    explode = explode or {}
    a_lines: list[str] = []
    a = a_lines.append
    a('<mujoco model="gimbal">')
    a(
        "  <!-- GENERATED by models/make_parts.py from the printable parts (models/parts/): edit that script and regenerate. -->"
    )
    a(
        "  <!-- Three-servo gimbal: outer ring (joint 1, world z), middle ring (joint 2, y), inner ring"
    )
    a("       (joint 3, x) carrying the payload; all axes through one centre. In the zero pose the")
    a(
        "       payload frame is the world frame, so payload = q_z(t1) q_y(t2) q_x(t3) (intrinsic ZYX)."
    )
    a(
        f"       Part masses: the printed volumes x PLA {p['pla_density']} g/cm^3 x infill factor {p['infill_factor']} (printed / solid"
    )
    a(
        "       mass, an estimate), spread uniformly over each part's mesh; servo cases as boxes where the sleeves"
    )
    a(
        "       hold them. Servo fields (actuators, armature, damping, friction, case and counterweight masses)"
    )
    a(
        "       are placeholders that sim.model.load_gimbal overwrites (control table + models/servos.toml)."
    )
    a(
        "       The clearance sweep's collision pieces are in parts/collision.json, not here: tests/test_parts.py adds them. -->"
    )
    a(f'  <compiler angle="radian" autolimits="true" meshdir="{MESHDIR}"/>')
    # 2 kHz physics; implicitfast integrates the servo's velocity feedback (back-EMF, D gain,
    # joint damping) implicitly, which keeps a stiff geared servo stable at this step. No
    # contacts: the parts keep >= 2 mm apart (the sweep), nothing rests on the floor. One chain is
    # one constraint island, so island discovery would only cost time.
    a(
        '  <option timestep="0.0005" integrator="implicitfast"><flag contact="disable" island="disable"/></option>'
    )
    a('  <visual><global offwidth="1280" offheight="960"/><quality shadowsize="4096"/></visual>')
    a("  <asset>")
    a(
        '    <texture name="grid" type="2d" builtin="checker" rgb1=".82 .84 .86" rgb2=".72 .74 .77" width="512" height="512"/>'
    )
    a('    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0.05"/>')
    a(
        '    <texture name="sky" type="skybox" builtin="gradient" rgb1=".95 .96 .98" rgb2=".75 .8 .86" width="256" height="256"/>'
    )
    for name, file in meshes.items():
        a(f'    <mesh name="{name}" file="{file}" scale="0.001 0.001 0.001" inertia="exact"/>')
    a("  </asset>")
    a("  <default>")
    a('    <geom contype="0" conaffinity="0"/>')
    a('    <joint type="hinge" armature="0" damping="0" frictionloss="0"/>')
    a('    <default class="visual"><geom type="mesh" group="2"/></default>')
    a('    <default class="decor"><geom group="2" density="0"/></default>')
    a("  </default>")
    a("  <worldbody>")
    a(
        '    <light name="key" pos="0.6 -0.8 1.6" dir="-0.35 0.45 -0.8" diffuse=".8 .8 .8" castshadow="true"/>'
    )
    a(
        '    <light name="fill" pos="-0.8 0.6 1.2" dir="0.5 -0.4 -0.6" diffuse=".35 .35 .38" castshadow="false"/>'
    )
    a(
        '    <geom name="floor" type="plane" size="1 1 0.02" material="floor" contype="1" conaffinity="1"/>'
    )
    target = (0.0, 0.0, zc)
    oblique, front = (0.52, -0.4, 0.55), (0.75, 0.0, zc)
    a(
        f'    <camera name="oblique" pos="{_f(*oblique)}" xyaxes="{_look_at(oblique, target)}" fovy="45"/>'
    )
    a(f'    <camera name="front" pos="{_f(*front)}" xyaxes="{_look_at(front, target)}" fovy="45"/>')
    close = (0.42, -0.5, 0.5)
    a(
        f'    <camera name="close" pos="{_f(*close)}" xyaxes="{_look_at(close, (0.0, 0.0, 0.27))}" fovy="45"/>'
    )
    if explode:
        expl = (0.55, -1.05, 0.78)
        a(
            f'    <camera name="exploded" pos="{_f(*expl)}" xyaxes="{_look_at(expl, (0.17, 0.0, 0.36))}" fovy="45"/>'
        )
    # A fixed world frame on the base plate's +x +y corner (in view of the oblique camera),
    # massless: x red, y green, z blue (the payload's tiles use the same colours for its axes).
    plate_x, plate_y, plate_t = p["base_plate"]
    corner = (plate_x / 2000 - 0.02, plate_y / 2000 - 0.02, plate_t / 1000)
    for nm, step, col in (
        ("x", (0.06, 0, 0), COLOURS["tile_xpos"]),
        ("y", (0, 0.05, 0), COLOURS["tile_ypos"]),
        ("z", (0, 0, 0.06), COLOURS["tile_zpos"]),
    ):
        end = tuple(c + d for c, d in zip(corner, step, strict=True))
        a(
            f'    <geom name="world_{nm}" class="decor" type="cylinder" size="0.003" fromto="{_f(*corner, *end)}" rgba="{_f(*col)}"/>'
        )

    def part_geoms(part: str, indent: str) -> None:
        rgba = COLOURS[part]
        a(
            f'{indent}<geom name="{part}" class="visual" mesh="{part}" mass="{masses[part] / 1000:.6g}" rgba="{_f(*rgba)}"/>'
        )
        if part == "payload":
            for t in ("xpos", "xneg", "ypos", "yneg", "zpos", "zneg"):
                a(
                    f'{indent}<geom name="tile_{t}" class="visual" mesh="tile_{t}" mass="{masses["tile_" + t] / 1000:.6g}" rgba="{_f(*COLOURS["tile_" + t])}"/>'
                )

    def servo(name: str, indent: str, keys=("case",)) -> None:
        g = servo_geoms(name, servos[name])
        for k in keys:
            if k in g:
                a(indent + g[k])

    off = explode.get("world", (0, 0, 0))
    a(f'    <body name="stand" pos="{_f(off[0], off[1], zc + off[2])}">')
    part_geoms("base", "      ")
    servo("servo1", "      ")
    a("    </body>")
    off = explode.get("outer_ring", (0, 0, 0))
    a(f'    <body name="outer_ring" pos="{_f(off[0], off[1], zc + off[2])}">')
    a('      <joint name="joint1" axis="0 0 1"/>')
    part_geoms("outer_ring", "      ")
    servo("servo2", "      ")
    servo("servo1", "      ", keys=("horn",))
    off = explode.get("middle_ring", (0, 0, 0))
    a(f'      <body name="middle_ring" pos="{_f(*off)}">')
    a('        <joint name="joint2" axis="0 1 0"/>')
    part_geoms("middle_ring", "        ")
    servo("servo3", "        ")
    servo("counterweight", "        ")
    a(
        f'        <geom name="dummy" class="visual" mesh="dummy" density="0" rgba="{_f(*COLOURS["dummy"])}"/>'
    )
    servo("servo2", "        ", keys=("horn",))
    off = explode.get("inner_ring", (0, 0, 0))
    a(f'        <body name="inner_ring" pos="{_f(*off)}">')
    a('          <joint name="joint3" axis="1 0 0"/>')
    part_geoms("inner_ring", "          ")
    servo("servo3", "          ", keys=("horn",))
    off = explode.get("payload")
    if off is not None:  # only the exploded view has the payload as a body of its own
        a(f'          <body name="payload_exploded" pos="{_f(*off)}">')
    part_geoms("payload", "            ")
    a('            <site name="payload" size="0.005" rgba="1 1 1 0"/>')
    # The IMU board (Adafruit BNO085, 4754) in its pocket: its frame is the site "imu".
    bw, bh, bt = p["imu_board"]
    floor_y = -p["cube"] / 2 + p["imu_pocket_depth"]
    board_y = floor_y - p["imu_standoff"] - bt / 2
    cx, cy = p["imu_chip"]
    a(
        f'            <geom name="imu_board" type="box" size="{_f(bw / 2000, bt / 2000, bh / 2000)}" pos="0 {board_y / 1000:.6g} 0" mass="0.003" rgba=".1 .25 .6 1"/>'
    )
    a(
        f'            <site name="imu" pos="{_f((cx - bw / 2) / 1000, (board_y - bt / 2) / 1000, (cy - bh / 2) / 1000)}" quat="0.707107 0.707107 0 0" size="0.003" rgba="1 1 0 1"/>'
    )
    if off is not None:
        a("          </body>")
    a("        </body>")
    a("      </body>")
    a("    </body>")
    a("  </worldbody>")
    a("  <actuator>")
    for i in (1, 2, 3):
        # Placeholder (an XL430-W250 at 12 V); load_gimbal replaces it per the config's servo.
        a(
            f'    <dcmotor name="servo{i}" joint="joint{i}" group="1" input="pos" nominal="12 1.5 6.388"/>'
        )
    a("  </actuator>")
    a("  <sensor>")
    a('    <framequat name="payload_quat" objtype="site" objname="payload"/>')
    for i in (1, 2, 3):
        a(f'    <jointpos name="joint{i}_pos" joint="joint{i}"/>')
    for i in (1, 2, 3):
        a(f'    <jointvel name="joint{i}_vel" joint="joint{i}"/>')
    a("  </sensor>")
    a("</mujoco>")
    return "\n".join(a_lines) + "\n"


# ------------------------------------------------------------------------------------------------
# The run
# ------------------------------------------------------------------------------------------------

#: Offsets of the bodies in the exploded picture, each from its parent [m]: the middle ring
#: drawn beside the outer ring, the inner ring and the payload lifted out of it.
EXPLODE = {
    "world": (0.0, 0.0, 0.0),
    "outer_ring": (0.0, 0.0, 0.05),
    "middle_ring": (0.36, 0.0, -0.04),
    "inner_ring": (0.0, 0.0, 0.17),
    "payload": (0.0, 0.0, 0.14),
}


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def render(
    xml_path: Path, out: Path, camera: str, qpos_deg=(0.0, 0.0, 0.0), size=(1280, 960)
) -> None:
    """Render an MJCF from ``camera`` at joint angles ``qpos_deg`` with MuJoCo offscreen
    (MUJOCO_GL=egl, or osmesa) to a PNG of ``size`` (width, height) [px], group 3 hidden."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco
    from PIL import Image

    m = mujoco.MjModel.from_xml_path(str(xml_path))
    d = mujoco.MjData(m)
    d.qpos[:] = [math.radians(q) for q in qpos_deg]
    mujoco.mj_forward(m, d)
    with mujoco.Renderer(m, height=size[1], width=size[0]) as r:
        opt = mujoco.MjvOption()
        opt.geomgroup[:] = [1, 1, 1, 0, 0, 0]
        r.update_scene(d, camera=camera, scene_option=opt)
        img = r.render()
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(out, optimize=True)


def main(argv: list[str]) -> int:
    import numpy as np

    pictures = "--no-render" not in argv
    p = PARAMS
    g = Geometry(p)
    import build123d as bd

    (PARTS_DIR / "step").mkdir(parents=True, exist_ok=True)
    (PARTS_DIR / "print").mkdir(exist_ok=True)
    (PARTS_DIR / "mesh").mkdir(exist_ok=True)
    figures: dict[str, object] = {"parts": {}, "pieces": {}}
    solid_density = p["pla_density"] * p["infill_factor"]  # g/cm^3 as printed
    meshes: dict[str, str] = {}
    masses: dict[str, float] = {}
    shapes = dict(g.parts)
    shapes.update(g.tiles)
    for name, shape in shapes.items():
        tile = name.startswith("tile_")
        if not tile:
            bd.export_step(
                shape, str(PARTS_DIR / "step" / f"{name}.step"), timestamp="2026-01-01T00:00:00"
            )
        v, f = tessellate(shape, p["mesh_tolerance"], p["angular_tolerance"])
        write_stl(PARTS_DIR / "mesh" / f"{name}.stl", v, f)
        meshes[name] = f"{name}.stl"  # in MESHDIR
        vol = shape.volume / 1000.0  # cm^3
        masses[name] = vol * solid_density
        figures["parts"][name] = {
            "volume_cm3": round(vol, 2),
            "mass_g": round(masses[name], 1),
            "triangles": len(f),
        }
    # Print pieces (on the bed), with the payload's tiles in its 3MF.
    for name in g.parts:
        for piece, shape in g.split(name).items():
            v, f = tessellate(shape, p["print_tolerance"], p["angular_tolerance"])
            w = to_print(v, PRINT_ROTATION[name])
            write_stl(PARTS_DIR / "print" / f"{piece}.stl", w, f)
            objs = [(piece, w, f, COLOURS[name])]
            if name == "payload":
                r = np.array(PRINT_ROTATION[name], dtype=float)
                shift = v @ r.T
                shift = [
                    (shift[:, 0].max() + shift[:, 0].min()) / 2,
                    (shift[:, 1].max() + shift[:, 1].min()) / 2,
                    shift[:, 2].min(),
                ]
                for tname, tshape in g.tiles.items():
                    tv, tf = tessellate(tshape, p["print_tolerance"], p["angular_tolerance"])
                    objs.append((tname, tv @ r.T - shift, tf, COLOURS[tname]))
                    # Each tile also alone, flat on the bed.
                    axis = "xyz".index(tname[5])
                    rot = {
                        0: ((0, 1, 0), (0, 0, 1), (1, 0, 0)),
                        1: ((0, 0, 1), (1, 0, 0), (0, 1, 0)),
                        2: ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
                    }[axis]
                    write_stl(PARTS_DIR / "print" / f"payload_{tname}.stl", to_print(tv, rot), tf)
            write_3mf(PARTS_DIR / "print" / f"{piece}.3mf", objs)
            deg, sx, sy = bed_fit(w)
            figures["pieces"][piece] = {
                "bed_angle_deg": deg,
                "footprint_mm": [round(sx, 1), round(sy, 1)],
                "height_mm": round(float(w[:, 2].max()), 1),
                "fits_bed": bool(max(sx, sy) <= BED),
                "overhang_mm2": round(overhang_area(w, f), 0),
                "volume_cm3": round(shape.volume / 1000, 2),
            }
    steel = p["servo_mass"] - masses["dummy"]
    figures["counterweight"] = {
        "total_g": p["servo_mass"],
        "dummy_print_g": round(masses["dummy"], 1),
        "steel_g": round(steel, 1),
        "steel_cm3": round(steel / p["steel_density"], 2),
    }
    GIMBAL_XML.write_text(build_mjcf(meshes, masses, g.servos))
    COLLISION.write_text(
        json.dumps(collision_pieces(g.pieces, g.servos), separators=(",", ":")) + "\n"
    )
    # Next to gimbal.xml, so that its meshdir holds.
    tmp = MODELS_DIR / "_exploded.xml"
    tmp.write_text(build_mjcf(meshes, masses, g.servos, explode=EXPLODE))
    try:
        if pictures:
            render(tmp, PICTURE, "exploded")
            render(GIMBAL_XML, PICTURE_ASSEMBLED, "close", ASSEMBLED_POSE)
            render(GIMBAL_XML, PICTURE_MODEL, "oblique", MODEL_POSE, size=(640, 480))
    finally:
        tmp.unlink()
    outputs = sorted(
        q
        for q in PARTS_DIR.rglob("*")
        if q.is_file() and q.suffix in (".step", ".stl", ".3mf", ".json") and q != MANIFEST
    )
    manifest = {
        "generated_by": "models/make_parts.py",
        "params_sha256": params_hash(p),
        "script_sha256": script_hash(),
        "params": p,
        "layout_mm": layout(p),
        "servo_frames_mm": {k: [list(x) for x in fr] for k, fr in g.servos.items()},
        "figures": figures,
        "outputs": {str(q.relative_to(PARTS_DIR)): _sha256(q) for q in outputs},
        "model": {"gimbal.xml": _sha256(GIMBAL_XML)},  # models/gimbal.xml
    }
    MANIFEST.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    total = sum(q.stat().st_size for q in outputs)
    print(f"wrote {len(outputs)} files to {PARTS_DIR} ({total / 1e6:.1f} MB) and {MANIFEST.name}")
    print(f"wrote {GIMBAL_XML}")
    if pictures:
        print(f"wrote {PICTURE}, {PICTURE_ASSEMBLED.name} and {PICTURE_MODEL.name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
