#!/usr/bin/env python3
"""Generates ../piper.sdf (AgileX Piper 6-DoF arm + parallel gripper, primitives).

The SDF file is the deliverable; this script keeps the link geometry, the
inertias derived from it and the joint parameters consistent. Run it with the
project venv:

    .venv/bin/python models/agilex/tools/generate_piper_sdf.py

Kinematics: the manufacturer's modified-DH table (piper_sdk, Craig
convention) and nothing else; published URDFs disagree with it and with each
other. Link i's frame is DH frame i, so joint i turns about +z of link i and
the SDK's joint angle q_i is theta_i - offset_i: the model's zero is the SDK's.
Geometry and masses are estimates (the arm is about 4.2 kg, the gripper
about 0.46 kg more).
"""

import math
import os
import sys
from pathlib import Path

from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(os.path.dirname(HERE), "piper.sdf")
MESHES = Path(os.path.dirname(HERE)) / "meshes"
sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(HERE)), "tools"))
from arm_sdf import (  # noqa: E402  (models/tools, shared with the Panda generator)
    DARK, PAD_DARK, PI, box, cyl, joint_xml, link_xml, model_end_with_self_filter, ring)

DEG = PI / 180
# Modified DH, row i = joint i: alpha_{i-1}, a_{i-1} (m), d_i (m), theta offset.
DH = [(0 * DEG, 0.0, 0.123, 0 * DEG),
      (-90 * DEG, 0.0, 0.0, -172.22 * DEG),
      (0 * DEG, 0.28503, 0.0, -102.78 * DEG),
      (90 * DEG, -0.02198, 0.25075, 0 * DEG),
      (-90 * DEG, 0.0, 0.0, 0 * DEG),
      (90 * DEG, 0.0, 0.091, 0 * DEG)]
# SDK joint limits (deg).
LIMITS_DEG = [(-150, 150), (0, 180), (-170, 0), (-100, 100), (-70, 70), (-120, 120)]
# Velocity limits (rad/s): about 180 deg/s for the shoulder and elbow, 225 deg/s
# for the wrist, as the Piper's spec sheet is quoted; not verified here.
VELOCITY = [3.14, 3.40, 3.14, 3.93, 3.93, 3.93]
# Effort limits (N m), estimates: j2 holds the stretched arm plus 1.5 kg payload
# (about 9 + 9 N m of gravity); the wrist joints are the small motors.
EFFORT = [40.0, 40.0, 40.0, 10.0, 10.0, 10.0]
DAMPING = [0.3, 0.3, 0.3, 0.1, 0.1, 0.1]     # N m s/rad
GEAR = 100.0
REFL_BIG, REFL_SMALL = 0.05, 0.01            # reflected rotor inertia, kg m^2

# Gripper (in the hand frame = flange frame, +z = approach, fingers along y).
HAND_Z = 0.075          # finger roots sit on the housing's face
FINGER_LEN = 0.060      # fingertips at 0.135 beyond the flange
FINGER_STROKE = 0.035   # each finger, 0 (pads touching) .. 35 mm
PAD_X, PAD_Y, PAD_Z = 0.020, 0.008, 0.026
PAD_Z0 = 0.032          # pad spans finger z [0.032, 0.058]
TCP_Z = HAND_Z + PAD_Z0 + PAD_Z / 2          # the pad centre: 0.120
FINGER_EFFORT = 50.0    # N; the station sets the grasp force limit itself

ARM_MASS = [1.00, 0.75, 1.00, 0.60, 0.40, 0.30, 0.15]   # links 0..6: 4.2 kg
HAND_MASS, FINGER_MASS = 0.40, 0.03


def dh_joint_pose(alpha, a, d, offset):
    """Joint i's frame in link i-1: RotX(alpha) TransX(a) TransZ(d) RotZ(offset)."""
    X = (RigidTransform(RotationMatrix.MakeXRotation(alpha))
         @ RigidTransform([a, 0.0, d]) @ RigidTransform(RotationMatrix.MakeZRotation(offset)))
    # Rounded: cos(90 deg) leaves 1e-17 residues that only clutter the file.
    return ([round(v, 12) + 0.0 for v in X.translation()],
            [round(v, 12) + 0.0 for v in RollPitchYaw(X.rotation()).vector()])


# ---------------------------------------------------------------------------
# link geometry, each in its own link frame (= DH frame i, z = joint i's axis).
X, Y, Z = [1, 0, 0], [0, 1, 0], [0, 0, 1]
R_SHOULDER, R_ARM, R_FORE, R_WRIST = 0.048, 0.034, 0.030, 0.030

LINKS = {}
# base: joint1 (z up) at the top of the column, joint2 0.123 above the foot.
LINKS["piper_link0"] = dict(mass=ARM_MASS[0], prims=[
    cyl([0, 0, 0], [0, 0, 0.065], 0.060),
    cyl([0, 0, 0], [0, 0, 0.008], 0.068, color=DARK, collide=False, inertial=False),
    ring([0, 0, 0.066], Z, 0.056, 0.008),
])
# link1: turntable column up to joint2 at its origin; joint2's axis is +y here.
LINKS["piper_link1"] = dict(mass=ARM_MASS[1], prims=[
    cyl([0, 0, -0.056], [0, 0, -0.010], 0.052),
    cyl([0, -0.050, 0], [0, 0.050, 0], R_SHOULDER),
    ring([0, 0.052, 0], Y, R_SHOULDER * 0.8, 0.006),
    ring([0, -0.052, 0], Y, R_SHOULDER * 0.8, 0.006),
])
# link2: upper arm to joint3 at (0.28503, 0, 0); joints 2, 3 about z. The
# real upper arm is bent: it leaves the shoulder 7.78 deg off the joint2-joint3
# line (180 - 172.22, joint 2's DH offset), away from the side the forearm
# folds onto, and turns back at the elbow. A straight cylinder on that line
# would pass through the forearm at the SDK's zero, the folded rest pose the
# arm takes (by 21 mm): the self-collision check would then block poses the
# real arm reaches.
BEND = -math.tan(math.radians(180.0 - 172.22))      # y per unit x, toward -y
LINKS["piper_link2"] = dict(mass=ARM_MASS[2], prims=[
    cyl([0.035, 0.035 * BEND, 0], [0.250, 0.250 * BEND, 0], R_ARM),
    cyl([0.250, 0.250 * BEND, 0], [0.28503, 0, 0], R_ARM),
    cyl([0.28503, 0, -0.040], [0.28503, 0, 0.040], 0.040),
    ring([0.28503, 0, 0.042], Z, 0.032, 0.006),
])
# link3: elbow, then the forearm's first part along -y toward joint4 at
# (-0.02198, -0.25075, 0) (joint4's axis is -y here).
LINKS["piper_link3"] = dict(mass=ARM_MASS[3], prims=[
    cyl([0, 0, -0.034], [0, 0, 0.034], 0.036),
    box([-0.050, -0.090, -0.028], [0.006, -0.020, 0.028]),
    ring([-0.02198, -0.093, 0], Y, R_FORE + 0.002, 0.008),
])
# link4: the rolling forearm (along z, ending at the wrist centre) and the
# joint5 housing at the origin (joint5's axis is +y here).
LINKS["piper_link4"] = dict(mass=ARM_MASS[4], prims=[
    cyl([0, 0, -0.155], [0, 0, -0.030], R_FORE),
    cyl([0, -0.034, 0], [0, 0.034, 0], R_WRIST),
])
# link5: wrist bend toward joint6 at (0, -0.091, 0) (joint6's axis is -y here).
LINKS["piper_link5"] = dict(mass=ARM_MASS[5], prims=[
    cyl([0, -0.030, 0], [0, -0.072, 0], 0.027),
    ring([0, -0.072, 0], Y, 0.028, 0.004),
])
# link6: the flange disc ending at the flange face (origin, +z outward).
LINKS["piper_link6"] = dict(mass=ARM_MASS[6], prims=[
    cyl([0, 0, -0.017], [0, 0, 0], 0.030, color=DARK),
])
# hand: gripper housing on the flange; fingers slide along +-y on its face.
LINKS["piper_hand"] = dict(mass=HAND_MASS, prims=[
    cyl([0, 0, 0], [0, 0, 0.012], 0.034, color=DARK),
    box([-0.026, -0.060, 0.012], [0.026, 0.060, HAND_Z]),
    box([-0.018, -0.062, HAND_Z - 0.006], [0.018, 0.062, HAND_Z], color=DARK,
        collide=False, inertial=False),                     # the finger rail
])


def finger_prims():
    """In the finger frame: origin on the housing face, +y away from the other
    finger, the pad's inner face at y = 0 (pads touch at q = 0)."""
    return [
        box([-0.010, PAD_Y, 0.0], [0.010, PAD_Y + 0.008, FINGER_LEN], color=DARK),
        box([-0.012, PAD_Y, 0.0], [0.012, PAD_Y + 0.016, 0.012], color=DARK),   # carriage
        box([-PAD_X / 2, 0.0, PAD_Z0], [PAD_X / 2, PAD_Y, PAD_Z0 + PAD_Z],
            color=PAD_DARK, name="pad"),
    ]


LINKS["piper_finger1"] = dict(mass=FINGER_MASS, prims=finger_prims())
LINKS["piper_finger2"] = dict(mass=FINGER_MASS, prims=finger_prims())


HEADER = f"""<?xml version="1.0"?>
<!--
  AgileX Piper 6-DoF arm + its two-finger parallel gripper, authored for the
  showharness project from the manufacturer's modified-DH table (piper_sdk,
  Craig convention) only; primitive / low-polygon geometry, estimated masses.

  GENERATED by models/agilex/tools/generate_piper_sdf.py; edit that script
  and re-run it rather than editing this file by hand.

  Kinematics: link i = DH frame i, joint i turns about +z of link i, and
  theta_i = q_i + offset_i, so q = 0 is the SDK's zero (no remapping of the
  joint angles read over CAN).
    alpha_(i-1) = 0, -90, 0, 90, -90, 90 deg
    a_(i-1)     = 0, 0, 285.03, -21.98, 0, 0 mm
    d_i         = 123, 0, 0, 250.75, 0, 91 mm
    offset_i    = 0, -172.22, -102.78, 0, 0, 0 deg
  piper_link6's origin is the flange (+z out of it); piper_hand is the
  gripper, welded to the flange with the same axes (+z = approach, fingers
  along +-y): the frame a wrist camera mounts on.
    piper_tcp = piper_hand + (0, 0, {TCP_Z:g}): between the pads, at their centre.
    fingertips at piper_hand z = {HAND_Z + FINGER_LEN:g} ({HAND_Z + FINGER_LEN - TCP_Z:g} below the TCP).
    piper_finger_joint1 moves piper_finger1 along +y of the hand,
    piper_finger_joint2 moves piper_finger2 along -y of the hand,
    both in [0, {FINGER_STROKE:g}] m, opening width = q1 + q2 (positive effort OPENS).

  piper_link0 is NOT welded here; the scenario welds piper::piper_link0.

  Limits (SDK): j1 +-150, j2 0..180, j3 -170..0, j4 +-100, j5 +-70,
  j6 +-120 deg. Velocity limits {VELOCITY} rad/s; effort limits
  {EFFORT} N m (estimates), fingers {FINGER_EFFORT:g} N: every
  joint has an actuator (8, in joint order), for the plant's PD control.
  Reflected rotor inertia I_refl = rotor_inertia * gear_ratio^2: {REFL_BIG} kg m^2
  (joints 1-3), {REFL_SMALL} kg m^2 (joints 4-6), fingers 0.05 kg.

  Contact: all links are in the self-ignoring collision filter group
  "piper_self". Only the finger pads carry hydroelastic properties (rigid
  boxes; every object is compliant); the rest falls back to point contact.
-->
<sdf version="1.9">
  <model name="piper">"""


def main():
    MESHES.mkdir(parents=True, exist_ok=True)
    parts = [HEADER, link_xml("piper_link0", LINKS["piper_link0"], None, MESHES)]
    for i in range(1, 7):
        parts.append(link_xml(f"piper_link{i}", LINKS[f"piper_link{i}"],
                              (f"piper_joint{i}", (0, 0, 0, 0, 0, 0)), MESHES))
    for i in range(1, 7):
        xyz, rpy = dh_joint_pose(*DH[i - 1])
        lo, hi = (v * DEG for v in LIMITS_DEG[i - 1])
        big = i <= 3
        parts.append(joint_xml(
            f"piper_joint{i}", f"piper_link{i - 1}", f"piper_link{i}", xyz, rpy, lo, hi,
            VELOCITY[i - 1], EFFORT[i - 1], DAMPING[i - 1],
            REFL_BIG if big else REFL_SMALL, GEAR))
    parts.append(link_xml("piper_hand", LINKS["piper_hand"],
                          ("piper_link6", (0, 0, 0, 0, 0, 0)), MESHES))
    parts.append(f"""    <joint name="piper_hand_joint" type="fixed">
      <parent>piper_link6</parent>
      <child>piper_hand</child>
    </joint>
    <!-- tool centre point: between the pads at their centre, +z = approach -->
    <frame name="piper_tcp" attached_to="piper_hand">
      <pose relative_to="piper_hand">0 0 {TCP_Z:.12g} 0 0 0</pose>
    </frame>""")
    # The second finger's frame is turned by pi about z so one geometry mirrors.
    for k, yaw, axis in ((1, 0.0, (0, 1, 0)), (2, PI, (0, -1, 0))):
        parts.append(link_xml(f"piper_finger{k}", LINKS[f"piper_finger{k}"],
                              (f"piper_finger_joint{k}", (0, 0, 0, 0, 0, 0)), MESHES))
        parts.append(joint_xml(
            f"piper_finger_joint{k}", "piper_hand", f"piper_finger{k}", (0, 0, HAND_Z),
            (0, 0, yaw), 0.0, FINGER_STROKE, 0.1, FINGER_EFFORT, 5.0, 0.05, 10.0,
            jtype="prismatic", axis=axis, expressed_in="piper_hand"))
    parts.append(model_end_with_self_filter(
        "piper_self", [f"piper_link{i}" for i in range(7)]
        + ["piper_hand", "piper_finger1", "piper_finger2"], "arm + gripper"))
    with open(OUT, "w") as f:
        f.write("\n".join(parts))
    print("wrote", OUT)


if __name__ == "__main__":
    main()
