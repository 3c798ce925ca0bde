#!/usr/bin/env python3
"""Generates ../panda_arm_hand.sdf (Franka Panda arm + hand, primitives only)
and ../fr3_arm_hand.sdf, the same arm with the Franka Research 3's joint
limits (the FR3 shares the Panda's kinematics and hand; its joint position
and velocity limits differ, from Franka's FR3 datasheet).

The SDF file is the deliverable; this script only exists so that the link
geometry, the inertias derived from it, and the joint parameters stay
consistent when somebody edits them.  Run it with the project venv:

    .venv/bin/python models/franka/tools/generate_panda_sdf.py

Kinematics: the public Franka Panda (== FR3) joint origins (modified DH,
Craig convention), every joint axis = +z of the child link frame.
Inertias: each link's mass (close to the published identified masses) is
spread uniformly over that link's collision primitives, so centres of mass
lie inside the geometry and the tensors are positive definite.
"""

import os
import sys
from pathlib import Path

HERE = os.path.dirname(os.path.abspath(__file__))
MESHES = Path(os.path.dirname(HERE)) / "meshes"
sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(HERE)), "tools"))
from arm_sdf import (  # noqa: E402  (models/tools, shared with the Piper generator)
    DARK, PAD_DARK, PI, box, cap, caps_on, cyl, joint_xml, link_xml, model_end_with_self_filter, ring, sph)

R_ARM = 0.06      # radius of the main link cylinders / joint housings.
R_WRIST = 0.055

# Reflected inertia I_refl = rotor_inertia * gear_ratio^2 (see comment in
# the SDF header).
GEAR = 100.0
REFL_BIG = 0.2      # kg m^2, joints 1-4
REFL_SMALL = 0.05   # kg m^2, joints 5-7
FINGER_GEAR = 10.0
REFL_FINGER = 0.05  # kg (prismatic), each finger

# Finger pad (on the inner face of each finger, in the finger frame whose
# origin is at hand z = 0.0584 and whose +y points away from the other
# finger's closing direction, i.e. inner face at y = 0 when q = 0).
PAD_X, PAD_Y, PAD_Z = 0.020, 0.008, 0.024
PAD_Z0 = 0.038                     # pad spans z in [0.038, 0.062]
FINGER_LEN = 0.062

# ---------------------------------------------------------------------------
# link geometry, each in its own link frame (= the frame of its inboard joint).

Z, Y, X = [0, 0, 1], [0, 1, 0], [1, 0, 0]

LINKS = {}

# link0: base.  joint1 at z = 0.333.
LINKS["panda_link0"] = dict(mass=2.9, prims=[
    cyl([0, 0, 0.0], [0, 0, 0.14], 0.075),
    box([-0.19, -0.06, 0.0], [-0.04, 0.06, 0.11]),          # cable socket block
    cyl([0, 0, 0.0], [0, 0, 0.012], 0.095, color=DARK, collide=False,
        inertial=False),                                    # dark foot plate
    ring([0, 0, 0.146], Z, 0.068, 0.014),                  # joint1 band
])

# link1: shoulder column, frame at the joint2 centre (z up, joint2 axis = +y).
LINKS["panda_link1"] = dict(mass=4.97, prims=[
    cyl([0, 0, -0.180], [0, 0, 0.0], R_ARM),
    sph([0, 0, 0], R_ARM, collide=False),
])

# link2: joint2 housing (axis +z) + lower half of the upper arm (along -y).
LINKS["panda_link2"] = dict(mass=0.65, prims=[
    cyl([0, 0, -0.065], [0, 0, 0.065], R_ARM),
    cyl([0, 0, 0], [0, -0.150, 0], R_ARM),
] + caps_on([0, 0, 0], Z, R_ARM, 0.13))

# link3: upper half of the upper arm (along -z back to joint2) + elbow.
#        joint4 at (0.0825, 0, 0), axis -y.
LINKS["panda_link3"] = dict(mass=3.23, prims=[
    cyl([0, 0, -0.166], [0, 0, 0.0], R_ARM),
    cap([0, 0, 0], [0.0825, 0, 0], R_ARM),
    ring([0, 0, -0.158], Z, R_ARM + 0.003, 0.014),          # joint3 band
])

# link4: joint4 housing (axis +z) + elbow bend back to the forearm axis
#        (x = -0.0825) pointing +y.  joint5 at (-0.0825, 0.384, 0).
LINKS["panda_link4"] = dict(mass=3.59, prims=[
    cyl([0, 0, -0.065], [0, 0, 0.065], R_ARM),
    cap([0, 0, 0], [-0.0825, 0.0, 0], R_WRIST),
    cap([-0.0825, 0, 0], [-0.0825, 0.115, 0], R_WRIST),
] + caps_on([0, 0, 0], Z, R_ARM, 0.13))

# link5: forearm, frame at the wrist (z along the forearm towards the wrist).
#        joint6 at origin, axis -y.
LINKS["panda_link5"] = dict(mass=1.23, prims=[
    cyl([0, 0, -0.270], [0, 0, -0.02], R_WRIST),
    cap([0, 0.03, -0.215], [0, 0.03, -0.07], 0.045),          # forearm fairing
    ring([0, 0, -0.262], Z, R_WRIST + 0.004, 0.014),        # joint5 band
])

# link6: wrist housing (axis +z) + arm to joint7 at (0.088, 0, 0), axis -y.
LINKS["panda_link6"] = dict(mass=1.67, prims=[
    cyl([0, 0, -0.06], [0, 0, 0.06], R_WRIST),
    cap([0, 0, 0], [0.088, 0, 0], 0.05),
    cyl([0.088, 0.05, 0], [0.088, -0.005, 0], 0.05),
] + caps_on([0, 0, 0], Z, R_WRIST, 0.12))

# link7: flange stack, z out of the flange, flange face at z = 0.107.
LINKS["panda_link7"] = dict(mass=0.74, prims=[
    cyl([0, 0, 0.012], [0, 0, 0.088], 0.048),
    box([0.0, -0.035, 0.02], [0.062, 0.035, 0.075]),         # pilot-button block
    ring([0, 0, 0.006], Z, 0.05, 0.012),                    # joint7 band
    cyl([0, 0, 0.088], [0, 0, 0.107], 0.040, color=DARK),    # flange
])

# hand: frame = flange rotated -pi/4 about z; fingers move along +-y.
LINKS["panda_hand"] = dict(mass=0.73, prims=[
    cyl([0, 0, 0.0], [0, 0, 0.010], 0.042, color=DARK),
    box([-0.028, -0.080, 0.010], [0.028, 0.080, 0.058]),
    cyl([-0.028, 0.080, 0.034], [0.028, 0.080, 0.034], 0.024),
    cyl([-0.028, -0.080, 0.034], [0.028, -0.080, 0.034], 0.024),
])


def finger_prims():
    return [
        # finger body, behind the pad; inner face of the body at y = 0.008.
        box([-0.010, 0.008, 0.0], [0.010, 0.022, FINGER_LEN], color=DARK),
        # finger root, wider, sits against the hand.
        box([-0.012, 0.010, 0.0], [0.012, 0.026, 0.014], color=DARK),
        # the pad, inner face at y = 0.
        box([-PAD_X / 2, 0.0, PAD_Z0], [PAD_X / 2, PAD_Y, PAD_Z0 + PAD_Z],
            color=PAD_DARK, name="pad"),
    ]


LINKS["panda_leftfinger"] = dict(mass=0.02, prims=finger_prims())
LINKS["panda_rightfinger"] = dict(mass=0.02, prims=finger_prims())

# ---------------------------------------------------------------------------
# joints: (name, parent, child, xyz, rpy, type, lower, upper, vel, effort,
#          damping, rotor_inertia, gear_ratio)
ARM_LIMITS = [(-2.8973, 2.8973), (-1.7628, 1.7628), (-2.8973, 2.8973),
              (-3.0718, -0.0698), (-2.8973, 2.8973), (-0.0175, 3.7525),
              (-2.8973, 2.8973)]
ARM_ORIGINS = [((0, 0, 0.333), (0, 0, 0)),
               ((0, 0, 0), (-PI / 2, 0, 0)),
               ((0, -0.316, 0), (PI / 2, 0, 0)),
               ((0.0825, 0, 0), (PI / 2, 0, 0)),
               ((-0.0825, 0.384, 0), (-PI / 2, 0, 0)),
               ((0, 0, 0), (PI / 2, 0, 0)),
               ((0.088, 0, 0), (PI / 2, 0, 0))]
ARM_VELOCITY = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]
ARM_DAMPING = [0.5, 0.5, 0.5, 0.5, 0.2, 0.2, 0.2]

# The FR3 (Franka Research 3) datasheet: joint position limits (rad) and
# joint velocity limits (rad/s). Element names stay panda_*, so scenarios,
# tasks and the hand description are shared between the two arms.
FR3_LIMITS = [(-2.7437, 2.7437), (-1.7837, 1.7837), (-2.9007, 2.9007),
              (-3.0421, -0.1518), (-2.8065, 2.8065), (0.5445, 4.5169),
              (-3.0159, 3.0159)]
FR3_VELOCITY = [2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26]

# file name, first header line, model name, joint limits, joint velocity limits
VARIANTS = [
    ("panda_arm_hand.sdf", "Franka Emika Panda arm + Franka Hand", "panda", ARM_LIMITS, ARM_VELOCITY),
    ("fr3_arm_hand.sdf", "Franka Research 3 (FR3) arm + Franka Hand", "fr3", FR3_LIMITS, FR3_VELOCITY),
]


HEADER = f"""<?xml version="1.0"?>
<!--
  TITLE, authored from scratch for the
  showharness project (primitives only, no meshes).

  GENERATED by models/franka/tools/generate_panda_sdf.py; edit that script
  and re-run it rather than editing this file by hand.

  Kinematics: public Panda/FR3 joint origins; each joint axis is +z of the
  child link frame (link frame == frame of its inboard joint).
    flange (panda_link8) = panda_link7 + (0, 0, 0.107)
    panda_hand          = flange rotated (0, 0, -pi/4); hand +z = approach.
    panda_tcp           = panda_hand + (0, 0, 0.1034) (between fingertips).
    panda_finger_joint1 moves panda_leftfinger  along +y of the hand,
    panda_finger_joint2 moves panda_rightfinger along -y of the hand,
    both in [0, 0.04] m, opening width = q1 + q2 (positive effort OPENS).

  panda_link0 is NOT welded here; the scenario welds panda::panda_link0.

  Dynamics choices (picked for a stable discrete plant at dt = 2..4 ms):
    * masses: near the published identified Panda masses; each link's mass
      is spread uniformly over its collision primitives to get the CoM and
      rotational inertia.
    * joint damping: 0.5 N m s/rad (joints 1-4), 0.2 (5-7), fingers 5 N s/m.
    * reflected rotor inertia I_refl = drake:rotor_inertia * gear_ratio^2:
        joints 1-4: {REFL_BIG} kg m^2  (rotor {REFL_BIG / GEAR ** 2:g}, ratio {GEAR:g})
        joints 5-7: {REFL_SMALL} kg m^2 (rotor {REFL_SMALL / GEAR ** 2:g}, ratio {GEAR:g})
        fingers:    {REFL_FINGER} kg       (rotor {REFL_FINGER / FINGER_GEAR ** 2:g}, ratio {FINGER_GEAR:g})
    * effort limits 87 / 12 N m, fingers 100 N: Drake creates one actuator
      per joint (9 in total, order = joint order below).

  Contact: all links are in the self-ignoring collision filter group
  "panda_self" (no arm/hand/finger self-contact, pad vs pad included).
  Only the finger pads carry hydroelastic properties (rigid boxes);
  every other arm geometry falls back to point contact.
-->
<sdf version="1.9">
  <model name="MODEL">"""


def write_variant(file_name, title, model, limits, velocities):
    parts = [HEADER.replace("TITLE", title, 1).replace('<model name="MODEL">', f'<model name="{model}">')]
    # links 0..7 with poses relative to their inboard joints.
    parts.append(link_xml("panda_link0", LINKS["panda_link0"], None, MESHES))
    for i in range(1, 8):
        parts.append(link_xml(f"panda_link{i}", LINKS[f"panda_link{i}"],
                              (f"panda_joint{i}", (0, 0, 0, 0, 0, 0)), MESHES))
    for i in range(1, 8):
        xyz, rpy = ARM_ORIGINS[i - 1]
        lo, hi = limits[i - 1]
        big = i <= 4
        parts.append(joint_xml(
            f"panda_joint{i}", f"panda_link{i - 1}", f"panda_link{i}",
            xyz, rpy, lo, hi, velocities[i - 1], 87 if big else 12,
            ARM_DAMPING[i - 1], REFL_BIG if big else REFL_SMALL, GEAR))
    parts.append("""    <!-- flange frame (panda_link8 in Franka's naming) -->
    <frame name="panda_link8" attached_to="panda_link7">
      <pose relative_to="panda_link7">0 0 0.107 0 0 0</pose>
    </frame>""")
    parts.append(link_xml("panda_hand", LINKS["panda_hand"],
                          ("panda_link8", (0, 0, 0, 0, 0, -PI / 4)), MESHES))
    parts.append("""    <joint name="panda_hand_joint" type="fixed">
      <parent>panda_link7</parent>
      <child>panda_hand</child>
    </joint>
    <!-- tool centre point: between the fingertips, +z = approach -->
    <frame name="panda_tcp" attached_to="panda_hand">
      <pose relative_to="panda_hand">0 0 0.1034 0 0 0</pose>
    </frame>""")
    # fingers: both finger frames sit at hand z = 0.0584 (q = 0); the right
    # finger frame is rotated by pi about z so the same geometry mirrors.
    parts.append(link_xml("panda_leftfinger", LINKS["panda_leftfinger"],
                          ("panda_finger_joint1", (0, 0, 0, 0, 0, 0)), MESHES))
    parts.append(link_xml("panda_rightfinger", LINKS["panda_rightfinger"],
                          ("panda_finger_joint2", (0, 0, 0, 0, 0, 0)), MESHES))
    parts.append(joint_xml(
        "panda_finger_joint1", "panda_hand", "panda_leftfinger",
        (0, 0, 0.0584), (0, 0, 0), 0.0, 0.04, 0.2, 100, 5.0, REFL_FINGER,
        FINGER_GEAR, jtype="prismatic", axis=(0, 1, 0),
        expressed_in="panda_hand"))
    parts.append(joint_xml(
        "panda_finger_joint2", "panda_hand", "panda_rightfinger",
        (0, 0, 0.0584), (0, 0, PI), 0.0, 0.04, 0.2, 100, 5.0, REFL_FINGER,
        FINGER_GEAR, jtype="prismatic", axis=(0, -1, 0),
        expressed_in="panda_hand"))
    parts.append(model_end_with_self_filter(
        "panda_self", [f"panda_link{i}" for i in range(8)]
        + ["panda_hand", "panda_leftfinger", "panda_rightfinger"], "arm + hand + fingers"))
    out = os.path.join(os.path.dirname(HERE), file_name)
    with open(out, "w") as f:
        f.write("\n".join(parts))
    print("wrote", out)


def main():
    for variant in VARIANTS:
        write_variant(*variant)


if __name__ == "__main__":
    main()
