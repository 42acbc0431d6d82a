"""Reading the manifest of a dataset folder (`elgar_phys.synth.dataset` writes it).

It lives beside the writer so that synth's own tools (`synth.variants`) read it without
importing the model layer that trains on the set; `elgar_phys.model.windows` reads it from here.
"""

from __future__ import annotations

import json
from pathlib import Path

from elgar_phys.errors import UsageError


class DatasetError(UsageError):
    """A dataset folder that cannot be read; the message names the file."""


def load_manifest(root: str | Path) -> dict:
    """The manifest.json of dataset folder `root`, checked to be one this tool can read."""
    path = Path(root) / "manifest.json"
    if not path.exists():
        raise DatasetError(f"{path}: no dataset manifest (build one with `elgar-phys synth`)")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise DatasetError(f"{path}: not valid JSON ({err.msg})") from None
    if manifest.get("format") != "elgar-phys-dataset":
        raise DatasetError(f"{path}: not an elgar-phys dataset manifest")
    if int(manifest.get("version", 0)) > 1:
        raise DatasetError(f"{path}: dataset version {manifest['version']} is newer than this "
                           "tool (1)")
    return manifest
