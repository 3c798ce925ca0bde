"""Where the project's data folders live (models/, diagrams/) relative to the package."""

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
MODELS_DIR = REPO_ROOT / "models"
DIAGRAMS_DIR = REPO_ROOT / "diagrams"
DEFAULT_SCENARIO = DIAGRAMS_DIR / "franka_sim.yaml"
