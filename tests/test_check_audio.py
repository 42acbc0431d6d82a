"""`elgar-phys check --audio` on bad, odd and long recordings: one line and exit 2, never a crash.

Choices these tests pin down: a silent recording checks fine with no voiced frame and its audio
metrics absent; a 1-sample recording is a valid (0.0 s) recording, not an error, and checks the
same way with a length warning; a wav with a header but no samples is an error.
"""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from elgar_phys import cli
from elgar_phys.motion.file import Motion, save_motion

FPS = 30.0
FRAMES = 60  # a 2.0 s motion
SR = 16000
PREFIX = "elgar-phys: error: "


@pytest.fixture(scope="module")
def motion_path(tmp_path_factory) -> Path:
    motion = Motion(poses=np.zeros((FRAMES, 165)),
                    trans=np.tile([-0.0966, 0.9055, 0.6906], (FRAMES, 1)),
                    betas=np.zeros(10), fps=FPS, bow_dir=np.tile([1.0, 0.0, 0.0], (FRAMES, 1)))
    return save_motion(motion, tmp_path_factory.mktemp("motion") / "m.npz")


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ELGAR_PHYS_CACHE", str(tmp_path / "cache"))


def tone(seconds: float, f0: float = 220.0, sr: int = SR, level: float = 0.3) -> np.ndarray:
    t = np.arange(int(round(seconds * sr))) / sr
    return (level * sum(np.sin(2 * np.pi * k * f0 * t) / k for k in range(1, 4))).astype(np.float32)


def wav(path: Path, samples: np.ndarray, sr: int = SR, subtype: str = "PCM_16") -> Path:
    sf.write(str(path), samples, sr, subtype=subtype)
    return path


def check(motion: Path, audio: Path, capfd, *extra: str) -> tuple[int, str, list[str]]:
    """Run the CLI in-process: (exit code, stdout, stderr lines). capfd also sees native prints."""
    argv = ["check", str(motion), "--audio", str(audio), "--pitch-model", "tiny", "--no-mujoco",
            "--jobs", "1", *extra]
    rc = cli.main(argv)
    out, err = capfd.readouterr()
    return rc, out, err.splitlines()


def check_json(motion: Path, audio: Path, capfd, tmp_path: Path) -> tuple[int, dict, list[str]]:
    rc, _, err = check(motion, audio, capfd, "--json", str(tmp_path / "report.json"))
    assert rc in (0, 1), err  # a verdict, not an input error
    report = json.loads((tmp_path / "report.json").read_text())
    return rc, report, err


# Bad audio: one line, exit 2 -----------------------------------------------------------------


def _wav_bytes(samples: np.ndarray, sr: int = SR) -> bytearray:
    import io

    buf = io.BytesIO()
    sf.write(buf, samples, sr, format="WAV", subtype="PCM_16")
    return bytearray(buf.getvalue())


def _bad_audio(kind: str, folder: Path) -> Path:
    """A file of the named kind of damage."""
    good = _wav_bytes(tone(0.5))
    if kind == "missing":
        return folder / "missing.wav"
    path = folder / ("bad.mp3" if kind == "text-as-mp3" else "bad.wav")
    if kind == "empty":
        data = b""
    elif kind == "random-bytes":
        data = np.random.default_rng(0).bytes(4096)
    elif kind == "truncated-header":
        data = good[:30]
    elif kind == "text-as-mp3":
        data = b"this is not audio\n" * 50
    elif kind == "unknown-codec":
        data = good
        data[20:22] = struct.pack("<H", 0x1234)  # WAVE format tag no decoder knows
    elif kind == "absurd-rate":
        data = good
        data[24:28] = struct.pack("<I", 2_000_000_001)
    elif kind == "no-samples":
        data = _wav_bytes(np.zeros(0, dtype=np.float32))
    path.write_bytes(bytes(data))
    return path


@pytest.mark.parametrize("kind, words", [
    ("missing", "no such audio file"),
    ("empty", "is empty"),
    ("random-bytes", "cannot decode"),
    ("truncated-header", "cannot decode"),
    ("text-as-mp3", "cannot decode"),
    ("unknown-codec", "no decoder"),
    ("absurd-rate", "implausible sample rate"),
    ("no-samples", "holds no samples"),
])
def test_bad_audio_is_one_line_and_exit_2(motion_path, tmp_path, capfd, kind, words):
    audio = _bad_audio(kind, tmp_path)
    rc, out, err = check(motion_path, audio, capfd)
    assert rc == 2
    assert len(err) == 1, err  # no traceback, no decoder chatter on fd 2
    assert err[0].startswith(PREFIX) and words in err[0] and str(audio) in err[0]
    assert out == ""


def test_non_finite_float_wav_is_an_error(motion_path, tmp_path, capfd):
    samples = tone(1.0)
    samples[100] = np.nan
    audio = wav(tmp_path / "nan.wav", samples, subtype="FLOAT")
    rc, _, err = check(motion_path, audio, capfd)
    assert rc == 2 and len(err) == 1 and "non-finite" in err[0]


# Odd but valid audio ------------------------------------------------------------------------


def test_silent_recording_leaves_the_pitch_unmeasured_and_fails(motion_path, tmp_path, capfd):
    """No playable pitch: the pitch figures are "not measured" (null in JSON), one warning line
    says so, and the verdict fails on it rather than passing on pitch it never saw."""
    audio = wav(tmp_path / "silent.wav", np.zeros(FRAMES * SR // 30, dtype=np.float32))
    _, report, err = check_json(motion_path, audio, capfd, tmp_path)
    assert err == [f"warning: {audio}: no playable pitch found (0.0% voiced frames): the pitch "
                   "figures are not measured and the check fails"]
    summary = report["summary"]
    assert summary["voiced_frames"] == 0
    for key in ("fcd_mm", "bsd_mm", "implied_pitch_accuracy", "string_agreement"):
        assert summary[key] is None  # NaN in the report, null in JSON
    assert not any(f.startswith(("fcd", "bsd", "implied", "string")) for f in report["failures"])
    assert any(f.startswith("no pitch measured") for f in report["failures"])


def test_one_sample_recording_is_valid_and_warns(motion_path, tmp_path, capfd):
    audio = wav(tmp_path / "one.wav", np.full(1, 0.5, dtype=np.float32))
    _, report, err = check_json(motion_path, audio, capfd, tmp_path)
    assert report["summary"]["voiced_frames"] == 0
    assert err[0] == (f"warning: {audio} lasts 0.0 s, {motion_path} 2.0 s: "
                      "audio metrics use the 0.0 s overlap")
    assert len(err) == 2 and "no playable pitch found" in err[1]


def test_truncated_data_decodes_what_is_there(motion_path, tmp_path, capfd):
    audio = tmp_path / "cut.wav"
    audio.write_bytes(bytes(_wav_bytes(tone(2.0))[:44 + 2 * SR]))  # header + 1.0 s of 16-bit
    _, report, err = check_json(motion_path, audio, capfd, tmp_path)
    assert err == [f"warning: {audio} lasts 1.0 s, {motion_path} 2.0 s: "
                   "audio metrics use the 1.0 s overlap"]
    assert 20 <= report["summary"]["voiced_frames"] <= 30


# Lengths that differ ------------------------------------------------------------------------


def test_shorter_recording_leaves_the_rest_unvoiced(motion_path, tmp_path, capfd):
    audio = wav(tmp_path / "short.wav", tone(1.0))
    _, report, err = check_json(motion_path, audio, capfd, tmp_path)
    assert err == [f"warning: {audio} lasts 1.0 s, {motion_path} 2.0 s: "
                   "audio metrics use the 1.0 s overlap"]
    f0 = np.asarray(report["series"]["f0_hz"])
    assert len(f0) == FRAMES and np.all(f0[30:] == 0) and (f0[:30] > 0).mean() > 0.8


def test_longer_recording_uses_the_motion_span(motion_path, tmp_path, capfd):
    audio = wav(tmp_path / "long.wav", tone(3.5))
    _, report, err = check_json(motion_path, audio, capfd, tmp_path)
    assert err == [f"warning: {audio} lasts 3.5 s, {motion_path} 2.0 s: "
                   "audio metrics use the 2.0 s overlap"]
    assert len(report["series"]["f0_hz"]) == FRAMES
    assert report["summary"]["voiced_frames"] > 0.8 * FRAMES


def test_lengths_within_one_frame_do_not_warn(motion_path, tmp_path, capfd):
    audio = wav(tmp_path / "near.wav", tone(2.0 + 0.9 / FPS))
    rc, _, err = check(motion_path, audio, capfd)
    assert rc in (0, 1) and err == []


# A 2-hour recording -------------------------------------------------------------------------


@pytest.fixture
def two_hour_wav(tmp_path) -> Path:
    """7200 s of a quiet 220 Hz tone, 8 kHz 16-bit mono (115 MB), written a minute at a time."""
    path, sr = tmp_path / "two_hours.wav", 8000
    minute = np.round(0.05 * 32767 * np.sin(2 * np.pi * 220 * np.arange(60 * sr) / sr))
    with sf.SoundFile(str(path), "w", samplerate=sr, channels=1, subtype="PCM_16") as fh:
        for _ in range(120):  # 220 Hz fits a whole number of periods in a minute: seamless
            fh.write(minute.astype(np.int16))
    yield path
    path.unlink(missing_ok=True)


# Runs the check in a child and reports that child's peak RSS, isolated from whatever other
# children the test process has had.
_MEASURE = """
import json, resource, subprocess, sys, time
start = time.perf_counter()
proc = subprocess.run(sys.argv[1:], capture_output=True, text=True)
print(json.dumps({"rc": proc.returncode, "stderr": proc.stderr,
                  "seconds": time.perf_counter() - start,
                  "rss_kib": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss}))
"""


def test_two_hour_recording_costs_only_the_overlap(motion_path, two_hour_wav, tmp_path):
    report = tmp_path / "report.json"
    check_cmd = [sys.executable, "-c", "import sys; from elgar_phys.cli import main; "
                 "sys.exit(main(sys.argv[1:]))", "check", str(motion_path), "--audio",
                 str(two_hour_wav), "--pitch-model", "tiny", "--no-mujoco", "--json", str(report)]
    run = json.loads(subprocess.run([sys.executable, "-c", _MEASURE, *check_cmd],
                                    capture_output=True, text=True, check=True).stdout)
    print(f"2-hour check: {run['seconds']:.1f} s, peak RSS {run['rss_kib'] / 1024:.0f} MiB")
    assert run["rc"] in (0, 1), run["stderr"]
    assert run["stderr"].splitlines() == [
        f"warning: {two_hour_wav} lasts 7200.0 s, {motion_path} 2.0 s: "
        "audio metrics use the 2.0 s overlap"]
    assert json.loads(report.read_text())["summary"]["voiced_frames"] > 0.8 * FRAMES
    assert run["rss_kib"] < 1.5 * 1024**2  # the whole file decoded and tracked is far more
    assert run["seconds"] < 30.0  # CREPE and Viterbi over 2 hours would take minutes


def test_folder_of_motions_checks_in_parallel(tmp_path, capsys):
    """Several motions in one call, two worker processes; the JSON holds a report for each."""
    import json
    import shutil

    from elgar_phys.cli import main
    from elgar_phys.motion.file import demo_motion_path

    folder = tmp_path / "many"
    folder.mkdir()
    for name in ("a.npz", "b.npz"):
        shutil.copyfile(demo_motion_path(), folder / name)
    out = tmp_path / "r.json"
    code = main(["check", str(folder), "--jobs", "2", "--no-mujoco", "--json", str(out)])
    assert code == 0, capsys.readouterr().err
    reports = json.loads(out.read_text())["reports"]
    assert sorted(r["name"] for r in reports) == ["a.npz", "b.npz"]
    assert all(r["passed"] for r in reports)
    assert "2/2 motions pass" in capsys.readouterr().out
