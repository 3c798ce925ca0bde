# The two-arm AgileX rig on real Pipers (docs/hardware_piper.md): the arms,
# homes, embodiments and cameras of agilex_dual_sim.yaml with a driver per arm
# and per camera. `left` (+y) on can0, `right` (-y) on can1: one USB-CAN
# adapter per arm, each brought up and named with piper_sdk's
# can_muti_activate.sh (by USB port). The models and base welds stay for the
# drivers' IK and forward kinematics: they must match the real mounts.
#
#   showharness run --scenario diagrams/agilex_dual_hardware.yaml --policy scripted --tokens MV_UP --dry-run

directives:
- add_model:
    name: left_piper
    file: package://showharness_models/agilex/piper.sdf
- add_weld:
    parent: world
    child: left_piper::piper_link0
    X_PC:
      translation: [0.30, 0.22, 0.14]
- add_model:
    name: right_piper
    file: package://showharness_models/agilex/piper.sdf
- add_weld:
    parent: world
    child: right_piper::piper_link0
    X_PC:
      translation: [0.30, -0.22, 0.14]

arms:
- name: left
  model_instance: left_piper
  tcp_frame: piper_tcp
  arm_joints: [piper_joint1, piper_joint2, piper_joint3, piper_joint4, piper_joint5, piper_joint6]
  finger_joints: [piper_finger_joint1, piper_finger_joint2]
  # As on piper_sim.yaml: tool down, 14 cm ahead of the base, 4 cm above it.
  home: [0.0, 1.2158, -0.4017, 0.0, 0.8439, 0.0]
  # The shared view and this arm's wrist view.
  views: [agentview, left_wrist]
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
    # Its side of the table and the middle, as in agilex_dual_sim.yaml: at
    # most the Piper's safety envelope (models/agilex/piper.envelope.yaml)
    # with this base weld. The reach check blocks what the arm cannot take.
    workspace:
      min: [0.40, -0.06, 0.0]
      max: [0.76, 0.50, 0.24]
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
  driver: !PiperCanDriver
    interface: socketcan
    channel: can0
    stream_rate: 200.0
    gripper_effort: 1.0

- name: right
  model_instance: right_piper
  tcp_frame: piper_tcp
  arm_joints: [piper_joint1, piper_joint2, piper_joint3, piper_joint4, piper_joint5, piper_joint6]
  finger_joints: [piper_finger_joint1, piper_finger_joint2]
  # As on piper_sim.yaml: tool down, 14 cm ahead of the base, 4 cm above it.
  home: [0.0, 1.2158, -0.4017, 0.0, 0.8439, 0.0]
  # The shared view and this arm's wrist view.
  views: [agentview, right_wrist]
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
    # Its side of the table and the middle, as in agilex_dual_sim.yaml: at
    # most the Piper's safety envelope (models/agilex/piper.envelope.yaml)
    # with this base weld. The reach check blocks what the arm cannot take.
    workspace:
      min: [0.40, -0.50, 0.0]
      max: [0.76, 0.06, 0.24]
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
  driver: !PiperCanDriver
    interface: socketcan
    channel: can1
    stream_rate: 200.0
    gripper_effort: 1.0

cameras:
# Mounted as in simulation: the shared egocentric view behind and above the
# pair (the reference view for forward/left/up), one wrist view per arm.
- name: agentview
  width: 256
  height: 256
  focal: !FovDegrees { y: 45.0 }
  X_PB:
    base_frame: world
    translation: [0.05, 0.0, 1.30]
    rotation: !Rpy { deg: [-160.12, 0.0, -90.0] }
- name: left_wrist
  width: 256
  height: 256
  focal: !FovDegrees { y: 70.0 }
  X_PB:
    base_frame: left_piper::piper_hand
    translation: [0.065, 0.0, 0.075]
    rotation: !Rpy { deg: [19.8, 0.0, -90.0] }
- name: right_wrist
  width: 256
  height: 256
  focal: !FovDegrees { y: 70.0 }
  X_PB:
    base_frame: right_piper::piper_hand
    translation: [0.065, 0.0, 0.075]
    rotation: !Rpy { deg: [19.8, 0.0, -90.0] }

reference_view: agentview

# The RealSense's serial (`rs-enumerate-devices -s`); the wrist cameras as UVC
# devices (/dev/video<N>; check which is which with `v4l2-ctl --list-devices`).
camera_drivers:
  agentview: !RealSenseCamera { serial: "000000000000", fps: 30 }
  left_wrist: !OpenCvCamera { device: 0 }
  right_wrist: !OpenCvCamera { device: 2 }

decision:
  check_period: 0.02
  position_tolerance: 0.001
  rotation_tolerance_deg: 0.5
  speed_tolerance: 0.01
  max_steps: 50
