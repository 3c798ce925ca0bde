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
# The Piper's arm block of piper_sim.yaml (models/agilex/piper.arm.yaml).
- name: piper
  model_instance: piper
  preset: piper
  embodiment:
    # The box of piper_sim.yaml: the Piper's safety envelope
    # (models/agilex/piper.envelope.yaml) with this base weld, which a
    # hardware scenario may narrow but never widen; nearer the base than
    # x = 0.40 the gripper meets the base's column. The reach check (with the
    # arm's self-collision model, as in simulation) blocks the corners the
    # arm cannot take with the tool as it is.
    workspace:
      min: [0.40, -0.32, 0.0]
      max: [0.76, 0.32, 0.24]
  # The driver streams IK joint targets to the arm's own joint servos: no
  # simulated controller runs; these are the defaults the records name.
  controller: !CartesianImpedance {}
  gripper:
    force_limit: 40.0
  # piper_sdk over SocketCAN (`ip link set can0 up type can bitrate 1000000`).
  # The limits are the driver's own, whatever the policy asks.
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
