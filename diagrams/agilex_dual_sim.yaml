# Simulated two-arm AgileX rig: two Pipers, `left` and `right` (as the robot
# sees them: left is +y), side by side on pedestals at the table's near edge,
# 44 cm apart, facing the table; three cameras as on the paper's rig: one
# egocentric view shared by both arms and one wrist view per arm. Each arm has
# its own interpreter and R_E; the DecisionSystem takes one unit per arm.

directives:
- add_model:
    name: table
    file: package://showharness_models/objects/table.sdf
- add_weld:
    parent: world
    child: table::table_top
- add_model:
    name: left_pedestal
    file: package://showharness_models/agilex/pedestal.sdf
- add_weld:
    parent: world
    child: left_pedestal::pedestal
    X_PC:
      translation: [0.30, 0.22, 0.14]
- add_model:
    name: right_pedestal
    file: package://showharness_models/agilex/pedestal.sdf
- add_weld:
    parent: world
    child: right_pedestal::pedestal
    X_PC:
      translation: [0.30, -0.22, 0.14]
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
# Each arm is the Piper's arm block (models/agilex/piper.arm.yaml: tool down,
# 14 cm ahead of its base, 4 cm above it, as on piper_sim.yaml) with its own
# name, model instance, views and box.
- name: left
  model_instance: left_piper
  preset: piper
  # The shared view and this arm's wrist view.
  views: [agentview, left_wrist]
  embodiment:
    # Its side of the table and the middle, from x = 0.40 as on
    # piper_sim.yaml (nearer, the gripper meets the base's column); the reach
    # check blocks what the arm cannot take.
    workspace:
      min: [0.40, -0.06, 0.0]
      max: [0.76, 0.50, 0.24]

- name: right
  model_instance: right_piper
  preset: piper
  # The shared view and this arm's wrist view.
  views: [agentview, right_wrist]
  embodiment:
    # Its side of the table and the middle, from x = 0.40 as on
    # piper_sim.yaml (nearer, the gripper meets the base's column); the reach
    # check blocks what the arm cannot take.
    workspace:
      min: [0.40, -0.50, 0.0]
      max: [0.76, 0.06, 0.24]

cameras:
# Egocentric, shared by both arms: behind and above the pair, between them,
# looking over them at the table; the reference view for forward/left/up.
- name: agentview
  width: 256
  height: 256
  focal: !FovDegrees { y: 45.0 }
  clipping_near: 0.05
  clipping_far: 10.0
  X_PB:
    base_frame: world
    # Looking from (0.05, 0, 1.30), above and behind the pair, at (0.52, 0, 0.0):
    # steep enough to see over the arms' upper links to both sides.
    translation: [0.05, 0.0, 1.30]
    rotation: !Rpy { deg: [-160.12, 0.0, -90.0] }
  background: { rgba: [0.82, 0.86, 0.90, 1.0] }
# On the left gripper, beside the fingers, looking down past the fingertips.
- name: left_wrist
  width: 256
  height: 256
  focal: !FovDegrees { y: 70.0 }
  clipping_near: 0.01
  clipping_far: 5.0
  X_PB:
    base_frame: left_piper::piper_hand
    # 6.5 cm off the hand axis, just past the gripper housing.
    translation: [0.065, 0.0, 0.075]
    rotation: !Rpy { deg: [19.8, 0.0, -90.0] }
  background: { rgba: [0.82, 0.86, 0.90, 1.0] }

# On the right gripper, beside the fingers, looking down past the fingertips.
- name: right_wrist
  width: 256
  height: 256
  focal: !FovDegrees { y: 70.0 }
  clipping_near: 0.01
  clipping_far: 5.0
  X_PB:
    base_frame: right_piper::piper_hand
    # 6.5 cm off the hand axis, just past the gripper housing.
    translation: [0.065, 0.0, 0.075]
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
