"""The subtask plan: ordered stages, possibly with one deferred question.

The planner returns `{"subgoals": [...]}`; a stage is a dict with id, target,
affordance, motion, description, completion. With situated planning the plan
may instead hold a question `{"id", "question", "options": [answers]}` (the
options are optional) where the right continuation cannot be known yet: the
planner stops planning there. The question stays open until the controller
answers it from what it sees; then the planner is asked again and rebuilds
the rest of the plan from the current scene (`replace_rest`). That expresses
a sequential search (lift a cup, ask "is the block visible?", plan on) and
an outcome no option listed.
"""

from __future__ import annotations

import dataclasses

STAGE_FIELDS = ("id", "target", "affordance", "motion", "description", "completion")


class PlanError(ValueError):
    pass


@dataclasses.dataclass(frozen=True)
class Stage:
    id: str
    target: str
    affordance: str
    motion: str
    description: str
    completion: str

    @staticmethod
    def from_dict(d: dict) -> "Stage":
        if not isinstance(d, dict):
            raise PlanError(f"a stage must be an object, got {d!r}")
        missing = [f for f in STAGE_FIELDS if not isinstance(d.get(f), str) or not d.get(f).strip()]
        if missing:
            raise PlanError(f"stage {d.get('id', '?')!r} lacks {missing}")
        return Stage(**{f: d[f].strip() for f in STAGE_FIELDS})

    @property
    def subtask(self) -> str:
        """The stage as one subtask instruction, `MOTION: target` (what FT
        conditioning puts in P_min: train/conditioning.py)."""
        return f"{self.motion}: {self.target}"


@dataclasses.dataclass(frozen=True)
class Question:
    id: str
    question: str
    options: tuple[str, ...]   # the answers the planner foresaw (may be empty)

    @staticmethod
    def from_dict(d: dict) -> "Question":
        question = d.get("question")
        if not isinstance(question, str) or not question.strip():
            raise PlanError(f"question {d.get('id', '?')!r} needs a non-empty 'question'")
        options = d.get("options", [])
        if not isinstance(options, list) or not all(isinstance(o, str) and o.strip()
                                                    for o in options):
            raise PlanError(f"question {d.get('id', '?')!r}: 'options' must be a list of "
                            f"answers (strings), got {options!r}")
        return Question(str(d.get("id", "question")), question.strip(),
                        tuple(o.strip() for o in options))


@dataclasses.dataclass
class Plan:
    items: list  # Stage | Question
    index: int = 0

    @staticmethod
    def items_from_json(data, allow_questions: bool) -> list:
        if not isinstance(data, dict) or not isinstance(data.get("subgoals"), list) \
                or not data["subgoals"]:
            raise PlanError('the plan must be {"subgoals": [ ... ]} with at least one stage')
        items = []
        for d in data["subgoals"]:
            if isinstance(d, dict) and "question" in d:
                if not allow_questions:
                    raise PlanError("the plan has an open question but situated planning is off")
                if any(isinstance(i, Question) for i in items):
                    raise PlanError("the plan may leave only one question open")
                items.append(Question.from_dict(d))
            else:
                items.append(Stage.from_dict(d))
        return items

    @property
    def finished(self) -> bool:
        return self.index >= len(self.items)

    def current(self) -> Stage | None:
        """The stage to work on: None while an open question blocks the way,
        the last stage once all are complete."""
        if self.finished:
            stages = [i for i in self.items if isinstance(i, Stage)]
            return stages[-1] if stages else None
        item = self.items[self.index]
        return item if isinstance(item, Stage) else None

    @property
    def on_last_stage(self) -> bool:
        """The current stage is the plan's last item: completing it completes the task."""
        return self.index == len(self.items) - 1 and isinstance(self.items[-1], Stage)

    def open_question(self) -> Question | None:
        for item in self.items[self.index:]:
            if isinstance(item, Question):
                return item
        return None

    def completed(self) -> list[Stage]:
        return [i for i in self.items[:self.index] if isinstance(i, Stage)]

    def advance(self) -> None:
        """Complete the current stage; an open question is only passed by answering it."""
        if not self.finished and isinstance(self.items[self.index], Stage):
            self.index += 1

    def replace_rest(self, items: list) -> None:
        """The planner's new plan for what remains: it replaces every item from
        the current one on (the question and anything planned past it)."""
        self.items[self.index:] = list(items)

    def roll_back_to_grasp(self) -> bool:
        for i in range(min(self.index, len(self.items) - 1), -1, -1):
            item = self.items[i]
            if isinstance(item, Stage) and "GRASP" in item.motion.upper():
                self.index = i
                return True
        return False

    def to_json(self) -> dict:
        out = []
        for item in self.items:
            if isinstance(item, Stage):
                out.append(dataclasses.asdict(item))
            else:
                out.append({"id": item.id, "question": item.question,
                            "options": list(item.options)})
        return {"subgoals": out, "index": self.index}
