# Simulated AgileX Piper station: the same table, block and plate as
# franka_sim.yaml, one Piper on a 14 cm pedestal at the table's near edge
# (why a pedestal: models/agilex/pedestal.sdf), an egocentric camera behind
# and above the arm looking over it at the table, and a wrist camera on the
# gripper. Loaded into showharness_drake.scenario.Scenario.

directives:
- add_model:
    name: table
    file: package://showharness_models/objects/table.sdf
- add_weld:
    parent: world
    child: table::table_top
- add_model:
    name: pedestal
    file: package://showharness_models/agilex/pedestal.sdf
- add_weld:
    parent: world
    child: pedestal::pedestal
    X_PC:
      translation: [0.30, 0.0, 0.14]
- add_model:
    name: piper
    file: package://showharness_models/agilex/piper.sdf
- add_weld:
    parent: world
    child: piper::piper_link0
    X_PC:
      translation: [0.30, 0.0, 0.14]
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
# The Piper's arm block (joints, tool frame, home, embodiment and its box,
# controller, gripper): models/agilex/piper.arm.yaml.
- name: piper
  model_instance: piper
  preset: piper

cameras:
# Egocentric: behind and above the arm, looking over it at the table; the
# reference view for forward/left/up.
- name: agentview
  width: 256
  height: 256
  focal: !FovDegrees { y: 55.0 }
  clipping_near: 0.05
  clipping_far: 10.0
  X_PB:
    base_frame: world
    # Looking from (0.12, 0, 1.00), above and behind the base, at (0.58, 0, 0.0):
    # steep enough to see over the arm's upper links.
    translation: [0.12, 0.0, 1.00]
    rotation: !Rpy { deg: [-155.3, 0.0, -90.0] }
  background: { rgba: [0.82, 0.86, 0.90, 1.0] }
# On the gripper, beside the fingers, looking down past the fingertips.
- name: wrist
  width: 256
  height: 256
  focal: !FovDegrees { y: 70.0 }
  clipping_near: 0.01
  clipping_far: 5.0
  X_PB:
    base_frame: piper::piper_hand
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
