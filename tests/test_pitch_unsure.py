"""Frames the check's tracker calls voiced with low confidence are marked unsure and left out of
the pitch figures, not guessed."""

from __future__ import annotations

import numpy as np
import pytest

from elgar_phys.audio import f0 as audio
from elgar_phys.audio import targets
from elgar_phys.audio.f0 import PitchConfig, PitchTrack
from elgar_phys.synth.sound import write_wav


@pytest.fixture
def track_with_a_doubtful_stretch(monkeypatch, tmp_path):
    """A 2-s recording whose track reads A3 throughout, with confidence 0.6 in frames 20-29 and
    0.4 (unvoiced) in 40-44."""
    path = write_wav(tmp_path / "a.wav", np.zeros(32000, np.float32), 16000)
    n = 60

    def fake(path_, config=None, max_seconds=None, **kw):
        conf = np.full(n, 0.95, np.float32)
        conf[20:30], conf[40:45] = 0.6, 0.4
        voiced = conf >= 0.5
        f0 = np.where(voiced, 220.0, 0.0).astype(np.float32)
        return PitchTrack(f0, conf, voiced, 30.0, "crepe-full", "0" * 64)

    monkeypatch.setattr(audio, "pitch_track", fake)
    return path, n


def test_unsure_frames_are_unvoiced_in_the_targets(track_with_a_doubtful_stretch) -> None:
    path, n = track_with_a_doubtful_stretch
    plain = targets.targets_from_audio(path, n, 30.0, pitch_config=PitchConfig(),
                                       unsure_below=None)
    assert plain.unsure is None and plain.voiced.sum() == n - 5
    marked = targets.targets_from_audio(path, n, 30.0, pitch_config=PitchConfig(),
                                        unsure_below=0.7)
    assert np.flatnonzero(marked.unsure).tolist() == list(range(20, 30))
    assert not marked.voiced[20:30].any() and marked.voiced.sum() == n - 15
    assert np.all(marked.f0_hz[marked.voiced] == 220.0)


def test_the_report_counts_them(track_with_a_doubtful_stretch) -> None:
    from elgar_phys.check.report import format_report
    from elgar_phys.check.verdict import VerdictConfig, check_against
    from elgar_phys.motion.file import demo_motion_path, load_motion

    path, _ = track_with_a_doubtful_stretch
    motion = load_motion(demo_motion_path())
    report = check_against(motion, path, config=VerdictConfig(with_mujoco=False))
    unsure = int(report.summary["pitch_unsure_frames"])
    assert unsure == min(10, max(0, motion.num_frames - 20))
    assert f"{unsure} unsure left out" in format_report(report)
    off = check_against(motion, path, config=VerdictConfig(with_mujoco=False, unsure_below=None))
    assert "pitch_unsure_frames" not in off.summary
    assert off.summary["voiced_frames"] == report.summary["voiced_frames"] + unsure
