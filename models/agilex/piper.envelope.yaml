# The AgileX Piper's safety envelope (showharness_drake/safety_envelope.py):
# the widest box the tool-down Piper's tool centre may be given, in its base
# frame. It is the box diagrams/piper_sim.yaml and agilex_dual_sim.yaml are
# checked in (`showharness analyze` reaches every cell of it, with the arm's
# self-collision model): nearer the base than 0.10 m ahead of it the gripper
# meets the base's column; the floor is the table top under the 14 cm
# pedestal. Every Piper scenario, simulated or hardware, may only narrow it.
frame: piper_link0
workspace:
  min: [0.10, -0.32, -0.14]
  max: [0.46, 0.32, 0.10]
