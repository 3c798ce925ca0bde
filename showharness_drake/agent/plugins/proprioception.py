"""Proprioception: robot state as short text (height, step size, phase hints,
descend stall, contact, gripper)."""

import numpy as np

from showharness_drake.actions import Unit
from showharness_drake.agent.plugins.base import Plugin, Turn

HIGH_CM = 15.0          # above this, descending comes first
STALL_FRACTION = 0.5    # an MV_DOWN that achieved less than this is a stall
CONTACT_N = 5.0         # report contact above this force


class Proprioception(Plugin):
    name = "proprioception"

    def slots(self, turn: Turn) -> dict[str, str]:
        obs, spec = turn.observation, turn.embodiment
        height_cm = 100 * (obs.proprio.ee_pose.translation()[2] - turn.memory.table_height)
        fine, coarse = 100 * spec.fine_step, 100 * spec.coarse_step
        steps = (self.text("step_sizes_coarse", fine_cm=f"{fine:.0f}", coarse_cm=f"{coarse:.0f}")
                 if turn.coarse_steps else self.text("step_sizes_fine", fine_cm=f"{fine:.0f}"))
        width_cm = f"{100 * obs.proprio.gripper_width:.1f}"
        gripper = self.text("gripper_closed" if obs.proprio.gripper_closed else "gripper_open",
                            width_cm=width_cm)
        if obs.proprio.gripper_closed and obs.proprio.gripper_width > 0.005:
            hint = self.text("hint_holding")
        elif height_cm > HIGH_CM:
            hint = self.text("hint_descend", turn, high_cm=f"{HIGH_CM:.0f}")
        else:
            hint = ""
        stall = ""
        last = obs.history[-1] if obs.history else None
        if last and last.action.unit is Unit.MV_DOWN and last.result and last.moved:
            commanded = -last.result.commanded_translation[2]
            moved = -last.moved[2]
            if commanded > 0 and moved < STALL_FRACTION * commanded:
                stall = self.text("descend_stall", turn, moved_cm=f"{100 * max(moved, 0.0):.1f}",
                                  commanded_cm=f"{100 * commanded:.1f}")
        force = float(np.linalg.norm(obs.proprio.wrench[3:]))
        contact = self.text("contact", force_n=f"{force:.0f}") if force > CONTACT_N else ""
        return {"proprio": self.text("block", gap_cm=f"{height_cm:.1f}", step_sizes=steps,
                                     gripper=gripper, hint=hint, stall=stall, contact=contact)}
