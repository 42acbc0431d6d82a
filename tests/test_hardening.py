"""Hostile and broken inputs, one named test per known case: each gives one line on stderr and
exit 2 (or, for valid but empty music, an honest verdict), never a traceback, a native crash,
a hang, a memory blow-up or a half-written output."""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import stat
import subprocess
import sys
import threading
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from elgar_phys.cli import main
from elgar_phys.core import atomic
from elgar_phys.motion.file import MotionError, demo_motion_path, load_motion, save_motion

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parents[1] / ".cache"
                                             / "warp"))
os.environ.setdefault("MUJOCO_GL", "egl")

FRAMES = 8


# --- shared helpers (the fuzz suite uses them too) --------------------------------------------

def good_arrays(frames: int = FRAMES) -> dict[str, np.ndarray]:
    """The arrays of a valid short motion (the demo's first frames)."""
    m = load_motion(demo_motion_path()).slice(0, frames)
    return {"poses": m.poses.astype(np.float32), "trans": m.trans, "betas": m.betas,
            "gender": np.asarray(m.gender), "mocap_framerate": np.asarray(m.fps),
            "bow_dir": m.bow_dir, "format": np.asarray("elgar-phys-motion"),
            "format_version": np.asarray(1)}


def write_npz(path: Path, arrays: dict, compressed: bool = False) -> Path:
    (np.savez_compressed if compressed else np.savez)(path, **arrays)
    return path


def run_cli(*argv: str) -> tuple[int, str, str]:
    """`elgar-phys argv` in this process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse
            code = exc.code if isinstance(exc.code, int) else 2
    return code, out.getvalue(), err.getvalue()


def run_process(*argv: str, timeout: float = 120) -> tuple[int, str, str, float]:
    """`elgar-phys argv` as its own process: (exit code, stdout, stderr, peak RSS in MB)."""
    # VmHWM starts afresh at exec; ru_maxrss would carry the peak of this test process, which
    # forked the child, and so grow with the tests that ran before.
    probe = ("import sys\nfrom pathlib import Path\nfrom elgar_phys.cli import main\n"
             "try:\n    code = main(sys.argv[1:])\nexcept SystemExit as e:\n    code = e.code\n"
             "sys.stdout.flush()\n"
             "hwm = [l for l in Path('/proc/self/status').read_text().splitlines()"
             " if l.startswith('VmHWM:')]\n"
             "print('PEAK_RSS_MB', int(hwm[0].split()[1]) / 1024, file=sys.stdout)\n"
             "sys.exit(code)\n")
    res = subprocess.run([sys.executable, "-c", probe, *map(str, argv)], capture_output=True,
                         text=True, timeout=timeout)
    peak = float("nan")
    lines = []
    for line in res.stdout.splitlines():
        if line.startswith("PEAK_RSS_MB"):
            peak = float(line.split()[1])
        else:
            lines.append(line)
    return res.returncode, "\n".join(lines), res.stderr, peak


def assert_one_line_error(code: int, err: str, needle: str = "") -> None:
    lines = err.strip().splitlines()
    assert code == 2, (code, err)
    assert len(lines) == 1 and lines[0].startswith("elgar-phys: error:"), err
    assert "Traceback" not in err
    assert needle.lower() in lines[0].lower(), (needle, lines[0])


# A malformed input may cost a process no more than this, and no more than this above what an
# honest short command costs (importing torch, MuJoCo and warp is most of that).
MAX_PEAK_MB = 2048
MAX_EXTRA_MB = 256


@pytest.fixture(scope="module")
def baseline_mb(tmp_path_factory) -> float:
    path = write_npz(tmp_path_factory.mktemp("base") / "base.npz", good_arrays())
    code, _, err, peak = run_process("info", path)
    assert code == 0, err
    return peak


def assert_bounded_memory(peak_mb: float, baseline: float) -> None:
    assert peak_mb < MAX_PEAK_MB and peak_mb < baseline + MAX_EXTRA_MB, (peak_mb, baseline)


def files_in(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    return write_npz(tmp_path_factory.mktemp("good") / "good.npz", good_arrays())


# --- the verdict bypass -----------------------------------------------------------------------

@pytest.mark.parametrize("value", ["NaN", "-1", "Infinity", "-Infinity", "true", "false",
                                   "\"5\"", "null"])
def test_thresholds_nan_negative_infinite_boolean_refused(tmp_path, good, value):
    th = tmp_path / "t.json"
    th.write_text('{"fcd_mm": ' + value + '}')
    code, _, err = run_cli("check", good, "--thresholds", th, "--no-mujoco")
    assert_one_line_error(code, err, "fcd_mm")


def test_random_joint_angles_fail_with_default_thresholds(tmp_path):
    arrays = good_arrays(30)
    rng = np.random.default_rng(0)
    arrays["poses"] = rng.uniform(-np.pi, np.pi, arrays["poses"].shape).astype(np.float32)
    arrays["f0"] = np.full(30, 146.83)  # a D the hand must play
    code, out, err = run_cli("check", write_npz(tmp_path / "r.npz", arrays), "--no-mujoco")
    assert code == 1 and "FAIL" in out, (out, err)


@pytest.mark.parametrize("text, needle", [
    ("{\"fcd_mm\": 1" + "0" * 400 + "}", "characters"),
    ("[" * 100_000 + "]" * 100_000, "nested"),
    ("{\"fcd_mm\": " + "[" * 2000 + "]" * 2000 + "}", "nested"),
])
def test_thresholds_huge_integer_and_deep_nesting(tmp_path, good, text, needle):
    th = tmp_path / "t.json"
    th.write_text(text)
    code, _, err = run_cli("check", good, "--thresholds", th, "--no-mujoco")
    assert_one_line_error(code, err, needle)


# --- empty music ------------------------------------------------------------------------------

def _wav(path: Path, samples: np.ndarray, sr: int = 16000) -> Path:
    import soundfile as sf

    sf.write(str(path), samples, sr, subtype="FLOAT")
    return path


def _empty_music() -> dict[str, np.ndarray]:
    n = 16000
    rng = np.random.default_rng(0)
    clicks = np.zeros(n)
    clicks[::1600] = 1.0
    tone = 0.3 * np.sin(2 * np.pi * 220 * np.arange(n) / 16000)
    return {"silence": np.zeros(n), "dc": np.full(n, 0.5), "clicks": clicks,
            "noise": rng.normal(0, 0.3, n), "anti_phase": np.stack([tone, -tone], axis=1)}


@pytest.mark.parametrize("kind", list(_empty_music()))
def test_check_audio_without_pitch_does_not_pass(tmp_path, kind):
    """The rule: audio with no playable pitch fails the check (exit 1), says so on stderr and
    shows the pitch figures as not measured."""
    motion = write_npz(tmp_path / "m.npz", good_arrays(30))
    audio = _wav(tmp_path / "a.wav", _empty_music()[kind])
    code, out, err = run_cli("check", motion, "--audio", audio, "--pitch-model", "tiny",
                             "--no-mujoco")
    assert code == 1, (out, err)
    assert "no playable pitch" in err and "Traceback" not in err
    assert "not measured" in out and "no pitch measured" in out


def test_check_audio_one_sample_file(tmp_path):
    motion = write_npz(tmp_path / "m.npz", good_arrays(30))
    audio = _wav(tmp_path / "a.wav", np.array([0.5]))
    code, out, err = run_cli("check", motion, "--audio", audio, "--pitch-model", "tiny",
                             "--no-mujoco")
    assert "Traceback" not in err
    if code == 2:
        assert_one_line_error(code, err)
    else:
        assert code == 1 and "not measured" in out


# --- archives: bombs and lying headers --------------------------------------------------------

def test_zip_bomb_in_an_unknown_key_is_never_read(tmp_path, baseline_mb):
    arrays = dict(good_arrays(), junk=np.zeros((16_000, 10_000)))  # 1.3 GB of zeros
    bomb = write_npz(tmp_path / "bomb.npz", arrays, compressed=True)
    assert bomb.stat().st_size < 3_000_000
    code, out, err, peak_mb = run_process("info", bomb)
    assert code == 0 and "8 frames" in out, err
    assert_bounded_memory(peak_mb, baseline_mb)


def test_zip_bomb_in_a_known_key_is_refused(tmp_path, baseline_mb):
    arrays = dict(good_arrays(), poses=np.zeros((400_000, 165)), trans=np.zeros((400_000, 3)))
    arrays.pop("bow_dir")
    bomb = write_npz(tmp_path / "bomb.npz", arrays, compressed=True)
    code, _, err, peak_mb = run_process("info", bomb)
    assert_one_line_error(code, err, "zip bomb")
    assert_bounded_memory(peak_mb, baseline_mb)


def _lying_npz(path: Path, key: str, shape: tuple, real: np.ndarray,
               others: dict | None = None) -> Path:
    """An npz whose `key` member declares `shape` in its header but holds `real`'s bytes."""
    with zipfile.ZipFile(path, "w") as z:
        for name, a in (others or {}).items():
            buf = io.BytesIO()
            np.save(buf, a)
            z.writestr(f"{name}.npy", buf.getvalue())
        header = io.BytesIO()
        np.lib.format.write_array_header_1_0(
            header, {"descr": "<f8", "fortran_order": False, "shape": shape})
        z.writestr(f"{key}.npy", header.getvalue() + real.astype("<f8").tobytes())
    return path


@pytest.mark.parametrize("shape", [(10**9, 165), (10**15, 165), (8, 165, 10**6), (2**62,)])
def test_npy_header_declaring_a_huge_array(tmp_path, baseline_mb, shape):
    others = {k: v for k, v in good_arrays().items() if k != "poses"}
    path = _lying_npz(tmp_path / "lie.npz", "poses", shape, np.zeros(10), others)
    code, _, err, peak_mb = run_process("info", path)
    assert_one_line_error(code, err)
    assert_bounded_memory(peak_mb, baseline_mb)


def test_npy_header_of_a_truncated_member(tmp_path):
    others = {k: v for k, v in good_arrays().items() if k != "poses"}
    path = _lying_npz(tmp_path / "short.npz", "poses", (8, 165), np.zeros(10), others)
    assert_one_line_error(*run_cli("info", path)[::2])


def test_bad_bow_npy_header(tmp_path, good):
    bow = tmp_path / "bow.npy"
    with open(bow, "wb") as f:
        np.lib.format.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False,
                                                 "shape": (10**12, 3)})
    assert_one_line_error(*run_cli("info", good, "--bow", bow)[::2], "frames")


# --- native crashes ---------------------------------------------------------------------------

def _far(tmp_path: Path, reach: float = 1e16) -> Path:
    arrays = good_arrays()
    arrays["trans"] = arrays["trans"] + reach
    return write_npz(tmp_path / "far.npz", arrays)


@pytest.mark.parametrize("command", ["check", "refine"])
def test_trans_of_1e16_m_is_refused_before_mujoco(tmp_path, command):
    extra = ["-o", tmp_path / "out.npz"] if command == "refine" else []
    code, _, err, _ = run_process(command, _far(tmp_path), *extra)
    assert code != -signal.SIGSEGV
    assert_one_line_error(code, err, "trans")
    assert not (tmp_path / "out.npz").exists()


def test_folder_check_with_one_bad_file_reports_the_good_ones(tmp_path, good):
    folder = tmp_path / "batch"
    folder.mkdir()
    (folder / "a_good.npz").write_bytes(good.read_bytes())
    _far(folder)
    os.mkfifo(folder / "x.npz")
    code, out, err, _ = run_process("check", folder, "--no-mujoco", "--jobs", "2")
    assert code == 2, err
    assert "a_good.npz" in out and "verdict" in out
    assert "far.npz" in err and "x.npz" in err and "Traceback" not in err


def _crash_on_far(job: dict):
    if job["motion"].endswith("far.npz"):
        os.kill(os.getpid(), signal.SIGSEGV)
    return _original_check_one(job)


_original_check_one = None


def test_a_worker_that_crashes_leaves_the_other_reports(tmp_path, good, monkeypatch):
    """A native fault in one worker breaks the pool; the others are rerun and reported."""
    global _original_check_one
    from elgar_phys.cli import check as cli

    _original_check_one = cli._check_one
    monkeypatch.setattr(cli, "_check_one", _crash_on_far)
    jobs = [dict(motion=str(good), bow=None, reference=None, audio=None, pitch_model="tiny",
                 no_mujoco=True, thresholds=None),
            dict(motion=str(tmp_path / "far.npz"), bow=None, reference=None, audio=None,
                 pitch_model="tiny", no_mujoco=True, thresholds=None)]
    results = cli._run_checks(jobs, workers=2)
    assert results[0][0] is not None and results[0][1] is None
    assert results[1][0] is None and "crashed" in results[1][1]


# --- special files ----------------------------------------------------------------------------

@pytest.mark.parametrize("where", ["motion", "bow", "thresholds", "reference", "audio"])
def test_dev_zero_is_refused(tmp_path, baseline_mb, good, where):
    argv = {"motion": ["info", "/dev/zero"], "bow": ["info", good, "--bow", "/dev/zero"],
            "thresholds": ["check", good, "--thresholds", "/dev/zero"],
            "reference": ["check", good, "--reference", "/dev/zero"],
            "audio": ["check", good, "--audio", "/dev/zero"]}[where]
    code, _, err, peak_mb = run_process(*argv, timeout=60)
    assert_one_line_error(code, err, "/dev/zero")
    assert_bounded_memory(peak_mb, baseline_mb)


@pytest.mark.parametrize("command", ["info", "check"])
def test_fifo_named_npz_does_not_hang(tmp_path, command):
    fifo = tmp_path / "x.npz"
    os.mkfifo(fifo)
    code, _, err, _ = run_process(command, fifo, timeout=60)
    assert_one_line_error(code, err, "regular file")


def test_fifo_as_bow_and_thresholds(tmp_path, good):
    fifo = tmp_path / "f.npz"
    os.mkfifo(fifo)
    assert_one_line_error(*run_cli("info", good, "--bow", fifo)[::2], "regular file")
    assert_one_line_error(*run_cli("check", good, "--thresholds", fifo)[::2], "regular file")


def test_folder_as_motion(tmp_path):
    (tmp_path / "d.npz").mkdir()
    assert_one_line_error(*run_cli("info", tmp_path / "d.npz")[::2], "directory")


# --- checkpoints: validated before acting -----------------------------------------------------

@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    from tiny_checkpoint import save_tiny_checkpoint

    from elgar_phys.audio.features import FeatureSpec

    spec = FeatureSpec()
    root = tmp_path_factory.mktemp("ckpt")
    path = save_tiny_checkpoint(root / "tiny", spec, window=60, motion_std=0.02)
    feats = np.random.default_rng(0).normal(0, 1, (45, spec.dim)).astype(np.float32)
    np.save(root / "features.npy", feats)
    return path, root / "features.npy"


def _edited_checkpoint(src: Path, dst: Path, edit) -> Path:
    import shutil

    shutil.copytree(src, dst)
    config = json.loads((dst / "config.json").read_text())
    text = edit(config)
    (dst / "config.json").write_text(text if isinstance(text, str) else json.dumps(config))
    return dst


def _set(section: str, key: str, value):
    def edit(config):
        config[section][key] = value
    return edit


CHECKPOINT_CASES = {
    "width 4096": (_set("denoiser", "width", 4096), "shape"),
    "width 1e9": (_set("denoiser", "width", 10**9), "denoiser.width"),
    "width float": (_set("denoiser", "width", 32.5), "denoiser.width"),
    "window 0": (_set("denoiser", "window", 0), "denoiser.window"),
    "diffusion steps 1e9": (_set("diffusion", "steps", 10**9), "diffusion.steps"),
    "sample rate 1e9": (_set("feature_spec", "sample_rate", 10**9), "sample_rate"),
    "normaliser of 308 values": (
        lambda c: c["motion_normalizer"].update(mean=c["motion_normalizer"]["mean"][:308],
                                                std=c["motion_normalizer"]["std"][:308]),
        "motion_normalizer"),
    "normaliser NaN": (lambda c: c["motion_normalizer"]["std"].__setitem__(3, float("nan")),
                       "motion_normalizer.std[3]"),
    "format_version abc": (lambda c: c.update(format_version="abc"), "format_version"),
    "format_version NaN": (lambda c: c.update(format_version=float("nan")), "format_version"),
    "format_version Inf": (lambda c: c.update(format_version=float("inf")), "format_version"),
    "format_version true": (lambda c: c.update(format_version=True), "format_version"),
    "100 000-deep JSON": (lambda c: "[" * 100_000 + "]" * 100_000, "nested"),
}


@pytest.mark.parametrize("case", list(CHECKPOINT_CASES))
def test_checkpoint_config_is_validated_before_acting(tmp_path, tiny_checkpoint, case):
    ckpt, features = tiny_checkpoint
    edit, needle = CHECKPOINT_CASES[case]
    bad = _edited_checkpoint(ckpt, tmp_path / "ck", edit)
    out = tmp_path / "out.npz"
    start = time.perf_counter()
    code, _, err = run_cli("generate", "--features", features, "--checkpoint", bad,
                           "--steps", "2", "-o", out, "--no-check")
    assert time.perf_counter() - start < 30
    assert_one_line_error(code, err, needle)
    assert not out.exists()


def test_valid_tiny_checkpoint_generates(tmp_path, tiny_checkpoint):
    ckpt, features = tiny_checkpoint
    out = tmp_path / "out.npz"
    code, stdout, err = run_cli("generate", "--features", features, "--checkpoint", ckpt,
                                "--steps", "2", "-o", out, "--no-check")
    assert code == 0, err
    assert load_motion(out).num_frames == 45


# --- render and output paths ------------------------------------------------------------------

def _gl_available() -> bool:
    from elgar_phys.scene.offscreen import RenderingUnavailable, select_offscreen_backend

    try:
        select_offscreen_backend()
    except RenderingUnavailable:
        return False
    return True


def test_render_with_corrupt_audio(tmp_path, good):
    audio = tmp_path / "a.wav"
    audio.write_bytes(b"RIFF\x00\x00\x00\x00WAVEfmt garbage" * 4)
    out = tmp_path / "v.mp4"
    assert_one_line_error(*run_cli("render", good, "-o", out, "--audio", audio)[::2], "a.wav")
    assert not out.exists()


@pytest.mark.parametrize("flag, value", [("--width", "0"), ("--height", "-5"),
                                         ("--width", "100000")])
def test_render_size_out_of_range(tmp_path, good, flag, value):
    code, _, err = run_cli("render", good, "-o", tmp_path / "x.png", flag, value)
    assert_one_line_error(code, err, flag)


@pytest.mark.parametrize("fps", [1e-9, 0.5, 1e9, float("nan")])
def test_motion_with_absurd_frame_rate(tmp_path, fps):
    arrays = dict(good_arrays(), mocap_framerate=np.asarray(fps))
    path = write_npz(tmp_path / "fps.npz", arrays)
    assert_one_line_error(*run_cli("render", path, "-o", tmp_path / "x.png")[::2], "frame rate")


def test_output_under_proc(tmp_path, good):
    if not _gl_available():
        pytest.skip("no offscreen OpenGL")
    code, _, err = run_cli("render", good, "-o", "/proc/elgar-phys-test.png")
    assert_one_line_error(code, err, "/proc/elgar-phys-test.png")


@pytest.mark.parametrize("command", ["check --json", "check --plot", "render -o", "refine -o"])
def test_output_naming_an_existing_folder(tmp_path, good, command):
    name, flag = command.split()
    folder = tmp_path / ("out.npz" if name == "refine" else "out.png")
    folder.mkdir()
    argv = [name, good, flag, folder] + (["--no-mujoco"] if name == "check" else [])
    code, _, err = run_cli(*argv)
    assert code == 2 and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert files_in(folder) == []


def test_refine_of_1e30_rad(tmp_path):
    arrays = good_arrays()
    arrays["poses"] = np.full_like(arrays["poses"], 1e30)
    path = write_npz(tmp_path / "rad.npz", arrays)
    code, _, err = run_cli("refine", path, "-o", tmp_path / "out.npz", "--steps", "1")
    assert_one_line_error(code, err, "poses")
    assert not (tmp_path / "out.npz").exists()


# --- caches -----------------------------------------------------------------------------------

def test_truncated_f0_cache_is_a_miss(tmp_path):
    from elgar_phys.audio.f0 import PitchConfig, pitch_track

    audio = _wav(tmp_path / "a.wav", 0.3 * np.sin(2 * np.pi * 220 * np.arange(8000) / 16000))
    cache = tmp_path / "cache"
    config = PitchConfig(model="tiny")
    first = pitch_track(audio, config, cache_dir=cache)
    (file,) = cache.glob("*.npz")
    file.write_bytes(file.read_bytes()[: file.stat().st_size // 2])
    again = pitch_track(audio, config, cache_dir=cache)  # a miss: recomputed and rewritten
    np.testing.assert_array_equal(first.f0_hz, again.f0_hz)
    third = pitch_track(audio, config, cache_dir=cache)
    np.testing.assert_array_equal(first.f0_hz, third.f0_hz)
    file.write_bytes(b"garbage")
    np.testing.assert_array_equal(pitch_track(audio, config, cache_dir=cache).f0_hz,
                                  first.f0_hz)


# --- small ones -------------------------------------------------------------------------------

def test_complex_arrays_are_refused(tmp_path):
    arrays = dict(good_arrays(), poses=good_arrays()["poses"] * (1 + 1j))
    with pytest.raises(MotionError, match="complex"):
        load_motion(write_npz(tmp_path / "c.npz", arrays))


def test_bow_vector_times_1e200_stays_a_unit_vector(tmp_path):
    arrays = good_arrays()
    arrays["bow_dir"] = arrays["bow_dir"] * 1e200
    m = load_motion(write_npz(tmp_path / "b.npz", arrays))
    np.testing.assert_allclose(np.linalg.norm(m.bow_dir, axis=1), 1.0)
    np.testing.assert_allclose(m.bow_dir, good_arrays()["bow_dir"], atol=1e-12)
    arrays["bow_dir"] = np.zeros_like(arrays["bow_dir"])
    with pytest.raises(MotionError, match="zero vector"):
        load_motion(write_npz(tmp_path / "z.npz", arrays))


@pytest.mark.parametrize("gender", ["male\n", "\x1b[31mred", "a" * 1000])
def test_gender_with_control_characters_or_too_long(tmp_path, gender):
    arrays = dict(good_arrays(), gender=np.asarray(gender))
    code, out, err = run_cli("info", write_npz(tmp_path / "g.npz", arrays))
    assert_one_line_error(code, err, "gender")
    assert "\x1b" not in err and out == ""


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_outputs_honour_the_umask(tmp_path, umask):
    m = load_motion(demo_motion_path()).slice(0, 4)
    before = os.umask(umask)
    try:
        path = save_motion(m, tmp_path / "m.npz")
        text = atomic.write_text(tmp_path / "t.txt", "x")
    finally:
        os.umask(before)
    for p in (path, text):
        assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~umask
    assert files_in(tmp_path) == ["m.npz", "t.txt"]


def test_failed_write_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError), atomic.atomic_open(tmp_path / "x.json", "w") as f:
        f.write("half")
        raise RuntimeError("interrupted")
    assert files_in(tmp_path) == []


def test_concurrent_png_writers_never_show_a_truncated_file(tmp_path):
    """Two writers of one PNG path through the atomic helper (what render_png uses), and a
    reader: every read sees a whole image, no write fails."""
    import imageio.v3 as iio

    path = tmp_path / "still.png"
    images = [np.full((64, 64, 3), v, dtype=np.uint8) for v in (10, 200)]
    atomic.write_with(path, lambda tmp: iio.imwrite(tmp, images[0], extension=".png"))
    errors: list[BaseException] = []
    stop = threading.Event()

    def writer(image):
        try:
            for _ in range(60):
                atomic.write_with(path, lambda tmp: iio.imwrite(tmp, image, extension=".png"))
        except BaseException as err:  # noqa: BLE001 - reported below
            errors.append(err)

    def reader(seen: list):
        while not stop.is_set():
            seen.append(iio.imread(path).shape)

    seen: list = []
    threads = [threading.Thread(target=writer, args=(im,)) for im in images]
    read = threading.Thread(target=reader, args=(seen,))
    read.start()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    stop.set()
    read.join()
    assert not errors, errors
    assert seen and all(s == (64, 64, 3) for s in seen)
    assert files_in(tmp_path) == ["still.png"]


def test_render_png_goes_through_the_atomic_helper(tmp_path, good, monkeypatch):
    if not _gl_available():
        pytest.skip("no offscreen OpenGL")
    calls = []
    real = atomic.write_with
    monkeypatch.setattr(atomic, "write_with", lambda p, w: calls.append(p) or real(p, w))
    code, _, err = run_cli("render", good, "-o", tmp_path / "x.png", "--width", "64",
                           "--height", "48")
    assert code == 0, err
    assert calls == [tmp_path / "x.png"] and files_in(tmp_path) == ["x.png"]


def test_training_log_and_config_are_written_atomically(tmp_path, monkeypatch):
    from elgar_phys.model import train

    written = []
    real = atomic.write_text
    monkeypatch.setattr(atomic, "write_text", lambda p, t: written.append(Path(p).name)
                        or real(p, t))
    log = tmp_path / "log.jsonl"
    log.write_text("".join(json.dumps({"step": s}) + "\n" for s in (10, 20, 30)))
    train.JsonLog(log, resume_step=20, enabled=True)
    assert written == ["log.jsonl"]
    assert [json.loads(x)["step"] for x in log.read_text().splitlines()] == [10, 20]
    source = Path(train.__file__).read_text()
    assert '(out / "train_config.json").write_text' not in source


def test_no_tracebacks_for_the_listed_motion_cases(tmp_path):
    """format_version 'abc', NaN or Inf; complex; 1e30 rad: one line, exit 2, for info."""
    cases = {"fv_abc": dict(format_version=np.asarray("abc")),
             "fv_nan": dict(format_version=np.asarray(np.nan)),
             "fv_inf": dict(format_version=np.asarray(np.inf)),
             "rad": dict(poses=np.full((FRAMES, 165), 1e30)),
             "betas": dict(betas=np.full(10, 1e9))}
    for name, change in cases.items():
        path = write_npz(tmp_path / f"{name}.npz", dict(good_arrays(), **change))
        assert_one_line_error(*run_cli("info", path)[::2])


# --- small promises ---------------------------------------------------------------------------

@pytest.mark.skipif(__import__("torch").cuda.is_available(), reason="this machine has CUDA")
@pytest.mark.parametrize("argv", [["generate", "-o", "{out}/m.npz"],
                                  ["generate", "--refine", "-o", "{out}/m.npz"],
                                  ["normalize", "{good}", "-o", "{out}/m.npz"]])
@pytest.mark.parametrize("device", ["cuda", "cuda:1", "tpu", "nonsense"])
def test_a_device_the_machine_lacks_is_one_line(tmp_path, good, argv, device):
    args = [a.format(out=tmp_path, good=good) for a in argv] + ["--device", device]
    code, _, err = run_cli(*args)
    assert_one_line_error(code, err, f"--device {device}")
    assert files_in(tmp_path) == []


@pytest.mark.parametrize("suffix", [".gif", ".xyz", ".webm", ""])
def test_render_to_a_format_it_cannot_write_is_one_line(tmp_path, good, suffix):
    code, _, err = run_cli("render", good, "-o", tmp_path / f"x{suffix}")
    assert_one_line_error(code, err, ".mp4")
    assert files_in(tmp_path) == []


def test_a_recording_of_a_second_or_less_warns(tmp_path):
    audio = _wav(tmp_path / "short.wav", 0.3 * np.sin(2 * np.pi * 220 * np.arange(12000) / 16000))
    code, _, err = run_cli("generate", audio, "-o", tmp_path / "m.npz", "--steps", "2")
    assert code in (0, 1), err
    assert "warning: the recording lasts 0.77 s: too short" in err
    assert (tmp_path / "m.npz").is_file()


@pytest.mark.parametrize("name", ["concat:a.wav|b.wav", "http:x.m4a", "-i.m4a", "a b.m4a"])
def test_the_ffmpeg_fallback_reads_local_files_only(tmp_path, monkeypatch, name):
    """A file name that looks like a protocol or an option reaches ffmpeg as `file:` + its
    absolute path, behind a whitelist of the file protocol."""
    from elgar_phys.audio import decode

    path = tmp_path / name
    path.write_bytes(b"\x00" * 64)
    seen: list[list[str]] = []

    def fake_run(cmd, **kwargs):
        seen.append(list(cmd))
        return subprocess.CompletedProcess(cmd, 1, b"", b"Invalid data found")

    monkeypatch.setattr(decode.subprocess, "run", fake_run)
    monkeypatch.setattr(decode, "_ffmpeg_exe", lambda path, reason: "ffmpeg")
    with pytest.raises(decode.AudioError):
        decode._read_ffmpeg(path, 16000, None, "not a sound file")
    cmd = seen[0]
    i = cmd.index("-i")
    assert cmd[i + 1] == f"file:{path.resolve()}"
    assert cmd[cmd.index("-protocol_whitelist") + 1] == "file"
    assert cmd.index("-protocol_whitelist") < i


def test_view_without_a_display_is_one_line_and_leaves_nothing(tmp_path, good, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli("view", good)
    assert_one_line_error(code, err, "no display")
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
