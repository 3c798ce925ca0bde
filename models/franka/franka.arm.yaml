# The Franka's arm block (Panda or FR3 with the Franka Hand, whose joint and
# frame names are the same; showharness_drake/scenario_layers.py): a
# scenario's arm that names `preset: franka` gets all of this, and gives its
# own name, model instance, home, box and driver over it where they differ.
tcp_frame: panda_tcp
arm_joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5,
             panda_joint6, panda_joint7]
finger_joints: [panda_finger_joint1, panda_finger_joint2]
# Initial joint positions (rad), tool pointing down over the table; the
# posture the impedance controller's null-space term holds.
home: [0.0, -0.55, 0.0, -2.25, 0.0, 1.7, 0.785]
embodiment:
  name: franka
  # Columns: motion-frame directions of semantic forward, left, up, read off
  # the agent view (forward = toward the image bottom, left = image left).
  # The agent view faces the robot, so forward is +x and left is -y.
  semantic_to_motion:
  - [1.0, 0.0, 0.0]
  - [0.0, -1.0, 0.0]
  - [0.0, 0.0, 1.0]
  fine_step: 0.02
  coarse_step: 0.04
  rotation_step_deg: 15.0
  workspace:
    min: [0.25, -0.40, 0.0]
    max: [0.80, 0.40, 0.60]
  # Lowest tool-centre height: the fingertips reach 2 cm below it.
  table_floor: 0.02
  max_translation_per_step: 0.06
  max_rotation_per_step_deg: 30.0
  max_tilt_deg: 75.0
  gripper_open_width: 0.08
  gripper_closed_width: 0.0
  # MV_FWD+MV_LEFT style diagonals; the diagonal_moves condition turns them on.
  composite_moves: false
  # The Franka hand about panda_tcp: pad centres 5 mm past it, fingertips 2 cm.
  hand:
    pad_below_tcp: 0.005
    fingertip_below_tcp: 0.02
# Or !DiffIkJointPd { time_step: 0.005, joint_kp: [600, 600, 600, 600, 250, 150, 50],
#                     joint_kd: [50, 50, 50, 50, 15, 12, 5] }
controller: !CartesianImpedance
  translational_frequency: 22.0
  rotational_frequency: 22.0
  damping_ratio: 1.0
  nullspace_stiffness: 10.0
  nullspace_damping: 2.0
gripper:
  force_limit: 30.0
  kp: 800.0
  kd: 10.0
