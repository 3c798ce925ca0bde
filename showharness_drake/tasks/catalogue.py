"""The objects and receptacles tasks are built from, with the geometry a
placement sampler, a success predicate and the oracle need.

Each entry names its model file in models/objects/. Geometry is given
about the object's centre (`centre`, in the object frame), because a rolling
ball's frame origin travels over its surface: the block's frame is at its
centre, every other object's on the table under it.
"""

from __future__ import annotations

import dataclasses


class _OneBodyModel:
    """A model file in models/objects/ whose single body shares the file's
    name; `name` is the model instance (several instances of one file, e.g.
    three cups, differ in `name` and share `model`)."""

    name: str
    model: str

    @property
    def file(self) -> str:
        return f"package://showharness_models/objects/{self.model or self.name}.sdf"

    @property
    def body(self) -> str:
        return f"{self.name}::{self.model or self.name}"

    def instance(self, name: str, description: str | None = None):
        """The same object under another model instance name."""
        return dataclasses.replace(self, name=name, model=self.model or self.name,
                                   description=description or self.description)


@dataclasses.dataclass(frozen=True)
class ObjectInfo(_OneBodyModel):
    name: str                               # model instance and body name
    description: str                        # how the instruction names it
    grasp_point: tuple[float, float, float]  # where the finger pads close, object frame (m)
    centre: tuple[float, float, float]      # object frame (m)
    half_height: float                      # centre to bottom (and top) resting upright (m)
    footprint: float                        # radius it covers on the table (m)
    grasp_axis: str = "x"                   # object axis the fingers close along
    grasp_symmetry_deg: float = 90.0        # 0: round, any yaw grasps
    trait: str = ""                         # why the paper chose it
    model: str = ""                         # model file stem, when it differs from name

    @property
    def top(self) -> float:
        """Height of its top above the frame origin, standing upright."""
        return self.centre[2] + self.half_height


@dataclasses.dataclass(frozen=True)
class ReceptacleInfo(_OneBodyModel):
    name: str
    description: str
    surface: float      # support surface above the frame origin (m)
    rim: float          # rim height above the support surface (m)
    radius: float       # usable radius for a placed object's centre (m)
    footprint: float    # outer radius on the table (m)
    rest_height: float = 0.0  # frame origin above the table when it rests (m)
    model: str = ""
    # A rectangular receptacle: half-lengths (x, y) of the usable floor for an
    # object's centre, in its own frame (replaces `radius`).
    half_extent: tuple[float, float] | None = None

    @property
    def top(self) -> float:
        return self.surface + self.rim


# Grasp points from the models' `grasp` frames, less the 5 mm the finger pads
# sit beyond the tool centre.
OBJECTS = {o.name: o for o in (
    ObjectInfo("block", "the red block", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.02,
               footprint=0.03, trait="rigid"),
    ObjectInfo("banana", "the banana", (0.0, 0.0, 0.015), (0.0, 0.0, 0.0175), 0.0175,
               footprint=0.09, grasp_axis="x", grasp_symmetry_deg=180.0, trait="irregular"),
    ObjectInfo("tennis_ball", "the tennis ball", (0.0, 0.0, 0.0325), (0.0, 0.0, 0.0325), 0.0325,
               footprint=0.035, grasp_symmetry_deg=0.0, trait="rolls"),
    ObjectInfo("teddy_bear", "the teddy bear", (0.004, 0.0, 0.0925), (0.0, 0.0, 0.061), 0.061,
               footprint=0.045, grasp_axis="y", grasp_symmetry_deg=180.0, trait="soft"),
    ObjectInfo("carrot", "the carrot", (0.0, 0.0, 0.015), (0.0, 0.0, 0.014), 0.014,
               footprint=0.08, grasp_axis="y", grasp_symmetry_deg=180.0, trait="elongated"),
    ObjectInfo("chess_piece", "the chess piece", (0.0, 0.0, 0.039), (0.0, 0.0, 0.025), 0.025,
               footprint=0.02, grasp_symmetry_deg=0.0, trait="small, needs precision"),
    # Capability scenarios (Sec. 5.3).
    ObjectInfo("peg", "the peg", (0.0, 0.0, 0.045), (0.0, 0.0, 0.03), 0.03,
               footprint=0.015, grasp_symmetry_deg=0.0, trait="needs precision"),
    ObjectInfo("small_block", "the red block", (0.0, 0.0, 0.015), (0.0, 0.0, 0.015), 0.015,
               footprint=0.025, trait="hidden"),
    ObjectInfo("cup", "the cup", (0.0, 0.0, 0.045), (0.0, 0.0, 0.03), 0.03,
               footprint=0.03, grasp_symmetry_deg=0.0, trait="hides what is under it"),
    *(ObjectInfo(f"letter_{c}", f"the letter block {c.upper()}", (0.0, 0.0, 0.025),
                 (0.0, 0.0, 0.025), 0.025, footprint=0.036, trait="carries a letter")
      for c in "show"),
)}

RECEPTACLES = {r.name: r for r in (
    ReceptacleInfo("plate", "the plate", surface=0.012, rim=0.01, radius=0.075, footprint=0.095),
    ReceptacleInfo("bowl", "the bowl", surface=0.009, rim=0.041, radius=0.07, footprint=0.10),
    # Stacking: the blue block's top face is the support surface; "aligned"
    # means the red block's centre within 1.2 cm of the blue one's.
    ReceptacleInfo("blue_block", "the blue block", surface=0.02, rim=0.0, radius=0.012,
                   footprint=0.03, rest_height=0.02),
    # Peg insertion: the hole's floor is the support surface, 3 cm below the
    # top face; "inside" is the 8 mm of play around the hole's centre.
    ReceptacleInfo("tray", "the tray", surface=0.014, rim=0.034, radius=0.06, footprint=0.17,
                   half_extent=(0.134, 0.064)),
    ReceptacleInfo("peg_base", "the hole in the wooden base", surface=0.01, rim=0.03,
                   radius=0.008, footprint=0.064),
)}

# Sec. 5.4 scenarios (tasks/handle_grasp.py, tasks/xiangqi.py).
OBJECTS["mug"] = ObjectInfo(
    "mug", "the mug", (0.060, 0.0, 0.067), (0.0, 0.0, 0.04), 0.04, footprint=0.085,
    grasp_axis="y", grasp_symmetry_deg=180.0, trait="has a handle")
OBJECTS["xiangqi_cannon"] = ObjectInfo(
    "xiangqi_cannon", "the red cannon", (0.0, 0.0, 0.014), (0.0, 0.0, 0.014), 0.014, footprint=0.016,
    grasp_symmetry_deg=0.0, trait="a round piece set on a point")
RECEPTACLES["xiangqi_board"] = ReceptacleInfo(
    "xiangqi_board", "the xiangqi board", surface=0.0, rim=0.0, radius=0.0175, footprint=0.18)
