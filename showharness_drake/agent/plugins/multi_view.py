"""Multi-View Guidance: which camera to steer by, and the wrist check. Off,
the harness sends the AgentView alone and no text mentions the wrist view
(the policy sends the wrist view only when a plugin says so)."""

from showharness_drake.agent.plugins.base import Plugin, Turn


class MultiViewGuidance(Plugin):
    name = "multi_view"
    needs_wrist_check = True
    sends_wrist_view = True

    def slots(self, turn: Turn) -> dict[str, str]:
        return {"view_guidance": self.text("guidance", turn, gripper_color=turn.gripper_color)}
