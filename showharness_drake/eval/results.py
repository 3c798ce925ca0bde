"""An eval run's out folder: results.jsonl, run.json and the lock.

    <out>/run.json        the scenario (path and content hash) and each invocation
    <out>/results.jsonl   one row per finished trial, appended and fsync'ed
    <out>/.lock           held by the one run writing the folder
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import time
from pathlib import Path

from showharness_drake.eval.errors import EvalError
from showharness_drake.eval.trials import key_of
from showharness_drake.protocol import UNRECORDED, EpisodeProtocol

RESULTS = "results.jsonl"
RUN_FILE = "run.json"
LOCK_FILE = ".lock"


def read_results(path: Path, repair: bool = False) -> list[dict]:
    """The rows of results.jsonl. A last line cut short by a crash (no newline: each
    row is written whole, newline last) is dropped; with `repair` (only the run
    holding the out folder's lock) it is also cut from the file, so the next row
    starts on a line of its own."""
    if not path.exists():
        return []
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if repair and end < len(data):
        with open(path, "r+b") as f:
            f.truncate(end)
    rows = []
    for number, line in enumerate(data[:end].decode().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            key_of(row)
        except (json.JSONDecodeError, KeyError, TypeError):
            raise EvalError(f"{path}:{number} is not a result row; repair or remove that line") from None
        rows.append(row)
    return rows


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def prepare_out(out: Path, scenario_path: Path, seed: int, scenario_text: str = "",
                protocol: EpisodeProtocol = EpisodeProtocol.UNTIL_DONE) -> dict:
    """Check that `out` is empty or an eval folder of the same scenario (and
    --scenario-text) and episode protocol; return run.json."""
    resolved = str(scenario_path.resolve())
    digest = _sha256(scenario_path)
    run_file = out / RUN_FILE
    if run_file.exists():
        try:
            run = json.loads(run_file.read_text())
        except json.JSONDecodeError as e:
            raise EvalError(f"{run_file} is not valid JSON ({e}); choose another --out") from None
        if run.get("scenario_resolved") != resolved:
            raise EvalError(f"{out} holds a run on scenario {run.get('scenario_resolved')}, not "
                            f"{resolved}; results of two scenarios are never mixed: choose another --out")
        if run.get("scenario_sha256") != digest:
            raise EvalError(f"the scenario {resolved} changed since {out} was started; restore it "
                            "or choose another --out")
        if run.get("scenario_text", "") != scenario_text:
            raise EvalError(f"{out} holds a run with --scenario-text "
                            f"{run.get('scenario_text', '')!r}, not {scenario_text!r}; results of "
                            "two scenarios are never mixed: give the same text or choose another "
                            "--out")
        check_protocol(out, run.get("protocol", UNRECORDED.value), protocol)
        return run
    if out.exists() and any(p.name != LOCK_FILE for p in out.iterdir()):
        raise EvalError(f"--out {out} is not empty and holds no {RUN_FILE}; choose another --out")
    return {"scenario": str(scenario_path), "scenario_resolved": resolved,
            "scenario_sha256": digest, "seed": seed, "protocol": EpisodeProtocol(protocol).value,
            **({"scenario_text": scenario_text} if scenario_text else {}),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "invocations": []}


def check_protocol(out: Path, recorded: str, protocol: EpisodeProtocol) -> None:
    """A run folder holds episodes of one protocol: their successes are judged
    alike (a folder from before protocols were recorded stopped on success)."""
    protocol = EpisodeProtocol(protocol)
    if recorded != protocol.value:
        raise EvalError(f"{out} holds a run under the {recorded} protocol, not {protocol.value}; "
                        "successes judged two ways are never mixed: resume it under "
                        f"{recorded} or choose another --out")


class OutLock:
    """One run per out folder at a time."""

    def __init__(self, out: Path):
        self.path = out / LOCK_FILE
        self.file = None

    def __enter__(self):
        self.file = open(self.path, "w")
        try:
            fcntl.flock(self.file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.file.close()
            raise EvalError(f"another eval is running in {self.path.parent}") from None
        return self

    def __exit__(self, *exc):
        self.file.close()
