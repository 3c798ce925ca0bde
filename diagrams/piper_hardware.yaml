# One real AgileX Piper over CAN (docs/hardware_piper.md): the arm, tool
# frame, home, embodiment and cameras of piper_sim.yaml, with a driver per
# arm and per camera instead of the simulated plant and renderer. The arm's
# model and its base weld stay: the driver's IK and forward kinematics use
# the same control plant as the simulated Piper, so the base placement here
# must match the real mount (the 14 cm pedestal at the table's near edge).
# Nothing else of the scene is modelled; no privileged port exists.
#
#   showharness run --scenario diagrams/piper_hardware.yaml --policy scripted --tokens MV_UP MV_FWD --dry-run

directives:
- add_model:
    name: piper
    file: package://showharness_models/agilex/piper.sdf
- add_weld:
    parent: world
    child: piper::piper_link0
    X_PC:
      translation: [0.30, 0.0, 0.14]

arms:
- name: piper
  model_instance: piper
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
    # The box of piper_sim.yaml: the Piper's safety envelope
    # (models/agilex/piper.envelope.yaml) with this base weld, which a
    # hardware scenario may narrow but never widen; nearer the base than
    # x = 0.40 the gripper meets the base's column. The reach check (with the
    # arm's self-collision model, as in simulation) blocks the corners the
    # arm cannot take with the tool as it is.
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
  # piper_sdk over SocketCAN (`ip link set can0 up type can bitrate 1000000`).
  # No controller block: the driver streams IK joint targets to the arm's
  # own joint servos; the limits are the driver's own, whatever the policy asks.
  driver: !PiperCanDriver
    interface: socketcan
    channel: can0
    stream_rate: 200.0
    gripper_effort: 1.0
    limits:
      max_tool_speed: 0.10
      max_tool_rotation_speed_deg: 45.0
      max_setpoint_jump: 0.06
      max_setpoint_rotation_jump_deg: 30.0
      max_joint_speed_deg: 60.0
      joint_limit_margin_deg: 2.0
      state_timeout: 0.5

cameras:
# Where to mount the cameras so the units read as in simulation: the
# egocentric view behind and above the arm looking over it at the table (the
# reference view for forward/left/up), the wrist view beside the fingers.
- name: agentview
  width: 256
  height: 256
  focal: !FovDegrees { y: 55.0 }
  X_PB:
    base_frame: world
    translation: [0.12, 0.0, 1.00]
    rotation: !Rpy { deg: [-155.3, 0.0, -90.0] }
- name: wrist
  width: 256
  height: 256
  focal: !FovDegrees { y: 70.0 }
  X_PB:
    base_frame: piper::piper_hand
    translation: [0.065, 0.0, 0.075]
    rotation: !Rpy { deg: [19.8, 0.0, -90.0] }

reference_view: agentview

# Each camera's device, resized to the size above. The serial is your
# RealSense's (`rs-enumerate-devices -s`); the wrist camera a UVC device.
camera_drivers:
  agentview: !RealSenseCamera { serial: "000000000000", fps: 30 }
  wrist: !OpenCvCamera { device: 0 }

decision:
  check_period: 0.02
  position_tolerance: 0.001
  rotation_tolerance_deg: 0.5
  speed_tolerance: 0.01
  max_steps: 50
