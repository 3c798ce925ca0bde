"""Visual Prompt: dedicated model calls turn the stage's affordance into a
verified visual mark, drawn as a ring on every view it is found in.

Per view a locator call returns a point; a verifier call then sees the
marked views and confirms each ring, and a rejected view is located once
more. The plugin keeps the marks for the episode: a fixed camera's mark
holds for the whole stage, the wrist camera's only for the hand pose it was
found at.
"""

import cv2
import numpy as np

from showharness_drake.agent.plugins.base import Plugin, Turn
from showharness_drake.agent.prompting import prompt_text, render
from showharness_drake.agent.representation import BEFORE_SUFFIX

MARK_RGB = (255, 0, 0)
# The wrist camera moves with the hand: its mark is found again once the hand
# moved more than this since (m).
MARK_MOVED = 0.005


class VisualPrompt(Plugin):
    name = "visual_prompt"

    def __init__(self):
        self.marks: dict[str, tuple] = {}   # view -> (point, plan version, hand position)

    # -- behaviour ---------------------------------------------------------------------
    def _mark_is_current(self, agent, view: str, hand) -> bool:
        mark = self.marks.get(view)
        if mark is None or mark[1] != agent.plan_version:
            return False
        if view == agent.options.reference_view:
            return True   # a fixed camera: the mark holds for the stage
        return bool(np.linalg.norm(hand - mark[2]) <= MARK_MOVED)

    def before_call(self, agent, obs, images: dict) -> dict:
        """Mark the stage's affordance in every view it is found in: located
        once per stage (the wrist view again once the hand has moved, while the
        model last said the TARGET is in it), confirmed by the verifier, a
        rejected view located once more."""
        agent.memory.marked_views = ()
        stage = agent.plan.current() if agent.plan else None
        if stage is None:
            return images
        hand = obs.proprio.ee_pose.translation()
        cameras = [v for v in images if not v.endswith(BEFORE_SUFFIX)]
        stale = [v for v in cameras if not self._mark_is_current(agent, v, hand)
                 and (v == agent.options.reference_view or agent.memory.wrist_visible is not False)]
        for attempt in range(2):
            found = {}
            for view in stale:
                prompt = self.locator_prompt(obs.task, stage.target, stage.affordance, view)
                answer, _ = agent.json_call("visual_prompt", prompt, {view: images[view]}, obs.step)
                try:
                    point = self.parse_point(answer or {})
                except ValueError as e:
                    agent.event_log({"step": obs.step, "event": "visual_prompt_invalid",
                                     "view": view, "problem": str(e)})
                    point = None
                self.marks[view] = (point, agent.plan_version, hand.copy())
                if point is not None:
                    found[view] = point
            if not found:
                break
            marked = {v: self.draw(images[v], p) for v, p in found.items()}
            prompt = self.verifier_prompt(obs.task, stage.target, stage.affordance, list(found))
            answer, _ = agent.json_call("visual_verify", prompt, marked, obs.step)
            verdicts = self.parse_verdicts(answer, list(found))
            agent.event_log({"step": obs.step, "event": "visual_prompt_verified",
                             "stage": stage.id, "attempt": attempt, "verdicts": verdicts,
                             "points": {v: list(p) for v, p in found.items()}})
            stale = [v for v, ok in verdicts.items() if not ok]
            for view in stale:   # a rejected ring is not shown
                self.marks[view] = (None, agent.plan_version, hand.copy())
            if not stale:
                break
        marked = dict(images)
        views = []
        for view in cameras:
            mark = self.marks.get(view)
            if mark is not None and mark[0] is not None and self._mark_is_current(agent, view, hand):
                marked[view] = self.draw(images[view], mark[0])
                views.append(view)
        agent.memory.marked_views = tuple(views)
        return marked

    # -- its calls' prompts and answers ------------------------------------------------

    @staticmethod
    def locator_prompt(task: str, target: str, affordance: str, view: str) -> str:
        return render(prompt_text("visual_prompt"), {
            "task": task, "target": target, "affordance": affordance, "view": view})

    @staticmethod
    def verifier_prompt(task: str, target: str, affordance: str, views: list[str]) -> str:
        form = "{" + ", ".join(f'"{v}": true or false' for v in views) + "}"
        return render(prompt_text("visual_verify"), {
            "task": task, "target": target, "affordance": affordance,
            "views": ", ".join(f"'{v}'" for v in views), "answer_form": form})

    @staticmethod
    def parse_point(answer: dict) -> tuple[float, float] | None:
        """(x, y) in 0..1000 image coordinates, or None when not visible."""
        point = answer.get("point") if isinstance(answer, dict) else None
        if point is None:
            return None
        if (not isinstance(point, (list, tuple)) or len(point) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in point)):
            raise ValueError(f"'point' must be [x, y] in 0..1000, got {str(point)[:80]}")
        try:
            x, y = (float(v) for v in point)
        except OverflowError:       # a JSON integer of hundreds of digits
            raise ValueError(f"'point' {str(point)[:80]} is outside 0..1000") from None
        if not (0 <= x <= 1000 and 0 <= y <= 1000):
            raise ValueError(f"'point' {str(point)[:80]} is outside 0..1000")
        return x, y

    @staticmethod
    def parse_verdicts(answer, views: list[str]) -> dict[str, bool]:
        """The verifier's yes/no per view; a view it did not confirm with
        `true` counts as rejected."""
        answer = answer if isinstance(answer, dict) else {}
        return {v: answer.get(v) is True for v in views}

    @staticmethod
    def draw(image: np.ndarray, point: tuple[float, float]) -> np.ndarray:
        h, w = image.shape[:2]
        marked = image.copy()
        centre = (int(round(point[0] / 1000 * (w - 1))), int(round(point[1] / 1000 * (h - 1))))
        cv2.circle(marked, centre, max(4, w // 40), MARK_RGB, 2, cv2.LINE_AA)
        return marked

    def slots(self, turn: Turn) -> dict[str, str]:
        stage = turn.plan.current() if turn.plan else None
        if not turn.memory.marked_views or stage is None:
            return {}
        views = turn.memory.marked_views
        names = (f"{views[0]} image" if len(views) == 1
                 else " and ".join(views) + " images")
        return {"visual_prompt": self.text("note", views=names, affordance=stage.affordance,
                                           target=stage.target)}
