"""Which extra each feature needs (README "What each feature needs"): the
README's table names every extra a user installs, and a feature whose extra is
missing says so with the wheel's pip line (a wheel user has no '.' to install
-e from)."""

import sys
import tomllib
from pathlib import Path

import pytest

from showharness_drake.cli import main

ROOT = Path(__file__).resolve().parents[1]
DEVELOPERS_ONLY = {"test", "hardware-test"}


def test_the_readme_table_names_every_extra_a_user_installs():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]
    readme = (ROOT / "README.md").read_text()
    table = readme[readme.index("### What each feature needs"):readme.index("## A tour")]
    assert "pip install 'showharness-drake[EXTRA]'" in table
    named = {line.split("`")[1] for line in table.splitlines() if line.startswith("| `")}
    assert named == set(extras) - DEVELOPERS_ONLY


def _missing(monkeypatch, *modules):
    for name in modules:            # import of it now raises ImportError
        monkeypatch.setitem(sys.modules, name, None)


def _gumi(monkeypatch, tmp_path, capsys):
    for name in [m for m in sys.modules if m.startswith("showharness_drake.gumi")]:
        monkeypatch.delitem(sys.modules, name)
    _missing(monkeypatch, "fastapi")
    assert main(["gumi", "--port", "0", "--out", str(tmp_path)]) == 2
    return capsys.readouterr().err


def _ft(monkeypatch, tmp_path, capsys):
    _missing(monkeypatch, "peft")
    assert main(["train", "--data", str(tmp_path)]) == 2
    return capsys.readouterr().err


def _data(monkeypatch, tmp_path, capsys):
    from showharness_drake.data import lerobot
    from showharness_drake.data.export import ExportError
    _missing(monkeypatch, "pyarrow", "pyarrow.parquet")
    with pytest.raises(ExportError) as e:
        lerobot.export_lerobot([], tmp_path / "out")
    return str(e.value)


def _scale(monkeypatch, tmp_path, capsys):
    from showharness_drake.eval import EvalError
    from showharness_drake.eval.ray_engine import _import_ray
    _missing(monkeypatch, "ray")
    with pytest.raises(EvalError) as e:
        _import_ray()
    return str(e.value)


def _hardware(monkeypatch, tmp_path, capsys):
    from showharness_drake.station.hardware.cameras import _import_realsense
    from showharness_drake.station.hardware.drivers import DriverFault
    _missing(monkeypatch, "pyrealsense2")
    with pytest.raises(DriverFault) as e:
        _import_realsense("agentview")
    return str(e.value)


@pytest.mark.parametrize("extra,feature", [("gumi", _gumi), ("ft", _ft), ("data", _data),
                                           ("scale", _scale), ("hardware", _hardware)])
def test_a_missing_extra_is_named_with_the_wheels_pip_line(monkeypatch, tmp_path, capsys, extra,
                                                          feature):
    message = feature(monkeypatch, tmp_path, capsys)
    assert f"pip install 'showharness-drake[{extra}]'" in message
    assert f"(from a clone: pip install -e '.[{extra}]')" in message
