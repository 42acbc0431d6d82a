"""`generate DIR|list.txt -o OUTDIR`: one model for many recordings, resumable, failures kept
to their file."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from tiny_checkpoint import save_tiny_checkpoint

from elgar_phys.audio.features import FeatureSpec, num_feature_frames
from elgar_phys.cli import main
from elgar_phys.motion.file import load_motion
from elgar_phys.synth.sound import write_wav

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]
SR = 16000


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return save_tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny", FeatureSpec(),
                                window=60, motion_std=0.02)


@pytest.fixture(autouse=True)
def own_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("ELGAR_PHYS_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))


def _tone(path: Path, hz: float, seconds: float) -> Path:
    t = np.arange(int(seconds * SR)) / SR
    tone = sum(0.2 / k * np.sin(2 * np.pi * k * hz * t) for k in (1, 2, 3))
    return write_wav(path, tone, SR)


def _recordings(folder: Path, seconds=(1.2, 1.5)) -> list[Path]:
    folder.mkdir(exist_ok=True)
    notes = (220.0, 146.83, 196.0, 293.66)
    return [_tone(folder / f"take{i}.wav", notes[i % 4], s) for i, s in enumerate(seconds)]


def _argv(source: Path, out: Path, checkpoint: Path, *extra: str) -> list[str]:
    return ["generate", str(source), "-o", str(out), "--checkpoint", str(checkpoint),
            "--steps", "2", *extra]


def test_a_folder_with_an_unreadable_file_reports_every_file_and_resumes(checkpoint, tmp_path,
                                                                         capsys, monkeypatch):
    from elgar_phys.audio.f0 import crepe_model
    from elgar_phys.model import checkpoint as checkpoints

    src = tmp_path / "in"
    good = _recordings(src)
    (src / "broken.wav").write_bytes(b"RIFF but not audio")
    out = tmp_path / "out"
    loads = []
    real_load = checkpoints.load_checkpoint
    monkeypatch.setattr(checkpoints, "load_checkpoint",
                        lambda *a, **k: loads.append(a) or real_load(*a, **k))
    crepe_before = crepe_model.cache_info().misses
    assert main(_argv(src, out, checkpoint, "--no-mujoco")) == 1  # one recording unreadable
    # One model load; at most one load of each CREPE network (the features' and the check's).
    assert len(loads) == 1 and crepe_model.cache_info().misses - crepe_before <= 2
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert lines[0].startswith("[1/3] broken.wav  ERROR")
    assert lines[1].startswith("[2/3] take0.wav ->") and "implied pitch" in lines[1]
    assert "3 recordings: " in lines[-1] and "1 unreadable" in lines[-1]
    assert "broken.wav" in captured.err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["counts"]["error"] == 1
    assert summary["counts"]["passed"] + summary["counts"]["failed"] == 2
    for wav, seconds in zip(good, (1.2, 1.5), strict=True):
        motion = load_motion(out / f"{wav.stem}.npz")
        assert motion.num_frames == num_feature_frames(int(seconds * SR), SR, 30.0)
        record = json.loads((out / f"{wav.stem}.json").read_text())
        assert record["check"]["name"] == f"{wav.stem}.npz"
        assert record["result"]["status"] in ("passed", "failed")
    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}

    assert main(_argv(src, out, checkpoint, "--no-mujoco")) == 1
    again = capsys.readouterr().out.splitlines()
    assert [line.split()[1] for line in again if line.endswith("done earlier)")] == \
        ["take0.wav", "take1.wav"]
    assert "2 done earlier" in again[-1]
    assert all(stamps[f"{w.stem}.npz"] == (out / f"{w.stem}.npz").stat().st_mtime_ns
               for w in good)
    # Other settings make other motions: nothing is taken as done.
    assert main(_argv(src, out, checkpoint, "--no-mujoco", "--seed", "1")) == 1
    assert "done earlier" not in capsys.readouterr().out


def test_a_list_of_recordings_and_arguments_a_batch_cannot_use(checkpoint, tmp_path, capsys):
    src = tmp_path / "in"
    wavs = _recordings(src, seconds=(1.2,))
    listing = tmp_path / "list.txt"
    listing.write_text(f"# takes\n\nin/{wavs[0].name}\n")
    out = tmp_path / "out"
    assert main(_argv(listing, out, checkpoint, "--no-check")) == 0
    assert "written" in capsys.readouterr().out and (out / "take0.npz").is_file()

    (tmp_path / "other").mkdir()
    _tone(tmp_path / "other" / "take0.flac", 220.0, 1.0)
    clash = tmp_path / "clash.txt"
    clash.write_text("in/take0.wav\nother/take0.flac\n")
    empty = tmp_path / "empty"
    empty.mkdir()
    for argv, message in (
            (_argv(clash, out, checkpoint), "would both be written"),
            (_argv(empty, out, checkpoint), "holds no recordings"),
            (_argv(src, wavs[0], checkpoint), "writes into a folder"),
            (_argv(src, out, checkpoint, "--jobs", "0"), "--jobs must be at least 1"),
            (_argv(src, out, checkpoint, "--json", str(tmp_path / "r.json")), "--json"),
            (["generate", str(wavs[0]), "-o", str(tmp_path / "m.npz"), "--jobs", "2"],
             "--jobs applies to a folder")):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and "\n" not in err


def test_jobs_give_the_motions_of_one_process(checkpoint, tmp_path, capsys):
    src = tmp_path / "in"
    wavs = _recordings(src)
    assert main(_argv(src, tmp_path / "one", checkpoint, "--no-check")) == 0
    assert main(_argv(src, tmp_path / "two", checkpoint, "--no-check", "--jobs", "2")) == 0
    for w in wavs:
        a = load_motion(tmp_path / "one" / f"{w.stem}.npz")
        b = load_motion(tmp_path / "two" / f"{w.stem}.npz")
        assert np.array_equal(a.poses, b.poses)


def test_recordings_sampled_together_give_the_motions_of_one_at_a_time(checkpoint, tmp_path):
    """--together shares the denoiser's batches; each motion is still the one it gets alone,
    a silent recording still rests and an unreadable one is still reported by name."""
    src = tmp_path / "in"
    wavs = _recordings(src, seconds=(1.2, 2.5, 1.5))
    write_wav(src / "silence.wav", np.zeros(SR), SR)
    (src / "broken.wav").write_bytes(b"RIFF....WAVEfmt not really")
    assert main(_argv(src, tmp_path / "one", checkpoint, "--no-check", "--together", "1")) == 1
    assert main(_argv(src, tmp_path / "all", checkpoint, "--no-check", "--together", "8")) == 1
    for w in [*wavs, src / "silence.wav"]:
        a = load_motion(tmp_path / "one" / f"{w.stem}.npz")
        b = load_motion(tmp_path / "all" / f"{w.stem}.npz")
        np.testing.assert_allclose(b.poses, a.poses, atol=1e-4)
        np.testing.assert_allclose(b.bow_dir, a.bow_dir, atol=1e-4)
    summary = json.loads((tmp_path / "all" / "summary.json").read_text())
    assert [f["status"] for f in summary["files"] if "broken" in f["input"]] == ["error"]


def test_refined_recordings_sampled_together_are_refined_as_alone(checkpoint, tmp_path):
    """--refine (the projection alone, unguided) lets recordings share the sampling; each is
    still projected against its own recording."""
    src = tmp_path / "in"
    wavs = _recordings(src)
    extra = ("--no-check", "--refine", "--refine-steps", "2")
    assert main(_argv(src, tmp_path / "one", checkpoint, *extra, "--together", "1")) == 0
    assert main(_argv(src, tmp_path / "two", checkpoint, *extra, "--together", "2")) == 0
    assert main(_argv(src, tmp_path / "raw", checkpoint, "--no-check", "--together", "2")) == 0
    for w in wavs:
        a = load_motion(tmp_path / "one" / f"{w.stem}.npz")
        b = load_motion(tmp_path / "two" / f"{w.stem}.npz")
        np.testing.assert_allclose(b.poses, a.poses, atol=1e-4)
        np.testing.assert_allclose(b.bow_dir, a.bow_dir, atol=1e-4)
        raw = load_motion(tmp_path / "raw" / f"{w.stem}.npz")
        assert np.abs(b.poses - raw.poses).max() > 1e-3  # the projection moved it


def test_a_run_killed_half_way_resumes_without_redoing_finished_files(checkpoint, tmp_path):
    src = tmp_path / "in"
    wavs = _recordings(src, seconds=(1.0, 3.0, 3.0, 3.0))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "elgar_phys.cli", *_argv(src, out, checkpoint, "--no-check")]
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    first = out / "take0.json"
    deadline = time.monotonic() + 120
    while not first.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    assert first.exists(), "the first recording never finished"
    finished = sorted(p.stem for p in out.glob("*.json"))
    assert len(finished) < len(wavs), "the run ended before it could be killed"
    # Only whole files are visible: every motion with its record loads.
    for stem in finished:
        load_motion(out / f"{stem}.npz")
    stamps = {s: (out / f"{s}.npz").stat().st_mtime_ns for s in finished}

    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    skipped = sorted(line.split()[1].removesuffix(".wav") for line in done.stdout.splitlines()
                     if "done earlier" in line and line.startswith("["))
    assert skipped == finished
    assert all((out / f"{s}.npz").stat().st_mtime_ns == stamps[s] for s in finished)
    assert all(load_motion(out / f"{w.stem}.npz").num_frames > 0 for w in wavs)


def test_a_record_names_the_guidance_and_steps_it_was_sampled_at(checkpoint, tmp_path):
    """Guidance and steps left to the checkpoint are recorded as its config.json says them, so
    a record matches the flags of the same values, and a checkpoint that samples otherwise
    makes the recording again."""
    import shutil

    from elgar_phys.pipeline.batch import BatchConfig
    from elgar_phys.pipeline.generate import GenerateConfig

    left_open = BatchConfig(checkpoint=checkpoint).settings()
    assert (left_open["guidance"], left_open["steps"]) == (1.5, 50)
    assert left_open == BatchConfig(GenerateConfig(guidance=1.5, steps=50),
                                    checkpoint=checkpoint).settings()
    own = shutil.copytree(checkpoint, tmp_path / "own")
    config = json.loads((own / "config.json").read_text())
    config["sampling"] = {"guidance": 0.5, "steps": 4}
    (own / "config.json").write_text(json.dumps(config))
    settings = BatchConfig(GenerateConfig(steps=2), checkpoint=own).settings()
    assert (settings["guidance"], settings["steps"]) == (0.5, 2)
