"""Visual Prompt: a dedicated model call locates the stage's affordance as a
point, drawn as a ring on the image before the controller sees it."""

import cv2
import numpy as np

from showharness_drake.agent.plugins.base import Plugin, Turn
from showharness_drake.agent.prompting import prompt_text, render

MARK_RGB = (255, 0, 0)


class VisualPrompt(Plugin):
    name = "visual_prompt"

    def __init__(self, view: str = "agentview"):
        self.view = view

    def locator_prompt(self, task: str, target: str, affordance: str) -> str:
        return render(prompt_text("visual_prompt"), {
            "task": task, "target": target, "affordance": affordance, "view": self.view})

    @staticmethod
    def parse_point(answer: dict) -> tuple[float, float] | None:
        """(x, y) in 0..1000 image coordinates, or None when not visible."""
        point = answer.get("point") if isinstance(answer, dict) else None
        if point is None:
            return None
        if (not isinstance(point, (list, tuple)) or len(point) != 2
                or not all(isinstance(v, (int, float)) for v in point)):
            raise ValueError(f"'point' must be [x, y] in 0..1000, got {point!r}")
        x, y = (float(v) for v in point)
        if not (0 <= x <= 1000 and 0 <= y <= 1000):
            raise ValueError(f"'point' {point!r} is outside 0..1000")
        return x, y

    @staticmethod
    def draw(image: np.ndarray, point: tuple[float, float]) -> np.ndarray:
        h, w = image.shape[:2]
        marked = image.copy()
        centre = (int(round(point[0] / 1000 * (w - 1))), int(round(point[1] / 1000 * (h - 1))))
        cv2.circle(marked, centre, max(4, w // 40), MARK_RGB, 2, cv2.LINE_AA)
        return marked

    def slots(self, turn: Turn) -> dict[str, str]:
        stage = turn.plan.current() if turn.plan else None
        if turn.memory.marked_view is None or stage is None:
            return {}
        return {"visual_prompt": self.text("note", view=turn.memory.marked_view,
                                           affordance=stage.affordance, target=stage.target)}
