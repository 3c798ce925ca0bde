# Simulated Franka Panda station for Show-Harness: a table, a 4 cm block and a
# plate, an agent-view camera facing the robot and a wrist camera on the hand.
# Loaded into showharness_drake.scenario.Scenario with yaml_load_typed.

directives:
- add_model:
    name: table
    file: package://showharness_models/objects/table.sdf
- add_weld:
    parent: world
    child: table::table_top
- add_model:
    name: panda
    file: package://showharness_models/franka/panda_arm_hand.sdf
- add_weld:
    parent: world
    child: panda::panda_link0
- add_model:
    name: block
    file: package://showharness_models/objects/block.sdf
    default_free_body_pose:
      block:
        translation: [0.55, 0.10, 0.0201]
- add_model:
    name: plate
    file: package://showharness_models/objects/plate.sdf
    default_free_body_pose:
      plate:
        translation: [0.55, -0.12, 0.0001]

# The table top's contact geometry: a half-space at the top's height (the
# table model itself has visuals only).
support_surface:
  height: 0.0
  friction: 0.7
  hunt_crossley_dissipation: 3.0

plant_config:
  # A third of the decision check period (20 ms). 8 ms and up, a block resting
  # on the plate (both compliant) chatters at ~3 cm/s and never counts as still.
  time_step: 0.006666666666666667
  contact_model: hydroelastic_with_fallback
  discrete_contact_approximation: lagged

arms:
# The Franka's arm block: models/franka/franka.arm.yaml.
- name: franka
  model_instance: panda
  preset: franka

cameras:
# Third-person view from in front of the robot, looking back at the workspace:
# the reference view for forward/left/up.
- name: agentview
  width: 256
  height: 256
  focal: !FovDegrees { y: 55.0 }
  clipping_near: 0.05
  clipping_far: 10.0
  X_PB:
    base_frame: world
    # Looking from (1.35, 0, 0.85) at (0.40, 0, 0.22).
    translation: [1.35, 0.0, 0.85]
    rotation: !Rpy { deg: [-123.55, 0.0, 90.0] }
  background: { rgba: [0.82, 0.86, 0.90, 1.0] }
# On the hand, beside the fingers, looking down past the fingertips.
- name: wrist
  width: 256
  height: 256
  focal: !FovDegrees { y: 70.0 }
  clipping_near: 0.01
  clipping_far: 5.0
  X_PB:
    base_frame: panda::panda_hand
    # 9 cm off the hand axis, looking at a point 25 cm down the approach axis.
    translation: [0.09, 0.0, 0.0]
    rotation: !Rpy { deg: [19.8, 0.0, -90.0] }
  background: { rgba: [0.82, 0.86, 0.90, 1.0] }

reference_view: agentview

# Which engine draws the cameras (station/renderers.py): vtk needs no display;
# gl needs an X display ($DISPLAY, or a private Xvfb it starts where Xvfb is
# installed) and takes half the time per frame; auto takes gl where it can,
# vtk elsewhere. Both use these lights.
renderer: auto

render_engine:
  default_clear_color: [0.82, 0.86, 0.90]
  lights:
  - { type: directional, frame: world, direction: [-0.5, 0.3, -1.0], intensity: 0.6 }
  - { type: directional, frame: world, direction: [0.3, -0.6, -0.4], intensity: 0.3 }
  - { type: directional, frame: camera, direction: [0.0, 0.0, 1.0], intensity: 0.7 }

decision:
  check_period: 0.02
  position_tolerance: 0.001
  rotation_tolerance_deg: 0.5
  speed_tolerance: 0.01
  max_steps: 50
