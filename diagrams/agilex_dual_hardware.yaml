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
# Each arm is the Piper's arm block (models/agilex/piper.arm.yaml) with its own
# name, model instance, views, box and driver, as on agilex_dual_sim.yaml.
- name: left
  model_instance: left_piper
  preset: piper
  # The shared view and this arm's wrist view.
  views: [agentview, left_wrist]
  embodiment:
    # Its side of the table and the middle, as in agilex_dual_sim.yaml: at
    # most the Piper's safety envelope (models/agilex/piper.envelope.yaml)
    # with this base weld. The reach check blocks what the arm cannot take.
    workspace:
      min: [0.40, -0.06, 0.0]
      max: [0.76, 0.50, 0.24]
  # The driver streams IK joint targets to the arm's own joint servos: no
  # simulated controller runs; these are the defaults the records name.
  controller: !CartesianImpedance {}
  gripper:
    force_limit: 40.0
  driver: !PiperCanDriver
    interface: socketcan
    channel: can0
    stream_rate: 200.0
    gripper_effort: 1.0

- name: right
  model_instance: right_piper
  preset: piper
  # The shared view and this arm's wrist view.
  views: [agentview, right_wrist]
  embodiment:
    # Its side of the table and the middle, as in agilex_dual_sim.yaml: at
    # most the Piper's safety envelope (models/agilex/piper.envelope.yaml)
    # with this base weld. The reach check blocks what the arm cannot take.
    workspace:
      min: [0.40, -0.50, 0.0]
      max: [0.76, 0.06, 0.24]
  # The driver streams IK joint targets to the arm's own joint servos: no
  # simulated controller runs; these are the defaults the records name.
  controller: !CartesianImpedance {}
  gripper:
    force_limit: 40.0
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
