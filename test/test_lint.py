"""The code meets the repository's lint configuration (ruff.toml: pyflakes, pycodestyle, import
order, bugbear, pyupgrade, 100 columns), and that configuration is the one ruff reads."""

import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_repository_meets_its_lint_configuration():
    out = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "."], cwd=ROOT,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_the_lint_configuration_selects_what_the_project_promises():
    config = tomllib.loads((ROOT / "ruff.toml").read_text())
    assert config["line-length"] == 100
    assert {"F", "E", "W", "I", "B", "UP"} <= set(config["lint"]["select"])
    shown = subprocess.run([sys.executable, "-m", "ruff", "check", "--show-settings",
                            "aerial_ftc/cli.py"], cwd=ROOT, capture_output=True, text=True).stdout
    assert "ruff.toml" in shown and "line_length = 100" in shown
