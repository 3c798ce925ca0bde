"""The subtask plan: ordered stages, possibly with one unresolved branch.

The planner returns `{"subgoals": [...]}`; a stage is a dict with id, target,
affordance, motion, description, completion. With situated planning a stage
may instead be a branch `{"id", "question", "options": {answer: [stages]}}`
that stays open until the controller resolves it from what it sees; then
the chosen stages replace the branch and the rest of the plan is kept.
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


@dataclasses.dataclass(frozen=True)
class Branch:
    id: str
    question: str
    options: dict[str, tuple[Stage, ...]]

    @staticmethod
    def from_dict(d: dict) -> "Branch":
        options = d.get("options")
        if not isinstance(options, dict) or not options:
            raise PlanError(f"branch {d.get('id', '?')!r} needs a non-empty 'options' object")
        parsed = {}
        for answer, stages in options.items():
            if not isinstance(stages, list) or not stages:
                raise PlanError(f"branch option {answer!r} needs a list of stages")
            parsed[str(answer)] = tuple(Stage.from_dict(s) for s in stages)
        return Branch(str(d.get("id", "branch")), str(d["question"]), parsed)


@dataclasses.dataclass
class Plan:
    items: list  # Stage | Branch
    index: int = 0

    @staticmethod
    def from_json(data, allow_branches: bool) -> "Plan":
        if not isinstance(data, dict) or not isinstance(data.get("subgoals"), list) \
                or not data["subgoals"]:
            raise PlanError('the plan must be {"subgoals": [ ... ]} with at least one stage')
        items = []
        for d in data["subgoals"]:
            if isinstance(d, dict) and "question" in d:
                if not allow_branches:
                    raise PlanError("the plan has an open question but situated planning is off")
                items.append(Branch.from_dict(d))
            else:
                items.append(Stage.from_dict(d))
        return Plan(items)

    @property
    def finished(self) -> bool:
        return self.index >= len(self.items)

    def current(self) -> Stage | None:
        """The stage to work on: None while an open branch blocks the way,
        the last stage once all are complete."""
        if self.finished:
            stages = [i for i in self.items if isinstance(i, Stage)]
            return stages[-1] if stages else None
        item = self.items[self.index]
        return item if isinstance(item, Stage) else None

    def open_branch(self) -> Branch | None:
        for item in self.items[self.index:]:
            if isinstance(item, Branch):
                return item
        return None

    def advance(self) -> None:
        """Complete the current stage; an open branch is only passed by resolving it."""
        if not self.finished and isinstance(self.items[self.index], Stage):
            self.index += 1

    def resolve(self, answer: str) -> bool:
        """Replace the open branch with the stages of `answer` (any case)."""
        branch = self.open_branch()
        if branch is None:
            return False
        chosen = {k.strip().lower(): k for k in branch.options}.get(str(answer).strip().lower())
        if chosen is None:
            return False
        at = self.items.index(branch)
        self.items[at:at + 1] = list(branch.options[chosen])
        return True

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
                            "options": {k: [dataclasses.asdict(s) for s in v]
                                        for k, v in item.options.items()}})
        return {"subgoals": out, "index": self.index}
