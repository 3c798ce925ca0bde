# franka_hardware.yaml against franky-sim, a simulated FR3 that speaks
# libfranka's network protocol on a loopback address. `showharness double
# franka` starts it and writes this file with frames for its cameras
# (docs/hardware_franka.md, "Rehearsal against franky-sim"):
#
#   showharness double franka
#   showharness run --scenario rehearsal/franka_hardware_franky_sim_rehearsal.yaml \
#                   --policy scripted --tokens MV_UP MV_FWD GRASP DONE --yes
#
# Differences from the real robot's file: the host, no real-time kernel, image
# folders for cameras, and longer time budgets (counted on franky-sim's own
# clock, which runs at 0.4-0.8x real time on 2 cores). franky-sim enforces
# no joint limits and raises no reflexes: the driver's own checks hold it.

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
    host: 127.0.0.1
    dynamics_factor: 0.1
    realtime: false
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

# Replayed images (PNG files in name order); the tests point these at their own.
camera_drivers:
  agentview: !ImageFolderCamera { folder: frames/agentview, fps: 10.0, loop: true }
  wrist: !ImageFolderCamera { folder: frames/wrist, fps: 10.0, loop: true }

decision:
  check_period: 0.02
  position_tolerance: 0.001
  rotation_tolerance_deg: 0.5
  speed_tolerance: 0.01
  # franky runs one hand command at a time, and franky-sim's hand creeps for a
  # while before it calls a command done: a gripper unit may start late.
  gripper_min_time: 1.0
  gripper_speed_tolerance: 0.002
  # franky-sim's motions and its hand are slower than the real arm's; the
  # episode runs at franky-sim's pace, so these count its time.
  move_time_budget: 4.0
  gripper_time_budget: 6.0
  max_steps: 50
