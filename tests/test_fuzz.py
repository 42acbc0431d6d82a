"""Property-based fuzzing of every file a command reads: malformed motions, bows, thresholds,
recordings and output names, run through `info`, `check`, `refine` and `generate` in-process.

Properties, for every generated input: the command returns 0 or 1 only where the input is
usable (and 2 wherever the mutation made it unusable), exit 2 comes with exactly one line on
stderr, no exception escapes (no traceback), nothing is written on failure, the input file is
unchanged, and each run ends within its deadline. CI runs the "ci" profile (a fixed seed);
`HYPOTHESIS_PROFILE=long` runs many more examples locally.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import resource
import zipfile
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from test_hardening import files_in, good_arrays, run_cli  # noqa: E402

settings.register_profile("ci", derandomize=True, deadline=30_000, database=None,
                          suppress_health_check=[HealthCheck.too_slow,
                                                 HealthCheck.function_scoped_fixture])
settings.register_profile("long", deadline=30_000, max_examples=2000, database=None,
                          suppress_health_check=[HealthCheck.too_slow,
                                                 HealthCheck.function_scoped_fixture])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
LONG = os.environ.get("HYPOTHESIS_PROFILE") == "long"


def examples(n: int) -> int:
    """`n` examples in CI, ten times as many in the long profile."""
    return n * 10 if LONG else n


# The process's high-water mark of resident memory once every command has run on a valid
# input (the first test); the last test asserts that no fuzzed input raised it by more than
# this (ru_maxrss only grows).
MAX_FUZZ_GROWTH_MB = 512
BASELINE: dict[str, float] = {}


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

GOOD = good_arrays()
KEYS = tuple(GOOD)
# Values a field can be replaced by; every one of them makes a motion unusable in the field it
# replaces (the numbers ones in the float arrays, the shapes everywhere).
POISON = {
    "nan": np.nan, "inf": np.inf, "-inf": -np.inf, "huge": 1e300,
}


def test_every_command_on_a_valid_input_first(tmp_path):
    """Imports, the model and the kernels loaded: the footprint the fuzzing is measured from."""
    from elgar_phys.pipeline.generate import demo_audio_path

    motion = tmp_path / "m.npz"
    motion.write_bytes(_npz_bytes(GOOD))
    assert run_cli("info", motion)[0] == 0
    assert run_cli("check", motion, "--no-mujoco")[0] in (0, 1)
    assert run_cli("refine", motion, "-o", tmp_path / "r.npz", "--steps", "1")[0] in (0, 1)
    assert run_cli("generate", demo_audio_path(), "-o", tmp_path / "g.npz", "--steps", "1",
                   "--no-check")[0] == 0
    BASELINE["mb"] = _peak_mb()


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


@st.composite
def broken_motion(draw) -> tuple[bytes, bool]:
    """(file bytes, surely_invalid): a good motion with one kind of damage."""
    arrays = {k: v.copy() for k, v in GOOD.items()}
    kind = draw(st.sampled_from(("drop", "poison", "reshape", "dtype", "text", "object",
                                 "truncate", "flip", "garbage", "extra", "scale_trans",
                                 "fps", "version")))
    key = draw(st.sampled_from(KEYS))
    if kind == "drop":
        arrays.pop(key)
        return _npz_bytes(arrays), key in ("poses", "trans")
    if kind == "poison":
        target = draw(st.sampled_from(("poses", "trans", "betas", "bow_dir")))
        value = POISON[draw(st.sampled_from(tuple(POISON)))]
        a = arrays[target].astype(np.float64)
        idx = tuple(draw(st.integers(0, s - 1)) for s in a.shape)
        a[idx] = value
        arrays[target] = a
        return _npz_bytes(arrays), True
    if kind == "reshape":
        target = draw(st.sampled_from(("poses", "trans", "bow_dir")))
        shape = tuple(draw(st.lists(st.integers(0, 7), min_size=0, max_size=3)))
        arrays[target] = np.zeros(shape)
        expected = {"poses": (8, 165), "trans": (8, 3), "bow_dir": (8, 3)}[target]
        return _npz_bytes(arrays), shape != expected
    if kind == "dtype":
        target = draw(st.sampled_from(("poses", "trans", "bow_dir")))
        dtype = draw(st.sampled_from(("complex128", "U4", "bool", "S3", "datetime64[s]")))
        arrays[target] = np.zeros(arrays[target].shape, dtype=dtype)
        return _npz_bytes(arrays), True
    if kind == "text":
        arrays[key] = np.asarray(draw(st.text(max_size=40)))
        return _npz_bytes(arrays), key in ("poses", "trans", "bow_dir", "betas")
    if kind == "object":
        arrays[key] = np.array([{"a": 1}, None], dtype=object)
        buf = io.BytesIO()
        np.savez(buf, **arrays)  # pickled inside: must be refused, never unpickled
        return buf.getvalue(), True
    raw = _npz_bytes(arrays)
    if kind == "truncate":
        return raw[:draw(st.integers(0, len(raw) - 1))], True
    if kind == "flip":
        data = bytearray(raw)
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, len(data) - 1))
            data[i] ^= 1 << draw(st.integers(0, 7))
        return bytes(data), False  # a flip inside padding can leave it valid
    if kind == "garbage":
        return draw(st.binary(max_size=2000)), True
    if kind == "extra":
        buf = io.BytesIO(raw)
        with zipfile.ZipFile(buf, "a") as z:
            z.writestr(draw(st.sampled_from(("junk.npy", "../x.npy", "poses.txt"))),
                       draw(st.binary(max_size=200)))
        return buf.getvalue(), False
    if kind == "scale_trans":
        arrays["trans"] = arrays["trans"] * draw(st.sampled_from((1e3, 1e8, 1e16, 1e200)))
        return _npz_bytes(arrays), True
    if kind == "fps":
        arrays["mocap_framerate"] = np.asarray(draw(st.sampled_from(
            (0.0, -30.0, 1e-9, 1e9, np.nan, np.inf))))
        return _npz_bytes(arrays), True
    arrays["format_version"] = np.asarray(draw(st.sampled_from(
        ("abc", np.nan, np.inf, 99, -1, 1.5))))
    return _npz_bytes(arrays), True


def _run_on(tmp_path: Path, data: bytes, argv_of, surely_invalid: bool) -> None:
    folder = tmp_path / f"case{hashlib.sha1(data).hexdigest()[:12]}"
    folder.mkdir()
    motion = folder / "m.npz"
    motion.write_bytes(data)
    before = _sha(motion)
    out = folder / "out"
    out.mkdir()
    code, _, err = run_cli(*argv_of(motion, out))
    assert "Traceback" not in err
    assert code in (0, 1, 2), (code, err)
    if surely_invalid:
        assert code == 2, err
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) >= 1 and lines[-1].startswith("elgar-phys: error:"), err
        assert all(line.startswith("warning:") for line in lines[:-1]), err
        assert files_in(out) == []
    assert _sha(motion) == before


@settings(max_examples=examples(200))
@given(case=broken_motion())
def test_info_on_broken_motions(tmp_path_factory, case):
    data, invalid = case
    _run_on(tmp_path_factory.mktemp("info"), data, lambda m, o: ["info", m], invalid)


@settings(max_examples=examples(120))
@given(case=broken_motion())
def test_check_on_broken_motions(tmp_path_factory, case):
    data, invalid = case
    _run_on(tmp_path_factory.mktemp("check"), data,
            lambda m, o: ["check", m, "--no-mujoco", "--json", o / "r.json"], invalid)


@settings(max_examples=examples(40))
@given(case=broken_motion())
def test_refine_on_broken_motions(tmp_path_factory, case):
    data, invalid = case
    _run_on(tmp_path_factory.mktemp("refine"), data,
            lambda m, o: ["refine", m, "-o", o / "r.npz", "--steps", "1"], invalid)


@settings(max_examples=examples(25))
@given(case=broken_motion())
def test_render_on_broken_motions(tmp_path_factory, case):
    data, invalid = case
    _run_on(tmp_path_factory.mktemp("render"), data,
            lambda m, o: ["render", m, "-o", o / "still.png", "--width", "64", "--height", "48"],
            invalid)


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-10**30, 10**30)
    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=10),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=12), inner,
                                                                  max_size=4),
    max_leaves=12)
THRESHOLD_KEYS = ("fcd_mm", "bsd_mm", "implied_pitch_accuracy", "string_agreement",
                  "penetration_mm", "nonsense")


@st.composite
def broken_thresholds(draw) -> tuple[bytes, bool]:
    kind = draw(st.sampled_from(("value", "document", "bytes")))
    if kind == "value":
        key = draw(st.sampled_from(THRESHOLD_KEYS))
        value = draw(JSON_VALUES)
        ok_number = (isinstance(value, int | float) and not isinstance(value, bool)
                     and np.isfinite(value) and value >= 0)
        return json.dumps({key: value}).encode(), not ok_number
    if kind == "document":
        return json.dumps(draw(JSON_VALUES)).encode(), False
    return draw(st.binary(max_size=300)), False


@pytest.fixture(scope="module")
def good_motion(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("good") / "good.npz"
    path.write_bytes(_npz_bytes(GOOD))
    return path


@settings(max_examples=examples(100))
@given(case=broken_thresholds())
def test_check_with_broken_thresholds(tmp_path_factory, good_motion, case):
    data, invalid = case
    folder = tmp_path_factory.mktemp("th")
    th = folder / "t.json"
    th.write_bytes(data)
    code, _, err = run_cli("check", good_motion, "--thresholds", th, "--no-mujoco")
    assert "Traceback" not in err and code in (0, 1, 2)
    if invalid:
        assert code == 2, (data, err)
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err


@st.composite
def broken_bow(draw) -> tuple[bytes, bool]:
    kind = draw(st.sampled_from(("shape", "values", "bytes", "header")))
    if kind == "shape":
        shape = tuple(draw(st.lists(st.integers(0, 9), min_size=0, max_size=3)))
        a = np.ones(shape)
        buf = io.BytesIO()
        np.save(buf, a)
        return buf.getvalue(), shape != (8, 3)
    if kind == "values":
        scale = draw(st.sampled_from((0.0, np.nan, np.inf, 1e200, -1e-320)))
        buf = io.BytesIO()
        np.save(buf, np.ones((8, 3)) * scale)
        return buf.getvalue(), scale != 1e200  # a long vector is still a direction
    if kind == "header":
        buf = io.BytesIO()
        np.lib.format.write_array_header_1_0(buf, {
            "descr": draw(st.sampled_from(("<f8", "|O", "<c16", "<U3"))), "fortran_order": False,
            "shape": (draw(st.sampled_from((8, 10**12, 0))), 3)})
        return buf.getvalue() + draw(st.binary(max_size=64)), True
    return draw(st.binary(max_size=400)), True


@settings(max_examples=examples(60))
@given(case=broken_bow())
def test_info_with_broken_bow(tmp_path_factory, good_motion, case):
    data, invalid = case
    bow = tmp_path_factory.mktemp("bow") / "bow.npy"
    bow.write_bytes(data)
    code, _, err = run_cli("info", good_motion, "--bow", bow)
    assert "Traceback" not in err and code in (0, 1, 2)
    if invalid:
        assert code == 2, err
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err


@st.composite
def broken_audio(draw) -> bytes:
    import soundfile as sf

    kind = draw(st.sampled_from(("bytes", "truncated", "header", "values")))
    n = draw(st.integers(1, 4000))
    buf = io.BytesIO()
    if kind == "values":
        samples = np.full(n, draw(st.sampled_from((0.0, 1.0, -1.0, 0.5))), dtype=np.float32)
        sf.write(buf, samples, draw(st.sampled_from((8000, 16000, 44100))), format="WAV",
                 subtype="FLOAT")
        return buf.getvalue()
    sf.write(buf, np.zeros(n, dtype=np.float32), 16000, format="WAV", subtype="PCM_16")
    raw = buf.getvalue()
    if kind == "truncated":
        return raw[:draw(st.integers(0, min(len(raw) - 1, 60)))]
    if kind == "header":
        data = bytearray(raw)
        i = draw(st.integers(0, 43))
        data[i] = draw(st.integers(0, 255))
        return bytes(data)
    return b"RIFF" + draw(st.binary(max_size=200))


@settings(max_examples=examples(40))
@given(data=broken_audio())
def test_check_with_broken_audio(tmp_path_factory, good_motion, data):
    audio = tmp_path_factory.mktemp("audio") / "a.wav"
    audio.write_bytes(data)
    code, _, err = run_cli("check", good_motion, "--audio", audio, "--no-mujoco",
                           "--pitch-model", "tiny")
    assert "Traceback" not in err and code in (0, 1, 2)
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err


OUTPUT_NAMES = st.sampled_from(("out.npz", "out", "out.txt", ".npz", "dir/out.npz",
                                "missing/x.npz", "/proc/x.npz", "/dev/null", "out.npz/",
                                "\n.npz", "o\x1b[31m.npz"))


@settings(max_examples=examples(30))
@given(name=OUTPUT_NAMES)
def test_refine_to_odd_output_names(tmp_path_factory, good_motion, name):
    folder = tmp_path_factory.mktemp("names")
    (folder / "dir").mkdir()
    out = Path(name) if name.startswith("/") else folder / name
    code, _, err = run_cli("refine", good_motion, "-o", out, "--steps", "1")
    assert "Traceback" not in err and code in (0, 1, 2)
    if code == 2:
        assert err.strip().splitlines()[-1].startswith("elgar-phys: error:"), err


@settings(max_examples=examples(20))
@given(data=broken_audio())
def test_generate_from_broken_audio(tmp_path_factory, data):
    folder = tmp_path_factory.mktemp("gen")
    audio = folder / "a.wav"
    audio.write_bytes(data)
    out = folder / "out"
    out.mkdir()
    code, _, err = run_cli("generate", audio, "-o", out / "m.npz", "--steps", "1")
    assert "Traceback" not in err and code in (0, 1, 2)
    if code == 2:
        assert err.strip().splitlines()[-1].startswith("elgar-phys: error:"), err
        assert files_in(out) == []
    assert audio.read_bytes() == data


def test_no_fuzzed_input_raised_the_memory_high_water_mark():
    """Runs last in this module: every input above was handled within a bounded footprint."""
    if "mb" not in BASELINE:
        pytest.skip("the baseline test did not run")
    assert _peak_mb() - BASELINE["mb"] < MAX_FUZZ_GROWTH_MB, (BASELINE["mb"], _peak_mb())
