"""The one door for files a user names: motion archives, arrays, JSON (thresholds, checkpoint
configs) and the caches the project writes itself.

Everything here refuses before it allocates: a path must be a regular file (no FIFO that never
ends, no /dev/zero, no folder), an archive is read only for the keys the caller knows, and each
array's npy header (shape, dtype) is checked against what the caller expects before a byte of
its data is read. Sizes are capped by `LIMITS`, bounds a real performance, recording or model
never comes near, so that a hostile file costs a one-line error rather than memory or time.
"""

from __future__ import annotations

import json
import math
import os
import re
import stat
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from elgar_phys.errors import UsageError


@dataclass(frozen=True)
class Limits:
    """Caps on what an input may hold. Every one is far above a real use."""

    # Any input file on disk.
    max_file_bytes: int = 8 << 30
    # Frames of one motion: 500 000 is over four and a half hours at 30 fps.
    max_frames: int = 500_000
    # Decoded bytes of one archive (only the keys that are read count).
    max_archive_bytes: int = 2 << 30
    # An archive member this large and compressed more than this ratio is refused: real motion
    # compresses a few times at most, a zip bomb thousands of times.
    bomb_min_bytes: int = 64 << 20
    bomb_ratio: float = 200.0
    max_archive_members: int = 4096
    max_string_chars: int = 256
    # JSON: files, nesting, and the digits of one number (Python would parse 10**400 exactly).
    max_json_bytes: int = 64 << 20
    max_small_json_bytes: int = 1 << 20  # thresholds and other hand-written settings
    max_json_depth: int = 64
    max_json_number_chars: int = 40
    # Values of a motion.
    max_position_m: float = 100.0
    max_angle_rad: float = 100.0  # axis-angle components; a real joint stays below 2π
    max_abs_beta: float = 100.0
    min_fps: float = 1.0
    max_fps: float = 1000.0
    max_f0_hz: float = 100_000.0


LIMITS = Limits()

# Recordings looked for beside a motion or in a folder (any format the decoder reads is
# accepted when named).
AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".mp3")


class InputError(UsageError):
    """An input file that cannot be used; one line for the user, naming the file or field."""


# --- files ----------------------------------------------------------------------------------

def regular_file(path: str | os.PathLike, what: str = "file",
                 max_bytes: int | None = None) -> Path:
    """`path` if it names a regular file of at most `max_bytes`; InputError otherwise."""
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except OSError as err:
        raise InputError(f"{path}: cannot open ({err.strerror or err})") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"{path}: is a directory, expected a {what}")
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{path}: not a regular file (a device, FIFO or socket), expected a "
                         f"{what}")
    limit = LIMITS.max_file_bytes if max_bytes is None else max_bytes
    if st.st_size > limit:
        raise InputError(f"{path}: {st.st_size} bytes is more than a {what} may hold "
                         f"({limit} bytes)")
    return path


def read_bytes(path: str | os.PathLike, what: str, max_bytes: int) -> bytes:
    path = regular_file(path, what, max_bytes)
    try:
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)  # a file that grew since stat() is still capped
    except OSError as err:
        raise InputError(f"{path}: cannot read ({err.strerror or err})") from None
    if len(data) > max_bytes:
        raise InputError(f"{path}: more than a {what} may hold ({max_bytes} bytes)")
    return data


# --- JSON -----------------------------------------------------------------------------------

_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)


def json_depth(text: bytes) -> int:
    """The deepest nesting of arrays and objects (strings skipped), without parsing."""
    bare = np.frombuffer(_JSON_STRING.sub(b"", text), dtype=np.uint8)
    if bare.size == 0:
        return 0
    step = np.zeros(bare.size, dtype=np.int64)
    step[(bare == ord("[")) | (bare == ord("{"))] = 1
    step[(bare == ord("]")) | (bare == ord("}"))] = -1
    return int(np.cumsum(step).max(initial=0))


def parse_json(text: bytes | str, where: str, max_depth: int | None = None) -> Any:
    """JSON with nesting and number length capped; NaN and ±Infinity read as floats (the
    caller's field checks refuse them by name)."""
    raw = text.encode() if isinstance(text, str) else text
    depth_cap = LIMITS.max_json_depth if max_depth is None else max_depth
    if json_depth(raw) > depth_cap:
        raise InputError(f"{where}: nested deeper than {depth_cap} levels")
    digits = LIMITS.max_json_number_chars

    def number(kind):
        def parse(s: str):
            if len(s) > digits:
                raise InputError(f"{where}: a number of {len(s)} characters (at most {digits})")
            return kind(s)
        return parse

    try:
        return json.loads(raw, parse_int=number(int), parse_float=number(float))
    except InputError:
        raise
    except (UnicodeDecodeError, ValueError, RecursionError) as err:
        raise InputError(f"{where}: unreadable JSON ({_one_line(err)})") from None


def read_json(path: str | os.PathLike, what: str = "JSON file",
              max_bytes: int | None = None) -> Any:
    """A JSON file through `regular_file` and `parse_json`."""
    limit = LIMITS.max_json_bytes if max_bytes is None else max_bytes
    return parse_json(read_bytes(path, what, limit), str(path))


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())[:200]


# --- numbers --------------------------------------------------------------------------------

def number(value: Any, field: str, lo: float | None = None, hi: float | None = None,
           integer: bool = False) -> float | int:
    """A JSON value as a finite number in [lo, hi]; booleans, strings and NaN are refused,
    naming `field`."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        kind = "an integer" if integer else "a number"
        raise InputError(f"'{field}' must be {kind}, not {shown(value)}")
    if integer and isinstance(value, float):
        if not (math.isfinite(value) and value.is_integer()):
            raise InputError(f"'{field}' must be an integer, not {shown(value)}")
        value = int(value)
    if isinstance(value, float) and not math.isfinite(value):
        raise InputError(f"'{field}' must be a finite number, not {value}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise InputError(f"'{field}' must be in [{lo:g}, {hi:g}], not {shown(value)}"
                         if lo is not None and hi is not None else
                         f"'{field}' must be {'>=' if lo is not None else '<='} "
                         f"{lo if lo is not None else hi:g}, not {shown(value)}")
    return value


def shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def printable(text: str, field: str) -> str:
    """`text` if it is short and printable (no newlines or terminal escapes)."""
    if len(text) > LIMITS.max_string_chars:
        raise InputError(f"'{field}' is longer than {LIMITS.max_string_chars} characters")
    if not text.isprintable():
        raise InputError(f"'{field}' holds control characters")
    return text


# --- npy / npz ------------------------------------------------------------------------------

@dataclass(frozen=True)
class ArraySpec:
    """What one array may be. `dims`: None for any shape (with at most `max_elements`), else one
    entry per axis: an int (exact), a name shared by arrays of one file ("T", capped by
    `Limits.max_frames`) or -1 (any length within `max_elements`). `kinds`: numpy dtype kinds
    allowed ("f" float, "i"/"u" integer, "U"/"S" text, "b" bool)."""

    dims: tuple[int | str, ...] | None = None
    kinds: str = "fiu"
    max_elements: int = 1 << 28
    scalar: bool = False  # shape () or any shape of one element

    def describe(self) -> str:
        if self.scalar:
            return "a scalar"
        if self.dims is None:
            return "an array"
        return "(" + ", ".join(str(d) if d != -1 else "N" for d in self.dims) + ")"


NUMERIC = "fiu"
TEXT = "US"


def npy_header(fp: IO[bytes]) -> tuple[tuple[int, ...], bool, np.dtype]:
    """(shape, fortran_order, dtype) of an npy stream, reading the header only."""
    version = np.lib.format.read_magic(fp)
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(fp)
    if version == (2, 0):
        return np.lib.format.read_array_header_2_0(fp)
    raise ValueError(f"npy format version {version} is not supported")


def _check_header(where: str, name: str, shape: tuple[int, ...], dtype: np.dtype,
                  spec: ArraySpec, sizes: dict[str, int]) -> None:
    if dtype.hasobject:
        raise InputError(f"{where}: holds pickled object arrays, which are refused for safety")
    if dtype.kind not in spec.kinds or dtype.fields is not None or dtype.subdtype is not None:
        want = {"f": "float", "i": "integer", "u": "integer", "U": "text", "S": "text",
                "b": "bool"}
        kinds = "/".join(dict.fromkeys(want[k] for k in spec.kinds))
        raise InputError(f"{where}: '{name}' must be {kinds}, got dtype {dtype}")
    if any(d < 0 for d in shape):
        raise InputError(f"{where}: '{name}' has a negative dimension in its header")
    count = math.prod(shape)
    if spec.scalar:
        if count != 1:
            raise InputError(f"{where}: '{name}' must be a scalar, got shape {shape}")
        if dtype.kind in TEXT and dtype.itemsize > 4 * LIMITS.max_string_chars:
            raise InputError(f"{where}: '{name}' is longer than {LIMITS.max_string_chars} "
                             "characters")
        return
    if spec.dims is not None:
        ok = len(shape) == len(spec.dims)
        for want, got in zip(spec.dims, shape, strict=False):
            if isinstance(want, str):
                if got > LIMITS.max_frames:
                    raise InputError(f"{where}: '{name}' has {got} frames, more than "
                                     f"{LIMITS.max_frames}")
                ok = ok and sizes.setdefault(want, got) == got
            elif want != -1:
                ok = ok and want == got
        if not ok:
            expected = "(" + ", ".join(
                str(sizes.get(d, d)) if isinstance(d, str) else ("N" if d == -1 else str(d))
                for d in spec.dims) + ")"
            raise InputError(f"{where}: '{name}' has shape {shape}, expected {expected}")
    if count > spec.max_elements:
        raise InputError(f"{where}: '{name}' declares {count} values, more than "
                         f"{spec.max_elements}")


def read_npz(path: str | os.PathLike, specs: Mapping[str, ArraySpec], what: str = "npz archive"
             ) -> dict[str, np.ndarray]:
    """The arrays of `specs` that an `.npz` holds (others are never decompressed), each header
    checked before its data is read, and the decoded total capped."""
    path = regular_file(path, what)
    where = str(path)
    try:
        with open(path, "rb") as raw:
            if not zipfile.is_zipfile(raw):
                raise InputError(f"{where}: not an .npz archive")
            raw.seek(0)
            with zipfile.ZipFile(raw) as archive:
                return _read_members(archive, specs, where)
    except InputError:
        raise
    except (OSError, EOFError, ValueError, zipfile.BadZipFile, NotImplementedError,
            RuntimeError, UnicodeDecodeError, OverflowError, MemoryError, SyntaxError) as err:
        # RuntimeError: an encrypted member; NotImplementedError: an unknown compression.
        raise InputError(f"{where}: unreadable npz ({_one_line(err)})") from None


def _read_members(archive: zipfile.ZipFile, specs: Mapping[str, ArraySpec], where: str
                  ) -> dict[str, np.ndarray]:
    infos = archive.infolist()
    if len(infos) > LIMITS.max_archive_members:
        raise InputError(f"{where}: {len(infos)} members, more than "
                         f"{LIMITS.max_archive_members}")
    members = {}
    for info in infos:
        key = info.filename.removesuffix(".npy")
        if key in specs and key not in members:
            members[key] = info
    headers: dict[str, tuple[tuple[int, ...], bool, np.dtype]] = {}
    sizes: dict[str, int] = {}
    total = 0
    for key, info in members.items():
        if (info.file_size > LIMITS.bomb_min_bytes
                and info.file_size > LIMITS.bomb_ratio * max(info.compress_size, 1)):
            raise InputError(f"{where}: '{key}' is compressed {info.file_size} to "
                             f"{info.compress_size} bytes, refused as a zip bomb")
        with archive.open(info) as fp:
            shape, fortran, dtype = npy_header(fp)
        _check_header(where, key, shape, dtype, specs[key], sizes)
        total += math.prod(shape) * dtype.itemsize
        if total > LIMITS.max_archive_bytes:
            raise InputError(f"{where}: its arrays hold more than {LIMITS.max_archive_bytes} "
                             "bytes")
        headers[key] = (shape, fortran, dtype)
    out = {}
    for key, info in members.items():
        with archive.open(info) as fp:
            out[key] = np.lib.format.read_array(fp, allow_pickle=False)
    return out


def read_npy(path: str | os.PathLike, spec: ArraySpec, what: str = "npy array") -> np.ndarray:
    """One `.npy` array, its header checked against `spec` before its data is read."""
    path = regular_file(path, what)
    where = str(path)
    try:
        with open(path, "rb") as fp:
            shape, _, dtype = npy_header(fp)
            _check_header(where, "array", shape, dtype, spec, {})
            needed = math.prod(shape) * dtype.itemsize
            if needed > LIMITS.max_archive_bytes:
                raise InputError(f"{where}: declares {needed} bytes, more than "
                                 f"{LIMITS.max_archive_bytes}")
            if path.stat().st_size < needed:
                raise InputError(f"{where}: truncated (header declares {needed} bytes of data)")
            fp.seek(0)
            return np.lib.format.read_array(fp, allow_pickle=False)
    except InputError:
        raise
    except (OSError, EOFError, ValueError, OverflowError, MemoryError, UnicodeDecodeError,
            SyntaxError) as err:
        raise InputError(f"{where}: not a plain numeric .npy array ({_one_line(err)})") from None


def scalar(arrays: Mapping[str, np.ndarray], key: str, default: Any) -> Any:
    """A size-1 array as a Python value (text decoded), or `default` when absent."""
    if key not in arrays:
        return default
    value = np.asarray(arrays[key]).reshape(()).item()
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    return value


def bounded(a: np.ndarray, field: str, max_abs: float, unit: str = "") -> None:
    """InputError unless every value of `a` is finite and within ±`max_abs`."""
    a = np.asarray(a)
    if not np.all(np.isfinite(a)):
        raise InputError(f"'{field}' contains NaN or Inf")
    if a.size and float(np.max(np.abs(a))) > max_abs:
        raise InputError(f"'{field}' reaches {float(np.max(np.abs(a))):.3g}{unit}, beyond "
                         f"±{max_abs:g}{unit}")
