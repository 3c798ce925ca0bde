#!/usr/bin/env python3
"""Writes the primitive-only pick-and-place objects in models/objects/:

    banana.sdf  tennis_ball.sdf  teddy_bear.sdf  chess_piece.sdf  bowl.sdf
    and, for the Sec. 5.3 capability scenarios, peg.sdf  peg_base.sdf
    small_block.sdf  cup.sdf  tray.sdf  letter_s.sdf  letter_h.sdf  letter_o.sdf  letter_w.sdf

    .venv/bin/python models/objects/tools/generate_objects.py

Each object is one free link named like its model (== file stem); the model
frame (== link frame) lies on the table-contact plane (z = 0 is the resting
surface), so placing the model at z = 0 sets it on the table. Masses and
inertias are computed here from the primitives (uniform density per part,
scaled to the target mass) with pydrake's SpatialInertia. The SDF files are
the output of this script: edit it and re-run it rather than the files.

Contact: every collision geometry is compliant hydroelastic. Spheres,
capsules, cylinders and ellipsoids need a drake:mesh_resolution_hint; each
is as coarse as still gives a sane shape (tet counts in the comments: every
tetrahedron near the table costs time at every step).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.tree import SpatialInertia

OUT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(OUT.parent / "tools"))
import lowpoly  # noqa: E402  (models/tools, shared with the arm generator)


# ---------------------------------------------------------------------------
# geometry helpers: a part is (name, kind, dims, pose xyz, rpy)
def geom_xml(kind, dims):
    if kind == "sphere":
        return f"<sphere><radius>{dims[0]:.5g}</radius></sphere>"
    if kind == "ellipsoid":
        return ("<ellipsoid><radii>" + " ".join(f"{d:.5g}" for d in dims)
                + "</radii></ellipsoid>")
    if kind == "cylinder":
        return (f"<cylinder><radius>{dims[0]:.5g}</radius>"
                f"<length>{dims[1]:.5g}</length></cylinder>")
    if kind == "capsule":
        return (f"<capsule><radius>{dims[0]:.5g}</radius>"
                f"<length>{dims[1]:.5g}</length></capsule>")
    if kind == "box":
        return ("<box><size>" + " ".join(f"{d:.5g}" for d in dims)
                + "</size></box>")
    raise ValueError(kind)


def pose_xml(xyz, rpy=(0, 0, 0)):
    return ("<pose>" + " ".join(f"{v:.5f}" for v in (*xyz, *rpy))
            + "</pose>")


def visual_geom_xml(kind, dims):
    """Round visuals as low-polygon meshes (the renderer's own are several
    times the triangles); collision geometry stays primitive."""
    if kind == "capsule":
        return f"<mesh><uri>meshes/{lowpoly.capsule(OUT / 'meshes', *dims)}</uri></mesh>"
    if kind in ("sphere", "ellipsoid"):
        radii = dims * 3 if kind == "sphere" else dims
        return f"<mesh><uri>meshes/{lowpoly.ellipsoid(OUT / 'meshes', *radii)}</uri></mesh>"
    return geom_xml(kind, dims)


def visual(name, kind, dims, xyz, rgba, rpy=(0, 0, 0)):
    return (f'      <visual name="{name}_visual">\n'
            f"        {pose_xml(xyz, rpy)}\n"
            f"        <geometry>{visual_geom_xml(kind, dims)}</geometry>\n"
            f"        <material><diffuse>{' '.join(f'{c:.3g}' for c in rgba)}"
            f"</diffuse></material>\n"
            f"      </visual>\n")


def collision(name, kind, dims, xyz, modulus, mu, hint=None, rpy=(0, 0, 0),
              dissipation=4.0, note=None, point_stiffness=None):
    """Compliant hydroelastic; with `point_stiffness` (N/m) no hydroelastic
    representation instead: point contact against everything."""
    hint_xml = ("" if hint is None else
                f"          <drake:mesh_resolution_hint>{hint:.4g}"
                f"</drake:mesh_resolution_hint>\n")
    note_xml = "" if note is None else f"        <!-- {note} -->\n"
    kind_xml = (f"          <drake:compliant_hydroelastic/>\n"
                f"          <drake:hydroelastic_modulus>{modulus:.3g}"
                f"</drake:hydroelastic_modulus>\n" if point_stiffness is None else
                f"          <drake:point_contact_stiffness>{point_stiffness:.3g}"
                f"</drake:point_contact_stiffness>\n")
    return (f'      <collision name="{name}_collision">\n'
            f"{note_xml}"
            f"        {pose_xml(xyz, rpy)}\n"
            f"        <geometry>{geom_xml(kind, dims)}</geometry>\n"
            f"        <drake:proximity_properties>\n"
            f"{kind_xml}"
            f"{hint_xml}"
            f"          <drake:hunt_crossley_dissipation>{dissipation:.3g}"
            f"</drake:hunt_crossley_dissipation>\n"
            f"          <drake:relaxation_time>0.01</drake:relaxation_time>\n"
            f"          <drake:mu_dynamic>{mu:.3g}</drake:mu_dynamic>\n"
            f"          <drake:mu_static>{mu:.3g}</drake:mu_static>\n"
            f"        </drake:proximity_properties>\n"
            f"      </collision>\n")


def solid(kind, dims, density):
    """Spatial inertia about the part's centre, in the part's frame."""
    if kind == "sphere":
        return SpatialInertia.SolidSphereWithDensity(density, dims[0])
    if kind == "ellipsoid":
        return SpatialInertia.SolidEllipsoidWithDensity(density, *dims)
    if kind == "cylinder":
        return SpatialInertia.SolidCylinderWithDensity(density, dims[0],
                                                       dims[1], [0, 0, 1])
    if kind == "capsule":
        return SpatialInertia.SolidCapsuleWithDensity(density, dims[0],
                                                      dims[1], [0, 0, 1])
    if kind == "box":
        return SpatialInertia.SolidBoxWithDensity(density, *dims)
    raise ValueError(kind)


def composite(parts, mass):
    """parts: (kind, dims, xyz, rpy, relative density). Returns (mass, com,
    3x3 inertia about the com in the link frame) scaled to `mass`."""
    total = SpatialInertia.Zero()
    for kind, dims, xyz, rpy, rel in parts:
        X = RigidTransform(RollPitchYaw(rpy), xyz)
        M = solid(kind, dims, rel).ReExpress(X.rotation())
        total += M.Shift(-np.asarray(xyz, float))       # about link origin
    scale = mass / total.get_mass()
    com = total.get_com()
    I = total.Shift(com).CalcRotationalInertia().CopyToFullMatrix3() * scale
    assert np.all(np.linalg.eigvalsh(I) > 0)
    I[np.abs(I) < 1e-12] = 0.0
    com = np.where(np.abs(com) < 1e-9, 0.0, com)
    return mass, com, I


def box_assembly(boxes, mass, rgba, modulus, mu):
    """A body built from boxes [(name, size, xyz)], uniform density: its
    mass, CoM and inertia, and one visual and one compliant collision per box."""
    parts = [("box", d, xyz, (0, 0, 0), 1.0) for _, d, xyz in boxes]
    mass, com, I = composite(parts, mass)
    vis, col = "", ""
    for name, d, xyz in boxes:
        vis += visual(name, "box", d, xyz, rgba)
        col += collision(name, "box", d, xyz, modulus, mu)
    return mass, com, I, vis, col


def inertial_xml(mass, com, I, note):
    return (f"      <inertial>\n"
            f"        <!-- {note} -->\n"
            f"        {pose_xml(com)}\n"
            f"        <mass>{mass:.4g}</mass>\n"
            f"        <inertia>\n"
            f"          <ixx>{I[0, 0]:.5e}</ixx><ixy>{I[0, 1]:.5e}</ixy>"
            f"<ixz>{I[0, 2]:.5e}</ixz>\n"
            f"          <iyy>{I[1, 1]:.5e}</iyy><iyz>{I[1, 2]:.5e}</iyz>"
            f"<izz>{I[2, 2]:.5e}</izz>\n"
            f"        </inertia>\n"
            f"      </inertial>\n")


def frame_xml(link, frame, xyz, note):
    return (f"    <!-- {note} -->\n"
            f'    <frame name="{frame}" attached_to="{link}">\n'
            f'      <pose relative_to="{link}">'
            + " ".join(f"{v:.4f}" for v in xyz) + " 0 0 0</pose>\n"
            f"    </frame>\n")


def write(name, header, body, grasp_xyz, grasp_note, extra_frames=""):
    frames = frame_xml(name, "grasp", grasp_xyz, grasp_note) + extra_frames
    text = (f'<?xml version="1.0"?>\n<!--\n{header.rstrip()}\n\n'
            f"  Frame \"grasp\" (axes as the link's): the recommended TCP point."
            f"\n  GENERATED by models/objects/tools/generate_objects.py.\n-->\n"
            f'<sdf version="1.9">\n  <model name="{name}">\n'
            f'    <link name="{name}">\n{body}    </link>\n{frames}'
            f"  </model>\n</sdf>\n")
    (OUT / f"{name}.sdf").write_text(text)
    print(f"wrote {OUT / f'{name}.sdf'}")


# ---------------------------------------------------------------------------
def banana():
    # Axis on an arc of radius R in the xy-plane (the banana lies on its
    # side), symmetric about the x axis; the middle of the arc is at the
    # origin with its tangent along y, the ends curve towards -x.
    R, half_angle, n = 0.12, 0.667, 5
    radii = [0.0105, 0.0150, 0.0175, 0.0150, 0.0105]
    # Visual: capsules. Collision: one ellipsoid per segment (radius r
    # across, chord / 2 + 0.8 r along, overlapping its neighbours). A coarse
    # ellipsoid mesh (8 or 32 tets) has a vertex at its lowest point: 4
    # contact faces on the table, where a capsule lying on its side makes a
    # 12-face strip. The banana rests on a wide tripod: both thin ends and
    # the middle segment; the collision ellipsoids of segments 1 and 3 have
    # their bottoms 4 mm above the table (top and width as drawn), because
    # a geometry whose bounding box grazes the table costs a hydroelastic
    # query every step even when it does not touch.
    lift = [0.0, 0.004, 0.0, 0.004, 0.0]
    hints = [0.05, 0.03, 0.03, 0.03, 0.05]
    yellow, brown, dark = (0.96, 0.82, 0.16, 1), (0.42, 0.27, 0.10, 1), \
        (0.20, 0.13, 0.06, 1)
    step = 2 * half_angle / n
    chord = 2 * R * math.sin(step / 2)

    def arc(phi, rr=R):
        return np.array([rr * math.cos(phi) - R, rr * math.sin(phi)])

    parts, vis, col = [], "", ""
    for i in range(n):
        phi = -half_angle + (i + 0.5) * step
        c = arc(phi, R * math.cos(step / 2))            # chord midpoint
        r = radii[i]
        xyz = (c[0], c[1], r)
        # capsule axis (+z of the shape) along the arc tangent at phi
        rpy = tuple(RollPitchYaw(
            RollPitchYaw(0, 0, phi).ToRotationMatrix()
            @ RollPitchYaw(-math.pi / 2, 0, 0).ToRotationMatrix()).vector())
        parts.append(("capsule", (r, chord), xyz, rpy, 1.0))
        vis += visual(f"seg{i}", "capsule", (r, chord), xyz, yellow, rpy)
        # local y of the segment frame is world -z: shrink only vertically
        col += collision(f"seg{i}", "ellipsoid",
                         (r, r - lift[i] / 2, chord / 2 + 0.8 * r),
                         (xyz[0], xyz[1], r + lift[i] / 2), 3.0e6, 0.7,
                         hints[i], rpy,
                         note=f"{8 if hints[i] > 0.04 else 32} tets"
                         + (f"; bottom {lift[i] * 1000:.0f} mm above the "
                            "table" if lift[i] else ""))
    # brown tips (visual only): the stem at +y, a dark blossom end at -y
    for sign, label in ((+1, "stem"), (-1, "blossom")):
        phi = sign * half_angle
        p = arc(phi)
        t = np.array([-math.sin(phi), math.cos(phi)]) * sign   # outward
        r_end = radii[0 if sign < 0 else -1]
        if label == "stem":
            L = 0.022
            c = p + t * (0.5 * L)
            rpy = tuple(RollPitchYaw(
                RollPitchYaw(0, 0, phi).ToRotationMatrix()
                @ RollPitchYaw(-math.pi / 2, 0, 0).ToRotationMatrix())
                .vector())
            vis += visual("stem", "cylinder", (0.0048, L),
                          (c[0], c[1], r_end), brown, rpy)
            c2 = p + t * L
            vis += visual("stem_end", "sphere", (0.0058,),
                          (c2[0], c2[1], r_end), dark)
        else:
            c = p + t * (r_end - 0.004)
            vis += visual("blossom", "sphere", (0.0068,),
                          (c[0], c[1], r_end), dark)
    # a few brown freckles so it does not read as a yellow pipe
    for k, (phi, rr) in enumerate(((-0.30, 0.006), (0.12, 0.005),
                                    (0.38, 0.0045))):
        j = min(n - 1, int((phi + half_angle) / step))
        r = radii[j]
        p = arc(phi, R + 0.5 * r)
        vis += visual(f"freckle{k}", "sphere", (rr,), (p[0], p[1], 1.69 * r),
                      brown)
    mass, com, I = composite(parts, 0.12)
    mid = radii[n // 2]
    tip_to_tip = 2 * R * math.sin(half_angle) + 2 * radii[0]
    header = f"""\
  Banana: 120 g, {n} capsules along an arc (axis radius {R} m, {math.degrees(
        2 * half_angle):.0f} deg), lying on its
  side in the xy-plane: {2 * R * half_angle + 2 * radii[0]:.2f} m along the curve (+2 cm stem),
  {tip_to_tip:.3f} m tip to tip, {2 * mid:.3f} m thick in the middle, yellow with brown ends.
  Model frame (== link frame): on the table plane directly below the middle of
  the banana, the apex of the arc; +y runs along the banana there (stem end
  towards +y), the ends curve towards -x, +z up. Place it at z = 0 to rest it
  on the table. CoM at ({com[0]:.4f}, {com[1]:.4f}, {com[2]:.4f}).
  Grasp: across the middle segment (close the fingers along x), width
  {2 * mid:.3f} m; the middle's half-height is {mid:.4f} m, so target the TCP at
  z ~ {mid + 0.0025:.3f} (pads centred at ~{mid - 0.0025:.3f}).
  Contact: compliant, modulus 3e6, mu 0.7. Visuals are capsules; collision
  is one ellipsoid per segment: hint 0.03 (32 tets, octagonal cross-
  section) for the middle three, 0.05 (8 tets, diamond section) for the thin
  ends; a capsule lying on its side touches the table along a 12-face strip
  and costs ~1.5x per step. It rests on a tripod (both ends and the middle,
  sinking ~1 mm); the collision ellipsoids of segments 1 and 3 stop 4 mm
  above the table, so they do not graze it."""
    body = inertial_xml(mass, com, I, "uniform density over the capsules") \
        + vis + col
    write("banana", header, body, (0, 0, mid + 0.0025),
          "TCP target: middle segment, close the fingers along x")


# A compliant sphere at the tennis ball's radius and hint is tessellated by
# Drake as an octahedron refined twice, its vertices pushed out onto the
# sphere (tests/test_resting_objects.py checks this against Drake's mesh). The
# facet at the centre of each octant is an equilateral triangle, corners along
# (1,2,-1), (2,1,-1), (1,1,-2) in the (+x,+y,-z) octant; the poles are vertices.
_OCTANT_FACET_NORMAL = np.array([1.0, 1.0, -1.0]) / math.sqrt(3.0)
_OCTANT_FACET_DEPTH = float(_OCTANT_FACET_NORMAL @ (np.array([1.0, 2.0, -1.0]) / math.sqrt(6.0)))


def sphere_facet_down_rpy():
    """The collision pose's rotation that lays that octant facet flat on the
    table (its normal to -z)."""
    down = np.array([0.0, 0.0, -1.0])
    axis = np.cross(_OCTANT_FACET_NORMAL, down)
    angle = math.atan2(np.linalg.norm(axis), _OCTANT_FACET_NORMAL @ down)
    return tuple(RollPitchYaw(RotationMatrix(AngleAxis(angle, axis / np.linalg.norm(axis)))).vector())


def tennis_ball():
    r, ri, m = 0.0325, 0.0265, 0.058
    # hollow rubber shell (inner radius ri) under felt
    I = 0.4 * m * (r ** 5 - ri ** 5) / (r ** 3 - ri ** 3)
    green, seam = (0.80, 0.98, 0.10, 1), (0.97, 0.99, 0.90, 1)
    vis = visual("ball", "sphere", (r,), (0, 0, r), green)
    # two thin whitish "seam" bands (flattened ellipsoids, visual only)
    vis += visual("seam", "ellipsoid", (r * 1.02, r * 1.02, 0.0025),
                  (0, 0, r), seam, (1.2, 0.0, 0.4))
    col = collision("ball", "sphere", (r,), (0, 0, r), 3.0e6, 0.7, 0.02,
                    rpy=sphere_facet_down_rpy(),
                    note="hint 0.02: 128 tets / 128 facets, turned to rest on a facet")
    header = f"""\
  Tennis ball: {2 * r:.3f} m sphere, {m * 1000:.0f} g, fluorescent yellow-green with a
  whitish seam band; hollow-shell inertia (inner radius {ri} m).
  Model frame (== link frame): at the ball's lowest point (the table contact),
  +z up; the centre is at z = {r}. Place it at z = 0 to rest it on the table.
  Grasp: through the centre, width {2 * r:.3f} m; half-height {r} m, so target
  the TCP at z ~ {r + 0.005:.4f} (pads centred on the equator).
  Contact: compliant sphere, modulus 3e6, mu 0.7, hint 0.02 (128 tets, a
  128-facet polyhedron whose facets sit ~0.7 mm inside the visual sphere).
  With the lagged discrete approximation it rolls: launched at 0.3 m/s it
  travels ~0.65 m in 4 s (about 0.09 m/s^2 deceleration); a finer mesh (hint
  0.012, 512 tets) costs twice as much per step and rolls LESS far; SAP
  instead of lagged stops it within ~15 cm. A nudge sends it rolling.
  The collision sphere is turned so that a facet of that polyhedron, not a
  vertex, faces the table: on a vertex the ball balanced for ~2.5 s and then
  tipped over in a direction set by rounding (Drake's SIMD path), so the same
  seed gave other episodes on other CPUs. On the facet it lies still, the
  visual sphere {1000 * r * (1 - _OCTANT_FACET_DEPTH):.1f} mm into the table."""
    body = inertial_xml(m, (0, 0, r), np.eye(3) * I,
                        "hollow sphere: 2/5 m (r^5 - ri^5) / (r^3 - ri^3)") \
        + vis + col
    write("tennis_ball", header, body, (0, 0, r + 0.005),
          "TCP target: pads on the equator, close along any horizontal axis",
          frame_xml("tennis_ball", "center", (0, 0, r),
                    "the ball's centre (the link origin is on its surface "
                    "and travels round it as the ball rolls)"))


def teddy_bear():
    brown, tan, black = (0.55, 0.33, 0.15, 1), (0.84, 0.66, 0.44, 1), \
        (0.06, 0.04, 0.03, 1)
    E, mu, hint = 4.0e5, 0.9, 0.02
    # Sitting bear facing +x. It sits on a tripod: a stubby tail at the back
    # and two legs splayed forward (8-tet meshes, stiffer 2e6 "paw pads").
    # The body's collision ellipsoid is flattened below so that it stops
    # 6 mm above the table: an ellipsoid's lowest point is a single mesh
    # vertex (no support), and a geometry whose bounding box grazes the
    # table costs a hydroelastic query every step.
    yaw_leg = 0.35
    leg_dims = (0.017, 0.012, 0.012)
    legs = [(s, (0.024, s * 0.021, 0.012), s * yaw_leg) for s in (1, -1)]
    body = ("ellipsoid", (0.026, 0.030, 0.034), (0.0, 0.0, 0.0355))
    # collision body: same width and top, bottom 6 mm up (see above)
    body_col = ("ellipsoid", (0.026, 0.030, 0.03175), (0.0, 0.0, 0.03775))
    E_feet = 2.0e6
    head = ("sphere", (0.024,), (0.004, 0.0, 0.0925))
    tail = ("sphere", (0.009,), (-0.021, 0.0, 0.009))
    muzzle = ("ellipsoid", (0.011, 0.012, 0.009), (0.024, 0.0, 0.0865))
    arm_dims = (0.011, 0.010, 0.016)
    arms = [(s, (0.016, s * 0.021, 0.053)) for s in (1, -1)]
    ears = [(s, (-0.002, s * 0.018, 0.1125)) for s in (1, -1)]
    parts = [(k, d, p, (0, 0, 0), 1.0) for k, d, p in [body, head, tail,
                                                     muzzle]]
    parts += [("ellipsoid", leg_dims, p, (0, 0, y), 1.0) for _, p, y in legs]
    parts += [("ellipsoid", arm_dims, p, (0, 0, 0), 1.0) for _, p in arms]
    parts += [("sphere", (0.0095,), p, (0, 0, 0), 1.0) for _, p in ears]
    mass, com, I = composite(parts, 0.10)
    vis = visual("body", *body, brown)
    vis += visual("belly", "ellipsoid", (0.008, 0.018, 0.021),
                  (0.020, 0.0, 0.032), tan)
    vis += visual("head", *head, brown)
    vis += visual("muzzle", *muzzle, tan)
    vis += visual("nose", "sphere", (0.0045,), (0.0345, 0.0, 0.0905), black)
    vis += visual("tail", *tail, tan)
    for s, side in ((1, "l"), (-1, "r")):
        vis += visual(f"eye_{side}", "sphere", (0.0032,),
                      (0.0245, s * 0.0095, 0.1015), black)
        ear = ears[0 if s > 0 else 1][1]
        vis += visual(f"ear_{side}", "sphere", (0.0095,), ear, brown)
        vis += visual(f"ear_inner_{side}", "sphere", (0.0055,),
                      (ear[0] + 0.006, ear[1] + s * 0.0005, ear[2] - 0.0005),
                      tan)
        arm = arms[0 if s > 0 else 1][1]
        vis += visual(f"arm_{side}", "ellipsoid", arm_dims, arm, brown)
        _, leg, yaw = legs[0 if s > 0 else 1]
        vis += visual(f"leg_{side}", "ellipsoid", leg_dims, leg, brown,
                      (0, 0, yaw))
        tip = np.array(leg) + leg_dims[0] * np.array(
            [math.cos(yaw), math.sin(yaw), 0])
        vis += visual(f"paw_{side}", "ellipsoid", (0.002, 0.008, 0.008),
                      tuple(tip - [0.0005 * math.cos(yaw),
                                   0.0005 * math.sin(yaw), 0]), tan,
                      (0, 0, yaw))
    col = collision("body", *body_col, E, mu, 0.03,
                    note="32 tets; flattened below so it clears the table")
    col += collision("head", *head, E, mu, hint, note="32 tets")
    col += collision("tail", *tail, E_feet, mu, 0.02,
                     note="8 tets: the rear support")
    for s, side in ((1, "l"), (-1, "r")):
        arm = arms[0 if s > 0 else 1][1]
        col += collision(f"arm_{side}", "ellipsoid", arm_dims, arm, E, mu,
                         hint, note="32 tets")
        _, leg, yaw = legs[0 if s > 0 else 1]
        col += collision(f"leg_{side}", "ellipsoid", leg_dims, leg, E_feet,
                         mu, 0.05, rpy=(0, 0, yaw),
                         note="8 tets; front support")
    header = f"""\
  Teddy bear: 100 g, sitting, facing +x; spheres/ellipsoids for body, head,
  ears, arms, legs and a stubby tail (+ visual-only muzzle, nose, eyes,
  belly, paws). 0.122 m tall, 0.060 m wide across the body (0.062 across the
  arms, 0.067 across the splayed feet), brown.
  Model frame (== link frame): on the table plane under the body's centre, +x
  = the bear's front, +z up. Place it at z = 0: it sits on its tail and its
  two legs (sinking ~1.3 mm). CoM at ({com[0]:.4f}, {com[1]:.4f}, {com[2]:.4f}).
  Grasp (top-down): by the HEAD, closing along y: width 0.048 m, TCP at
  z ~ 0.0975 (pads on the head's equator at z 0.0925; the 30 N squeeze
  compresses it to ~0.032 m). The body (0.060 m wide, half-height 0.036)
  cannot be reached from above: with the TCP at the body the Panda's palm
  (0.045 m above the TCP) runs into the head; only a side approach could.
  Contact: soft compliant hydroelastic (modulus 4e5, mu 0.9) on body, head
  and arms (hints 0.02-0.03, 32 tets each); tail and legs are the stiffer
  (2e6) 8-tet supports; ears are visual only."""
    body_xml = inertial_xml(mass, com, I, "uniform stuffing over the parts") \
        + vis + col
    write("teddy_bear", header, body_xml,
          (head[2][0], 0.0, head[2][2] + 0.005),
          "TCP target: the head's equator, close the fingers along y")


def chess_piece():
    dark, ring = (0.12, 0.08, 0.06, 1), (0.22, 0.14, 0.09, 1)
    # soft base (a stiffer one chatters: 20 g on a flat compliant face at
    # dt = 4 ms), hard wood where the fingers squeeze
    E, E_grip, mu = 7.0e5, 5.0e6, 0.6
    vparts = [
        ("base", "cylinder", (0.0140, 0.0045), (0, 0, 0.00225)),
        ("base_ring", "cylinder", (0.0125, 0.0030), (0, 0, 0.0060)),
        ("stem0", "cylinder", (0.0105, 0.0060), (0, 0, 0.0105)),
        ("stem1", "cylinder", (0.0093, 0.0060), (0, 0, 0.0165)),
        ("stem2", "cylinder", (0.0082, 0.0060), (0, 0, 0.0225)),
        ("neck", "cylinder", (0.0072, 0.0040), (0, 0, 0.0275)),
        ("collar", "cylinder", (0.0095, 0.0025), (0, 0, 0.0305)),
        ("head", "sphere", (0.0110,), (0, 0, 0.0390)),
    ]
    # a weighted base (felt-bottomed pawns have a lead slug): density x3
    parts = [(k, d, p, (0, 0, 0), 3.0 if n.startswith("base") else 1.0)
             for n, k, d, p in vparts]
    mass, com, I = composite(parts, 0.020)
    vis = ""
    for n, k, d, p in vparts:
        vis += visual(n, k, d, p, ring if n in ("base_ring", "collar")
                      else dark)
    col = collision("base", "cylinder", (0.0140, 0.0075), (0, 0, 0.00375),
                    E, mu, 0.1, note="hint 0.1: triangular prism, 27 tets "
                                     "(0.02: pentagon, 45 tets, 30 faces)")
    col += collision("stem", "cylinder", (0.0090, 0.0245),
                     (0, 0, 0.0075 + 0.01225), E_grip, mu, 0.01,
                     note="hint 0.01: ~9-gon prism")
    col += collision("head", "sphere", (0.0110,), (0, 0, 0.0390), E_grip,
                     mu, 0.015, note="hint 0.015: 32 tets")
    header = f"""\
  Chess pawn: 20 g (weighted base), 0.050 m tall, dark wood. Base radius
  0.014 m, tapered stem 0.0105 -> 0.0072 m, collar 0.0095 m, head sphere
  radius 0.011 m centred at z = 0.039.
  Model frame (== link frame): at the centre of the base's bottom face, +z up.
  Place it at z = 0 to stand it on the table. CoM at z = {com[2]:.4f}.
  Grasp: the head is the widest part above the base, so pinch the head across
  its equator: width 0.022 m, at z = 0.039: TCP at z ~ 0.044 (pads centred
  on the equator, fingertips at ~0.027, clear of the base). A stem grasp
  only works in a ~1 mm window (the 24 mm pads must miss both the head and
  the base): avoid it. Half-height of the piece: 0.025 m.
  Contact: compliant, mu 0.6. Base cylinder with modulus 7e5 (a stiffer
  base, 2e6 and up, makes the 20 g pawn chatter on its flat face at dt =
  4 ms) and hint 0.1: the coarsest mesh, a triangular prism inscribed in the
  disk, so the pawn tips over past ~24 deg towards a side of the triangle
  (42 deg towards a corner). Hint 0.02 (a pentagon, ~36 deg) costs ~0.06 ms
  more per step while it stands (30 contact faces instead of 18). Stem
  cylinder r 0.009 (hint 0.01) and head sphere (hint 0.015, 32 tets) are
  hard wood, 5e6. Only the base touches the table, so only its mesh costs
  time while the pawn stands; the 32-tet head keeps a grasp cheap (a
  128-tet head costs ~2.5x per step while held)."""
    body = inertial_xml(mass, com, I,
                        "uniform wood, base x3 density (weighted)") + vis + col
    write("chess_piece", header, body, (0, 0, 0.044),
          "TCP target: pads on the head's equator, close along any "
          "horizontal axis")


def bowl(name="bowl", n=24, why="", foot_stiffness=None):
    """`n` wall boxes; `name` the file stem, `why` a note on a variant;
    `foot_stiffness`: point-contact feet of this stiffness (N/m)."""
    # Wide enough for the 17 cm banana to lie flat on the floor.
    r_in, wall, height = 0.090, 0.006, 0.050
    foot_h, floor_t, r_feet, foot_r = 0.003, 0.006, 0.055, 0.005
    r_out = r_in + wall
    floor_z = foot_h + floor_t / 2
    floor_top = foot_h + floor_t
    cream, inside, band = (0.97, 0.92, 0.78, 1), (0.99, 0.97, 0.91, 1), \
        (0.80, 0.36, 0.22, 1)
    E, mu = 5.0e6, 0.8
    # The chord at r_out (with 0.6 mm of overlap); a coarse polygon needs its
    # full outer side, or its corners would open a slit between neighbours.
    seg = max(2 * r_out * math.sin(math.pi / n) + 0.0006,
              2 * r_out * math.tan(math.pi / n))
    wall_h = height - floor_top
    zc = floor_top + wall_h / 2
    parts = [("cylinder", (r_out, floor_t), (0, 0, floor_z), (0, 0, 0), 1.0),
             ("cylinder", (r_feet + 0.003, foot_h), (0, 0, foot_h / 2),
              (0, 0, 0), 1.0)]
    vis = visual("floor", "cylinder", (r_out, floor_t), (0, 0, floor_z),
                 cream)
    vis += visual("floor_inside", "cylinder", (r_in - 0.001, 0.0002),
                  (0, 0, floor_top + 0.0001), inside)
    vis += visual("foot_ring", "cylinder", (r_feet + 0.003, foot_h),
                  (0, 0, foot_h / 2), band)
    col = collision("floor", "cylinder", (r_out, floor_t), (0, 0, floor_z),
                    E, mu, 0.1,
                    note="hint 0.1 (as the plate): octagonal slab, apothem "
                         "0.070 m, 45 tets; clears the table by 3 mm")
    for k in range(3):
        a = 2 * math.pi * k / 3
        xyz = (r_feet * math.cos(a), r_feet * math.sin(a), foot_r)
        col += collision(f"foot{k}", "sphere", (foot_r,), xyz, E, mu,
                         None if foot_stiffness else 0.02,
                         note="hidden tripod foot (8-tet octahedron): only "
                              "the feet touch the table" if foot_stiffness is None else
                              "hidden tripod foot, point contact: one contact "
                              "point on the table", point_stiffness=foot_stiffness)
    for i in range(n):
        a = 2 * math.pi * i / n
        rc = r_in + wall / 2
        xyz = (rc * math.cos(a), rc * math.sin(a), zc)
        parts.append(("box", (wall, seg, wall_h), xyz, (0, 0, a), 1.0))
        vis += visual(f"wall{i:02d}", "box", (wall, seg, wall_h), xyz, cream,
                      (0, 0, a))
        rb = r_out + 0.0004
        vis += visual(f"band{i:02d}", "box", (0.001, seg + 0.0002, 0.008),
                      (rb * math.cos(a), rb * math.sin(a), height - 0.008),
                      band, (0, 0, a))
        col += collision(f"wall{i:02d}", "box", (wall, seg, wall_h), xyz, E,
                         mu, rpy=(0, 0, a))
    mass, com, I = composite(parts, 0.30)
    header = f"""\
  Bowl: 0.30 kg free body, cream with a terracotta band under the rim and a
  terracotta foot ring. Inner radius {r_in} m, outer {r_out:.3f} m, {height} m tall; a
  {floor_t * 1000:.0f} mm floor disk on a {foot_h * 1000:.0f} mm foot, and a wall of {n} boxes ({wall * 1000:.0f} mm thick)
  standing on the floor (inner floor surface at z = {floor_top:.3f}).
  Model frame (== link frame): at the centre of the bowl's bottom (the foot's
  lower face, on the table plane), +z up. Place it at z = 0 to set it on the
  table. CoM at z = {com[2]:.4f}.
  Drop point: above (0, 0), e.g. release an object's bottom 3 cm above the
  rim (z = {height + 0.03:.2f}); it lands on the floor and stays inside.
  Grasp: too wide (0.152 m) for the 0.08 m gripper; the only grasp is a
  pinch of the 6 mm wall with one finger inside (close radially, TCP at
  z ~ 0.045, frame "grasp"). With 30 N per finger that lifted it in the
  check (1.9 mm slip, 1.4 deg tilt), but the 0.3 kg hangs 0.073 m off the
  pinch: treat the bowl as a fixture rather than an object to carry.
  Contact: compliant, modulus 5e6, mu 0.8. It stands on three hidden
  spherical feet (r {foot_r}, at radius {r_feet}, under the visual foot ring): a
  flat compliant disk on the table makes ~40 contact faces and costs twice
  as much per step as three point-like feet. Floor cylinder hint 0.1 (as the
  plate); the wall boxes need no hint.{why}"""
    body = inertial_xml(mass, com, I, "uniform density, floor + foot + wall") \
        + vis + col
    write(name, header, body, (r_in + wall / 2, 0, 0.045),
          "TCP target for a rim pinch: close along x (radially), one "
          "finger inside")


# ---------------------------------------------------------------------------
# Sec. 5.3 capability scenarios
def peg():
    r, length = 0.010, 0.060
    E, mu = 5.0e6, 0.8
    parts = [("cylinder", (r, length), (0, 0, length / 2), (0, 0, 0), 1.0)]
    mass, com, I = composite(parts, 0.030)
    vis = visual("body", "cylinder", (r, length), (0, 0, length / 2), (0.93, 0.72, 0.20, 1))
    vis += visual("cap", "cylinder", (r + 0.0002, 0.004), (0, 0, length - 0.002),
                  (0.55, 0.25, 0.10, 1))
    col = collision("body", "cylinder", (r, length), (0, 0, length / 2), E, mu, 0.01,
                    note="hint 0.01: ~6-gon prism, a few dozen tets")
    header = f"""\
  Peg: 30 g wooden cylinder, radius {r} m, {length} m long, standing on end,
  amber with a brown cap so its top reads in both views.
  Model frame (== link frame): at the centre of the bottom face, +z along the
  axis. Place it at z = 0 to stand it on the table.
  Grasp: across the upper part, TCP at z ~ 0.050 (pads 1.5 cm below the top).
  Contact: compliant, modulus 5e6, mu 0.8."""
    body = inertial_xml(mass, com, I, "uniform wood") + vis + col
    write("peg", header, body, (0, 0, 0.050), "TCP target: close along any horizontal axis")


def peg_base():
    # A 9 cm square block with a 3.6 cm square hole, 3 cm deep: the 2 cm peg
    # has 8 mm of play per axis, a little more than the 5 mm a 1 cm step
    # can leave between the lattice and the hole's centre.
    side, height, hole, floor_t = 0.09, 0.04, 0.036, 0.010
    E, mu = 5.0e6, 0.8
    wall_h = height - floor_t
    zc = floor_t + wall_h / 2
    long_w = (side - hole) / 2
    boxes = [("floor", (side, side, floor_t), (0, 0, floor_t / 2))]
    for sgn in (1, -1):
        boxes.append((f"wall_y{'+' if sgn > 0 else '-'}", (side, long_w, wall_h),
                      (0, sgn * (hole + long_w) / 2, zc)))
        boxes.append((f"wall_x{'+' if sgn > 0 else '-'}", (long_w, hole, wall_h),
                      (sgn * (hole + long_w) / 2, 0, zc)))
    wood, hole_rgb = (0.42, 0.30, 0.20, 1), (0.12, 0.09, 0.07, 1)
    mass, com, I, vis, col = box_assembly(boxes, 0.60, wood, E, mu)
    vis += visual("hole_floor", "box", (hole - 0.001, hole - 0.001, 0.0004),
                  (0, 0, floor_t + 0.0002), hole_rgb)
    header = f"""\
  Peg base: 0.6 kg wooden block, {side} x {side} x {height} m, with a
  {hole} m square hole {wall_h} m deep in the middle (a dark floor at z = {floor_t}).
  Model frame (== link frame): at the centre of the bottom face, +z up.
  Place it at z = 0 to set it on the table.
  Insertion: the peg (r 0.01) stands on the hole floor with 8 mm of play per
  axis; inserted to full depth its bottom is {wall_h} m below the top face.
  Contact: compliant boxes, modulus 5e6, mu 0.8; heavy so a peg that lands
  on the rim does not shove it."""
    body = inertial_xml(mass, com, I, "uniform wood, floor + four walls") + vis + col
    write("peg_base", header, body, (0, 0, floor_t + 0.05),
          "TCP when a held peg's bottom touches the hole floor (peg grasp at 0.05)")


def small_block():
    a = 0.03
    mass, com, I, vis, col = box_assembly([("cube", (a, a, a), (0, 0, a / 2))], 0.025,
                                          (0.85, 0.05, 0.05, 1), 2.0e6, 0.9)
    header = f"""\
  Small red block: a {a} m cube, 25 g, small enough to hide under a cup.
  Model frame (== link frame): at the centre of the bottom face, +z up.
  Place it at z = 0 to rest it on the table.
  Grasp: at its centre, TCP at z ~ {a / 2 + 0.005:.3f}.
  Contact: compliant box, modulus 2e6, mu 0.9 (as the 4 cm block)."""
    body = inertial_xml(mass, com, I, "solid cube") + vis + col
    write("small_block", header, body, (0, 0, a / 2 + 0.005), "TCP target: close along x or y")


def cup():
    # Upside down: open at the bottom, so it can cover the 3 cm block
    # (half-diagonal 2.12 cm < the 2.25 cm inner apothem of the wall). Its
    # upper part, where the fingers close, is solid: 30 N pads squeeze
    # through a 3 mm compliant wall and stay stuck in it. Narrow enough
    # (5.1 cm) for the 8 cm gripper to take it with 1 cm of lattice error
    # along the closing axis and 4 mm to spare.
    n, r_in, wall, height, solid_h = 8, 0.0225, 0.003, 0.060, 0.024
    E, mu = 5.0e6, 0.9
    r_out = r_in + wall
    r_mid = r_in + wall / 2
    seg = 2 * r_out * math.tan(math.pi / n)
    wall_h = height - solid_h
    clay = (0.80, 0.40, 0.22, 1)
    solid_z = height - solid_h / 2
    parts = [("cylinder", (r_out, solid_h), (0, 0, solid_z), (0, 0, 0), 1.0)]
    col = collision("top", "cylinder", (r_out, solid_h), (0, 0, solid_z), E, mu, 0.01,
                    note="hint 0.01: a ~16-gon prism; only the fingers touch it")
    for i in range(n):
        a = 2 * math.pi * i / n
        xyz = (r_mid * math.cos(a), r_mid * math.sin(a), wall_h / 2)
        parts.append(("box", (wall, seg, wall_h), xyz, (0, 0, a), 1.0))
        col += collision(f"wall{i}", "box", (wall, seg, wall_h), xyz, E, mu, rpy=(0, 0, a))
    mass, com, I = composite(parts, 0.040)
    # Seen from outside the cup is a closed cylinder; nobody sees inside.
    vis = visual("body", "cylinder", (r_out, height), (0, 0, height / 2), clay)
    vis += visual("band", "cylinder", (r_out + 0.0004, 0.006), (0, 0, height - 0.012),
                  (0.95, 0.90, 0.80, 1))
    header = f"""\
  Cup, upside down: 40 g, {height} m tall, radius {r_out} m, terracotta with a
  cream band; open at the bottom. The lower {wall_h} m is an octagonal wall ({n}
  boxes, {wall * 1000:.0f} mm thick, inner apothem {r_in} m) that can cover a 3 cm block;
  the upper {solid_h} m is solid.
  Model frame (== link frame): at the centre of the open rim, on the table
  plane, +z up. Place it at z = 0 to stand it on the table (or over an object).
  Grasp: the solid upper part, TCP at z ~ 0.050, close along any horizontal axis.
  Contact: compliant, modulus 5e6, mu 0.9; only the wall's rim touches the table."""
    body = inertial_xml(mass, com, I, "uniform clay, wall + solid top") + vis + col
    write("cup", header, body, (0, 0, 0.050), "TCP target: close along any horizontal axis")


def tray():
    # Long and shallow: three objects set down in a line along its length
    # (x) leave room for the open fingers, which spread along y.
    length, width, height, wall, floor_t = 0.30, 0.16, 0.040, 0.006, 0.006
    foot_r = 0.005
    E, mu = 5.0e6, 0.8
    wall_h = height - floor_t
    zc = floor_t + wall_h / 2
    floor_z = 2 * foot_r - 0.002 + floor_t / 2
    lift = floor_z - floor_t / 2            # the floor rides on hidden feet
    boxes = [("floor", (length, width, floor_t), (0, 0, floor_z))]
    for sgn in (1, -1):
        boxes.append((f"side{'+' if sgn > 0 else '-'}", (length, wall, wall_h),
                      (0, sgn * (width - wall) / 2, zc + lift)))
        boxes.append((f"end{'+' if sgn > 0 else '-'}", (wall, width - 2 * wall, wall_h),
                      (sgn * (length - wall) / 2, 0, zc + lift)))
    green, inside = (0.30, 0.55, 0.45, 1), (0.85, 0.90, 0.86, 1)
    mass, com, I, vis, col = box_assembly(boxes, 0.40, green, E, mu)
    vis += visual("floor_inside", "box", (length - 2 * wall - 0.002, width - 2 * wall - 0.002, 0.0004),
                  (0, 0, floor_z + floor_t / 2 + 0.0002), inside)
    for k, (x, y) in enumerate((a * (length / 2 - 0.03), b * (width / 2 - 0.03))
                               for a in (1, -1) for b in (1, -1)):
        col += collision(f"foot{k}", "sphere", (foot_r,), (x, y, foot_r), E, mu, 0.02,
                         note="hidden foot (8-tet octahedron): only the feet touch the table")
    surface = floor_z + floor_t / 2
    header = f"""\
  Tray: 0.4 kg, {length} x {width} m, {height + lift:.3f} m tall, green with a pale floor;
  {wall * 1000:.0f} mm walls, inner floor at z = {surface:.3f}, on four hidden feet.
  Model frame (== link frame): at the centre of the bottom, on the table
  plane, +z up; the long side along x. Place it at z = 0 to set it on the table.
  Put objects in along x: with 9 cm between them the open fingers (along y)
  clear the neighbours.
  Contact: compliant boxes, modulus 5e6, mu 0.8."""
    body = inertial_xml(mass, com, I, "uniform, floor + walls") + vis + col
    write("tray", header, body, (0, 0, surface + 0.05),
          "TCP for an object 5 cm tall set down at the centre")


# Letter strokes on a 4 cm square, as (u, v) segments with u to the reader's
# right and v up. On the block's top face u runs along +y and v along -x, so a
# block at yaw 0 reads upright from the agent view (which faces the robot).
LETTER_STROKES = {
    "s": [((-0.014, 0.017), (0.014, 0.017)), ((-0.014, 0.0), (-0.014, 0.017)),
          ((-0.014, 0.0), (0.014, 0.0)), ((0.014, -0.017), (0.014, 0.0)),
          ((-0.014, -0.017), (0.014, -0.017))],
    "h": [((-0.014, -0.017), (-0.014, 0.017)), ((0.014, -0.017), (0.014, 0.017)),
          ((-0.014, 0.0), (0.014, 0.0))],
    "o": [((-0.014, -0.017), (-0.014, 0.017)), ((0.014, -0.017), (0.014, 0.017)),
          ((-0.014, 0.017), (0.014, 0.017)), ((-0.014, -0.017), (0.014, -0.017))],
    "w": [((-0.014, -0.017), (-0.014, 0.017)), ((0.014, -0.017), (0.014, 0.017)),
          ((0.0, -0.017), (0.0, 0.006)), ((-0.014, -0.017), (0.014, -0.017))],
}


def letter_block(letter):
    # 5 cm: big enough to read from the agent view, small enough for the
    # 8 cm gripper with 1 cm of lattice error.
    a, t = 0.05, 0.006
    mass, com, I, vis, col = box_assembly([("cube", (a, a, a), (0, 0, a / 2))], 0.070,
                                          (0.93, 0.84, 0.62, 1), 2.0e6, 0.9)
    for k, ((u0, v0), (u1, v1)) in enumerate(LETTER_STROKES[letter]):
        du, dv = abs(u1 - u0) + t, abs(v1 - v0) + t
        centre = (-(v0 + v1) / 2, (u0 + u1) / 2, a + 0.0003)
        vis += visual(f"stroke{k}", "box", (dv, du, 0.0006), centre, (0.10, 0.16, 0.45, 1))
    header = f"""\
  Letter block "{letter.upper()}": a {a} m wooden cube, 70 g, with the letter drawn in
  dark blue strokes on its top face, upright when read from the agent view at
  yaw 0 (the letter's up is -x, its right +y).
  Model frame (== link frame): at the centre of the bottom face, +z up.
  Place it at z = 0 to rest it on the table.
  Grasp: at its centre, TCP at z ~ {a / 2 + 0.005:.3f}; faces every 90 degrees.
  Contact: compliant box, modulus 2e6, mu 0.9 (as the red block)."""
    body = inertial_xml(mass, com, I, "solid cube") + vis + col
    write(f"letter_{letter}", header, body, (0, 0, a / 2 + 0.005), "TCP target: close along x or y")


if __name__ == "__main__":
    banana()
    tennis_ball()
    teddy_bear()
    chess_piece()
    bowl()
    bowl("rig_bowl", 8, """
  This is the two-arm rig's bowl (tidy_the_table): the same bowl with an
  octagonal wall, 8 boxes instead of 24, and point-contact feet, each one
  contact point on the table (stiffness 2e4 N/m: 0.1 mm under 0.5 kg) instead
  of a compliant sphere's 4 hydroelastic faces, so that the rig's two bowls cost
  less to draw and to step; the inside is the same 0.09 m from the centre to
  every wall.""", foot_stiffness=2.0e4)
    peg()
    peg_base()
    small_block()
    cup()
    tray()
    for letter in LETTER_STROKES:
        letter_block(letter)
