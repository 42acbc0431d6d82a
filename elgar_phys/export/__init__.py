"""Motion files into the animator's tools: glTF/GLB, BVH, USD and a self-contained web page.

Each format is one module with ``write(motion, path, options) -> Path``; `write_export` picks it
by the output's suffix, so the command layer and the tests call one function.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path

from elgar_phys.motion.file import Motion

# suffix -> module of this package that writes it
FORMATS: dict[str, str] = {
    ".glb": "gltf", ".gltf": "gltf",
    ".bvh": "bvh",
    ".usd": "usd", ".usda": "usd", ".usdc": "usd",
    ".html": "html",
}


class ExportError(ValueError):
    """An export that cannot be written; the message is meant for the user."""


@dataclass(frozen=True)
class ExportOptions:
    """What goes into an export beside the skeleton's animation."""

    audio: Path | None = None  # embedded or written alongside where the format allows
    bow: bool = True  # the bow as an animated node
    cello: bool = True  # the cello as meshes (static)
    capsules: bool = False  # the capsule body the physics uses, as meshes on the joints
    name: str = "cellist"


def write_export(motion: Motion, path: str | Path, options: ExportOptions = ExportOptions()
                 ) -> Path:
    """Write `motion` in the format its suffix names; returns the path written."""
    path = Path(path)
    module = FORMATS.get(path.suffix.lower())
    if module is None:
        raise ExportError(f"{path.name}: unknown export format (one of "
                          f"{', '.join(sorted(FORMATS))})")
    writer = importlib.import_module(f"elgar_phys.export.{module}")
    return writer.write(motion, path, options)
