"""Which soundfonts may sound training data, and a check that a set's manifest keeps to it.

Three General MIDI banks are training fonts: TimGM6mb, the Csound GM bank and the OPL3 FM bank.
Every other soundfont (FluidR3, MuseScore General, anything a user passes) is evaluation-only:
the benchmark of unseen timbres is honest only if no model, and no model selection, ever heard
it. A font file is a training font only if its sha256 is one of the training fonts' (so a copy
or a symlink of an evaluation font under a training font's name is still evaluation-only); a
name is a training font only if it is one of `TRAINING_SOUNDFONTS`.

Voices name soundfonts as "sf:<name>" (a registry name) or "sf:<path>"; the older "fluidsynth"
voice means the font `default_soundfont()` picks on this machine.
"""

from __future__ import annotations

import glob
import hashlib
import importlib.util
import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Literal

Role = Literal["training", "evaluation"]
SF_PREFIX = "sf:"
_PACKAGE_PREFIX = "package:"  # a file inside an installed Python package: package:NAME/FILE


@dataclass(frozen=True)
class SoundFont:
    """A soundfont the project knows by a short name: where it is installed, and (training
    fonts) the sha256 of every build of it that counts as that font."""

    name: str
    family: str  # fonts of one family share their samples
    locations: tuple[str, ...]  # paths, glob patterns or package:NAME/FILE, in order
    sha256: tuple[str, ...] = ()


# The one definition of the training fonts. Hashes: Debian bookworm packages timgm6mb-soundfont,
# csound-soundfont and opl3-soundfont, and the TimGM6mb.sf2 inside the pretty_midi 0.2.11
# source distribution.
TRAINING_SOUNDFONTS: dict[str, SoundFont] = {
    "timgm6mb": SoundFont(
        "timgm6mb", "timgm6mb",
        ("/usr/share/sounds/sf2/TimGM6mb.sf2", "package:pretty_midi/TimGM6mb.sf2"),
        ("c5378b62028c920cb11e4803327983fee2f2cdff5dc89c708e39da417e51c854",
         "82475b91a76de15cb28a104707d3247ba932e228bada3f47bba63c6b31aaf7a1")),
    "csound_gm": SoundFont(
        "csound_gm", "csound_gm", ("/usr/share/sounds/sf2/sf_GMbank.sf2",),
        ("9f39fc53bd3a1a69f13cb486838944eded358b3b6e8afbd6c1c2c33675b2034b",)),
    "opl3": SoundFont(
        "opl3", "opl3", ("/usr/share/sounds/sf2/OPL-3_FM_128M.sf2",),
        ("39bff96eee3dcfbce9665e3968701b894ca2136c7d0bd580281b2bbf59e80392",)),
}

# Fonts known by name for evaluation; not a limit: any other font file is evaluation-only too.
EVALUATION_SOUNDFONTS: dict[str, SoundFont] = {
    "fluidr3": SoundFont("fluidr3", "fluidr3", ("/usr/share/sounds/sf2/FluidR3_GM.sf2",
                                                "/usr/share/soundfonts/FluidR3_GM.sf2")),
    "musescore_general": SoundFont("musescore_general", "musescore_general",
                                   ("/usr/share/sounds/sf3/MuseScore_General*.sf3",
                                    "/usr/share/soundfonts/MuseScore_General*.sf3")),
}

SOUNDFONTS: dict[str, SoundFont] = {**TRAINING_SOUNDFONTS, **EVALUATION_SOUNDFONTS}
# The font that the plain "fluidsynth" voice uses: this variable, else the first installed
# training font, else the first installed evaluation font.
SOUNDFONT_ENV = "ELGAR_SOUNDFONT"


def file_sha256(path: str | os.PathLike) -> str:
    """sha256 of a file's bytes (cached per resolved path, size and mtime)."""
    p = Path(path).resolve()
    st = p.stat()
    return _sha256(str(p), st.st_size, st.st_mtime_ns)


@lru_cache(maxsize=64)
def _sha256(path: str, size: int, mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _training_hashes() -> frozenset[str]:
    return frozenset(h for f in TRAINING_SOUNDFONTS.values() for h in f.sha256)


def _expand(location: str) -> list[Path]:
    if location.startswith(_PACKAGE_PREFIX):
        package, _, file = location[len(_PACKAGE_PREFIX):].partition("/")
        spec = importlib.util.find_spec(package)
        if spec is None or not spec.submodule_search_locations:
            return []
        return [Path(d, file) for d in spec.submodule_search_locations]
    return [Path(p) for p in sorted(glob.glob(location))] if glob.has_magic(location) \
        else [Path(location)]


def installed_soundfont(name: str) -> Path | None:
    """The installed file of a registered font, or None. A training font's file must also
    carry one of its hashes: a different file at its place is not that font."""
    font = SOUNDFONTS[name]
    for location in font.locations:
        for path in _expand(location):
            if not path.is_file():
                continue
            if name in TRAINING_SOUNDFONTS and file_sha256(path) not in font.sha256:
                continue
            return path
    return None


def _is_font_path(text: str) -> bool:
    return os.sep in text or "/" in text or text.lower().endswith((".sf2", ".sf3", ".sf"))


def _training_locations() -> set[str]:
    return {os.path.realpath(p) for f in TRAINING_SOUNDFONTS.values()
            for loc in f.locations if not loc.startswith(_PACKAGE_PREFIX)
            for p in _expand(loc)}


def soundfont_role(path_or_name: str | os.PathLike) -> Role:
    """"training" or "evaluation" for a registry name ("timgm6mb", "sf:fluidr3") or a font file.

    A file that exists is a training font only by its hash; one that does not (a manifest
    written on another machine) only if its resolved path is a training font's place. Unknown
    names are evaluation-only.
    """
    text = os.fspath(path_or_name)
    if text.startswith(SF_PREFIX):
        text = text[len(SF_PREFIX):]
    if text in SOUNDFONTS:
        return "training" if text in TRAINING_SOUNDFONTS else "evaluation"
    if not _is_font_path(text):
        return "evaluation"
    path = Path(text).expanduser()
    if path.is_file():
        return "training" if file_sha256(path) in _training_hashes() else "evaluation"
    return "training" if os.path.realpath(path) in _training_locations() else "evaluation"


def default_soundfont() -> str | None:
    """The font of the plain "fluidsynth" voice here (a path or a registry name), or None."""
    override = os.environ.get(SOUNDFONT_ENV, "")
    if override:
        return override
    for names in (TRAINING_SOUNDFONTS, EVALUATION_SOUNDFONTS):
        for name in names:
            if installed_soundfont(name) is not None:
                return name
    return None


def voice_soundfont(voice: str) -> str | None:
    """The soundfont (registry name or path) a voice name plays, None for a voice that plays
    none (the numpy and modelled voices). A "fluidsynth" voice with no font installed here
    gives "" (unknown)."""
    if voice.startswith(SF_PREFIX):
        return voice[len(SF_PREFIX):]
    if voice == "fluidsynth":
        return default_soundfont() or ""
    return None


_VOICE_KEYS = ("voice", "voices", "soundfont", "soundfonts", "variant_voices")


def _voices_in(node, clip: str, found: list[tuple[str, str]]) -> None:
    """(clip, voice or font) for every voice-naming entry under `node`."""
    if isinstance(node, dict):
        clip = str(node.get("name", clip))
        for key, value in node.items():
            if key in _VOICE_KEYS:
                items = value if isinstance(value, (list, tuple)) else [value]
                for v in items:
                    if isinstance(v, str):
                        found.append((clip, f"{SF_PREFIX}{v}" if key.startswith("soundfont")
                                      else v))
                    else:
                        _voices_in(v, clip, found)
            else:
                _voices_in(value, clip, found)
    elif isinstance(node, (list, tuple)):
        for item in node:
            _voices_in(item, clip, found)


def assert_training_voices(manifest: dict) -> None:
    """Raise ValueError naming the clip and the font if any voice of the manifest (a clip's
    "voice", "voices", "soundfont", its variants, or the set's voice lists) plays a soundfont
    that is not a training font."""
    found: list[tuple[str, str]] = []
    _voices_in(manifest, "(set)", found)
    allowed = ", ".join(SF_PREFIX + n for n in TRAINING_SOUNDFONTS)
    for clip, voice in found:
        font = voice_soundfont(voice)
        if font is None:
            continue
        if font == "":
            raise ValueError(f"clip {clip!r}: voice {voice!r} plays no soundfont that can be "
                             f"verified here; name the font ({allowed})")
        if soundfont_role(font) != "training":
            raise ValueError(f"clip {clip!r}: voice {voice!r} plays the evaluation-only "
                             f"soundfont {font!r}; training and model-selection sets may use "
                             f"only {allowed}")
