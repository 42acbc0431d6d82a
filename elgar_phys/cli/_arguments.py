"""What the subcommands share: reading a motion argument, checking output and audio paths,
naming the library's config fields by their flags."""

from __future__ import annotations

import argparse
import re
from collections.abc import Mapping
from pathlib import Path

from elgar_phys.core.inputs import regular_file
from elgar_phys.errors import UsageError
from elgar_phys.motion.file import Motion, load_motion

# The scene's offscreen framebuffer (mjcf/common.xml: offwidth, offheight).
MAX_RENDER_SIZE = (1920, 1080)


def load_motion_arg(args: argparse.Namespace) -> Motion:
    return load_motion(args.motion, bow=getattr(args, "bow", None))


def check_output(out: Path, *inputs: Path | None, folder: bool = False) -> None:
    """An output path must not be an input, nor an existing folder (unless `folder`), and
    its folder must exist."""
    for i in inputs:
        if i is not None and Path(i).exists() and out.resolve() == Path(i).resolve():
            raise UsageError(f"{out}: refusing to overwrite an input file")
    if out.is_dir() and not folder:
        raise UsageError(f"{out}: is a folder, expected an output file name")
    if out.exists() and not out.is_dir() and not out.is_file():
        raise UsageError(f"{out}: not a regular file, refusing to write over it")
    if not out.parent.is_dir():
        raise UsageError(f"{out.parent}: output folder does not exist")


def check_audio_path(audio: Path | None, decodable: bool = False) -> None:
    """The recording must be a regular file; `decodable`: and one the decoder reads (checked
    before minutes of rendering, not after)."""
    if audio is None:
        return
    if not Path(audio).exists():
        raise UsageError(f"{audio}: no such audio file")
    regular_file(audio, "audio file")
    if decodable:
        from elgar_phys.audio.decode import AudioError, audio_duration_s

        try:
            audio_duration_s(audio)
        except AudioError as err:
            raise UsageError(str(err)) from None


def smplx_dir(args: argparse.Namespace) -> str | None:
    d = getattr(args, "smplx_model", None)
    if d is None:
        return None
    if not Path(d).exists():
        raise UsageError(f"{d}: no such SMPL-X model folder")
    try:
        import smplx  # noqa: F401
    except ImportError:
        raise UsageError("--smplx-model needs the smplx package: pip install smplx") from None
    return str(d)


def flag_message(text: str, flag_names: Mapping[str, str]) -> str:
    """A library message with each config field it names (e.g. `GenerateConfig.steps`) said as
    the command line's flag (`--steps`): the library knows its fields, only the command knows
    its flags. Longer names first, and whole names only, so `TrainConfig.steps` does not
    rewrite the front of `TrainConfig.steps_x`."""
    for name in sorted(flag_names, key=len, reverse=True):
        text = re.sub(rf"(?<![\w.]){re.escape(name)}(?!\w)", flag_names[name], text)
    return text


def flag_error(err: Exception, flag_names: Mapping[str, str]) -> UsageError:
    """The UsageError the command raises for a library error: its message in flags."""
    return UsageError(flag_message(str(err), flag_names))


def one_line(text: str) -> str:
    """An error on one line: newlines or terminal escapes from a file name or a library's
    message would break the one-line contract."""
    return "".join(c if c.isprintable() else " " for c in " ".join(text.split()))


def motion_args(p: argparse.ArgumentParser) -> None:
    """The arguments of every command that reads one motion file."""
    p.add_argument("motion", type=Path, help="motion .npz")
    p.add_argument("--bow", type=Path, default=None,
                   help="bow direction from another file (.npy (T,3) or .npz with bow_dir)")
    p.add_argument("--smplx-model", type=Path, default=None, metavar="DIR",
                   help="use exact joints from SMPL-X model files (needs `pip install smplx`)")
