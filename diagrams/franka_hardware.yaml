# A real Franka Research 3 with a Franka Hand, through franky (libfranka's
# protocol), and two RealSense cameras: the same harness as franka_sim.yaml,
# with station ports bound to drivers instead of the simulated plant.
#
#   showharness run --scenario diagrams/franka_hardware.yaml --policy scripted \
#                   --tokens MV_UP MV_DOWN --dry-run
#
# Before a first run, edit (see docs/hardware.md):
# - arms[0].driver.host: the robot's FCI address (Desk > Settings > Network;
#   172.16.0.2 is Franka's default), reachable from this PC on a direct cable;
#   realtime: true wants a PREEMPT_RT kernel (false only for tests).
# - camera_drivers: each RealSense's serial (`rs-enumerate-devices -s`).
# - the base weld (add_weld X_PC): where the robot's base sits in the world
#   frame the workspace box below is written in (here: the world origin).
# - embodiment.workspace / table_floor: the box the tool may move in on your table.
# The robot is an FR3: its model (models/franka/fr3_arm_hand.sdf) carries the
# FR3 datasheet's joint limits, which the driver enforces with its own margin.

directives:
- add_model:
    name: fr3
    file: package://showharness_models/franka/fr3_arm_hand.sdf
- add_weld:
    parent: world
    child: fr3::panda_link0

# Nothing is simulated: no contact surface.
support_surface: null

arms:
# The Franka's arm block (models/franka/franka.arm.yaml) on the FR3 model,
# with this station's home, box and limits.
- name: franka
  model_instance: fr3
  preset: franka
  # A seed for the reach check's inverse kinematics (the run starts wherever the arm is).
  home: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
  embodiment:
    workspace:
      min: [0.30, -0.35, 0.05]
      max: [0.75, 0.35, 0.60]
    table_floor: 0.05
    max_tilt_deg: 60.0
  # The real arm runs its own controllers; this names the simulated one for
  # the records only.
  controller: !CartesianImpedance {}
  gripper:
    force_limit: 30.0       # N: the Franka Hand's grasp force
  driver: !FrankyDriver
    host: 172.16.0.2
    dynamics_factor: 0.1
    realtime: true
    gripper_speed: 0.05
    limits:
      max_tool_speed: 0.10
      max_tool_rotation_speed_deg: 45.0
      max_setpoint_jump: 0.06
      max_setpoint_rotation_jump_deg: 30.0
      joint_limit_margin_deg: 2.0
      state_timeout: 0.5

cameras:
- name: agentview
  width: 256
  height: 256
  focal: !FovDegrees { y: 55.0 }
- name: wrist
  width: 256
  height: 256
  focal: !FovDegrees { y: 70.0 }
reference_view: agentview

camera_drivers:
  agentview: !RealSenseCamera { serial: "000000000001" }
  wrist: !RealSenseCamera { serial: "000000000002" }

decision:
  check_period: 0.02
  position_tolerance: 0.001
  rotation_tolerance_deg: 0.5
  speed_tolerance: 0.01
  # The hand starts a few loops after the command: give it time before it counts as still.
  gripper_min_time: 0.4
  # Real time: a 4 cm unit at 0.1 m/s, a full gripper stroke at 0.05 m/s.
  move_time_budget: 2.0
  gripper_time_budget: 2.5
  max_steps: 50
