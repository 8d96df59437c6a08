"""Where the package's configuration lives: the source tree, or the installed share directory."""

from __future__ import annotations

import sys
from pathlib import Path

PACKAGE = "aerial_ftc"
SOURCE_CONFIG = Path(__file__).resolve().parent.parent / "config"


def config_dir() -> Path:
    """``config/`` of the source tree when run from it, else ``share/aerial_ftc/config``."""
    if SOURCE_CONFIG.is_dir():
        return SOURCE_CONFIG
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(PACKAGE)) / "config"
    except Exception:       # not in an ament index: a pip install into a prefix
        return Path(sys.prefix) / "share" / PACKAGE / "config"


def scenario_path(name: str | Path, folder: str = "scenarios") -> Path:
    """A scenario file: a path as given, or a shipped scenario's name (``paper_controller``);
    ``folder``: the shipped files' folder of ``config/`` (``campaigns`` for campaign files)."""
    path = Path(name)
    if path.is_file():
        return path
    shipped = config_dir() / folder / (path.name if path.suffix else f"{path.name}.yaml")
    return shipped if shipped.is_file() else path
