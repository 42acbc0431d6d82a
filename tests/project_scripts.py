"""The project's command-line scripts as modules, so tests can call their functions.

They live in three folders by kind: `scripts/` (assets and setup), `benchmarks/` (timings and
the unseen-timbre benchmark) and `experiments/` (research tables and drivers). A script is
found by its name in whichever folder holds it.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / "scripts"
BENCHMARKS = ROOT / "benchmarks"
EXPERIMENTS = ROOT / "experiments"
FOLDERS = (SCRIPTS, BENCHMARKS, EXPERIMENTS)


def script_path(name: str) -> Path:
    """`<folder>/<name>.py` for the one folder that holds it."""
    found = [folder / f"{name}.py" for folder in FOLDERS if (folder / f"{name}.py").is_file()]
    if len(found) != 1:
        raise FileNotFoundError(f"{name}.py: found {len(found)} times in "
                                f"{', '.join(f.name for f in FOLDERS)}")
    return found[0]


def load_script(name: str) -> ModuleType:
    """The script `name`, executed once as module `<name>`, its folder on `sys.path` as when it
    runs as a program (benchmarks import their shared `timing` helpers that way)."""
    if name in sys.modules:
        return sys.modules[name]
    path = script_path(name)
    if str(path.parent) not in sys.path:
        sys.path.append(str(path.parent))
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module
