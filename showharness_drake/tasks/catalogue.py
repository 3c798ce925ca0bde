"""The objects and receptacles tasks are built from, with the geometry a
placement sampler, a success predicate and the oracle need.

Each entry names its model file in models/objects/. Frames: the block's is at
its centre; every other object's is at the centre of its lowest resting
point, so `bottom` is how far the frame sits above the table when it rests.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class ObjectInfo:
    name: str                               # model instance and body name
    description: str                        # how the instruction names it
    grasp_point: tuple[float, float, float]  # where the fingers close, object frame (m)
    bottom: float                           # frame origin above the object's bottom (m)
    top: float                              # frame origin below the object's top (m)
    footprint: float                        # radius it covers on the table (m)
    grasp_axis: str = "x"                   # object axis the fingers close along
    grasp_symmetry_deg: float = 90.0        # 0: round, any yaw grasps
    trait: str = ""                         # why the paper chose it

    @property
    def file(self) -> str:
        return f"package://showharness_models/objects/{self.name}.sdf"

    @property
    def body(self) -> str:
        return f"{self.name}::{self.name}"


@dataclasses.dataclass(frozen=True)
class ReceptacleInfo:
    name: str
    description: str
    surface: float      # support surface above the frame origin (m)
    rim: float          # rim height above the support surface (m)
    radius: float       # usable radius for a placed object's centre (m)
    footprint: float    # outer radius on the table (m)

    @property
    def file(self) -> str:
        return f"package://showharness_models/objects/{self.name}.sdf"

    @property
    def body(self) -> str:
        return f"{self.name}::{self.name}"


OBJECTS = {o.name: o for o in (
    ObjectInfo("block", "the red block", (0.0, 0.0, 0.0), bottom=0.02, top=0.02,
               footprint=0.03, trait="rigid"),
)}

RECEPTACLES = {r.name: r for r in (
    ReceptacleInfo("plate", "the plate", surface=0.012, rim=0.01, radius=0.075, footprint=0.095),
)}
