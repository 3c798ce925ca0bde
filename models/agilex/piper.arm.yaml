# The AgileX Piper's arm block (showharness_drake/scenario_layers.py): a
# scenario's arm that names `preset: piper` gets all of this, and gives its
# own name, model instance (of agilex/piper.sdf), views, box and driver over
# it. The box is the one the tool-down Piper on its 14 cm pedestal is checked
# in, its safety envelope (piper.envelope.yaml) with the base at (0.30, 0, 0.14).
tcp_frame: piper_tcp
arm_joints: [piper_joint1, piper_joint2, piper_joint3, piper_joint4, piper_joint5, piper_joint6]
finger_joints: [piper_finger_joint1, piper_finger_joint2]
# Tool straight down, 14 cm ahead of the base and 4 cm above it (world
# (0.44, 0, 0.18), short of the task area so the view shows it), elbow up;
# IK-solved. The wrist (j5) is 22 deg from its limit here: tilting units
# have little room (see models/agilex/README.md).
home: [0.0, 1.2158, -0.4017, 0.0, 0.8439, 0.0]
embodiment:
  name: piper
  # Read off the egocentric view, which looks along +x: forward (toward the
  # image bottom) is -x, toward the arm; left (image left) is +y; up is +z.
  semantic_to_motion:
  - [-1.0, 0.0, 0.0]
  - [0.0, 1.0, 0.0]
  - [0.0, 0.0, 1.0]
  fine_step: 0.02
  coarse_step: 0.04
  rotation_step_deg: 15.0
  # The box the tool-down Piper reaches around the table's task area
  # (`showharness analyze` reaches every cell of it). Nearer the base than
  # x = 0.40 the gripper meets the base's column (self-collision); the
  # reach check blocks the corners the arm cannot take with the tool as
  # it is.
  workspace:
    min: [0.40, -0.32, 0.0]
    max: [0.76, 0.32, 0.24]
  # Lowest tool-centre height: the fingertips reach 15 mm below it.
  table_floor: 0.02
  max_translation_per_step: 0.06
  max_rotation_per_step_deg: 30.0
  max_tilt_deg: 45.0
  gripper_open_width: 0.07
  gripper_closed_width: 0.0
  composite_moves: false
  # Six joints: every unit's pose is checked by IK and blocked when the arm
  # cannot take it (rather than clipped by the controller).
  check_reach: true
  # The Piper gripper about piper_tcp: pad centres at it, fingertips 15 mm past.
  hand:
    pad_below_tcp: 0.0
    fingertip_below_tcp: 0.015
# Inverse kinematics once per unit, the joint targets ramped to the solution
# for the joints' position servos (the plant's PD actuators), gravity fed
# forward, as on the real arm.
controller: !IkJointTargets
  move_time: 0.15
  joint_kp: [300.0, 300.0, 300.0, 60.0, 60.0, 30.0]
  joint_kd: [12.0, 12.0, 12.0, 2.0, 2.0, 1.0]
  gravity_feedforward: true
gripper:
  force_limit: 30.0
  kp: 800.0
  kd: 10.0
