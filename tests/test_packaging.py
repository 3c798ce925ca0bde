"""The package as a user gets it: build the sdist and, from it, the wheel;
install the wheel into a fresh virtual environment; run from a folder that is
not the source tree. Models, scenarios, backend profiles, prompt texts and the
GUMI page must all come from the installed package.

The fresh environment borrows this environment's site-packages for the
dependencies (drake, numpy, ...) through a .pth line, so nothing is
downloaded again; showharness_drake itself comes from the wheel alone (a
folder named in a .pth is put on sys.path without running its own .pth
files, so this environment's editable install stays out)."""

import os
import subprocess
import sys
import sysconfig
import tarfile
import venv
import zipfile
from pathlib import Path

import pytest

from showharness_drake.data.episodes import read_episode, read_metadata
from showharness_drake.paths import DEFAULT_SCENARIO

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.packaging

# Run inside the fresh environment: everything is found in the installed package.
CHECK_INSTALLED = r"""
import sys
from pathlib import Path
site = Path(sys.argv[1]).resolve()
import showharness_drake, showharness_models, showharness_diagrams
from showharness_drake import paths
for module in (showharness_drake, showharness_models, showharness_diagrams):
    assert site in Path(module.__file__).resolve().parents, module.__file__
assert site in paths.MODELS_DIR.resolve().parents and (paths.MODELS_DIR / "package.xml").is_file()
from showharness_drake.agent.backends.profiles import load_profile
assert load_profile("gemini").provider == "gemini"
from showharness_drake.agent.prompting import plugin_sections, prompt_text
assert "TASK: {task}" in prompt_text("controller") and plugin_sections("multi_view")
from showharness_drake.gumi.server import static_dir   # the GUMI page, as the server finds it
assert site in Path(str(static_dir())).resolve().parents and (static_dir() / "index.html").is_file()
from showharness_drake.scenario import load_scenario
from showharness_drake.station.sim_station import build_sim_station
# A user's scenario outside the package that names packaged models.
station = build_sim_station(load_scenario(sys.argv[2]))
print("bodies", sorted(station.body_indices()))
"""


def _run(cmd, cwd, timeout=300):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    done = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)
    assert done.returncode == 0, f"{cmd}\n{done.stdout}\n{done.stderr}"
    return done.stdout


@pytest.fixture(scope="module")
def dist(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    # With no --sdist/--wheel, build makes the sdist and then the wheel from
    # the unpacked sdist: what an index install of the sdist would get.
    _run([sys.executable, "-m", "build", "--outdir", out, REPO], cwd=out)
    (sdist,) = out.glob("*.tar.gz")
    (wheel,) = out.glob("*.whl")
    return sdist, wheel


@pytest.fixture(scope="module")
def fresh_venv(tmp_path_factory, dist):
    root = tmp_path_factory.mktemp("fresh") / "venv"
    venv.create(root, with_pip=False)
    python = root / "bin" / "python"
    site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                     cwd=root).strip())
    (site / "_showharness_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([sys.executable, "-m", "pip", "--python", python, "install", "-q", "--no-deps",
          "--no-index", dist[1]], cwd=root)
    return root, site


def test_the_sdist_and_the_wheel_carry_the_models_scenarios_profiles_and_prompts(dist):
    sdist, wheel = dist
    in_wheel = set(zipfile.ZipFile(wheel).namelist())
    for name in ("showharness_models/package.xml", "showharness_models/franka/panda_arm_hand.sdf",
                 "showharness_models/objects/block.sdf", "showharness_diagrams/franka_sim.yaml",
                 "showharness_diagrams/backends/gemini.yaml",
                 "showharness_drake/agent/prompts/controller.txt",
                 "showharness_drake/agent/plugins/multi_view.txt",
                 "showharness_drake/gumi/static/index.html", "showharness_drake/gumi/static/app.js",
                 "showharness_drake/gumi/static/style.css",
                 "showharness_drake/viewer/static/index.html",
                 "showharness_drake/viewer/static/app.js",
                 "showharness_drake/viewer/static/style.css"):
        assert name in in_wheel, name
    # Every file under models/ and diagrams/ ships (new ones too, by the globs),
    # except the models' authoring tools.
    for folder, package in (("models", "showharness_models"), ("diagrams", "showharness_diagrams")):
        tracked = subprocess.run(["git", "ls-files", folder], cwd=REPO, capture_output=True,
                                 text=True, check=True).stdout.split()
        for path in tracked:
            if "/tools/" not in f"/{path}":
                assert f"{package}/{path.split('/', 1)[1]}" in in_wheel, path
    assert not [n for n in in_wheel if "/tools/" in n or n.endswith(".pyc")]
    with tarfile.open(sdist) as tar:
        top = tar.getnames()[0].split("/")[0]
        in_sdist = set(tar.getnames())
    assert {f"{top}/models/package.xml", f"{top}/diagrams/franka_sim.yaml", f"{top}/setup.py",
            f"{top}/showharness_drake/agent/prompts/controller.txt"} <= in_sdist


def test_the_installed_wheel_runs_an_oracle_episode_from_any_folder(fresh_venv, tmp_path):
    root, site = fresh_venv
    user = tmp_path / "elsewhere" / "my_scene.yaml"
    user.parent.mkdir()
    user.write_text(DEFAULT_SCENARIO.read_text().replace("plate", "bowl"))
    bodies = _run([root / "bin" / "python", "-c", CHECK_INSTALLED, site, user], cwd=tmp_path)
    assert "'bowl::bowl'" in bodies and "'plate::plate'" not in bodies

    work = tmp_path / "work"
    work.mkdir()
    printed = _run([root / "bin" / "showharness", "sim", "--scenario", "franka_sim",
                    "--task", "block_to_plate", "--policy", "oracle", "--seed", "0",
                    "--out", "episode"], cwd=work)
    assert "success=True" in printed
    episode = read_episode(work / "episode")
    assert episode.complete and episode.success and len(episode.steps) > 10
    assert episode.frame(0, "agentview").shape == (256, 256, 3)
    meta = read_metadata(work / "episode")
    assert Path(meta["scenario"]).resolve().is_relative_to(site.resolve())
    assert (work / "episode" / "video.mp4").stat().st_size > 0
