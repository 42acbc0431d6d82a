"""One check path: `generate` (plain and --refine) and `check --audio` report the same figures
for the same motion and recording."""

from __future__ import annotations

import json

import numpy as np
import pytest

from elgar_phys.cli import main
from elgar_phys.pipeline.generate import demo_audio_path
from elgar_phys.synth.sound import render_audio, write_wav


def _phrase_recording(path):
    from elgar_phys.synth.phrases import PhraseNote, controls_from_notes

    notes = [PhraseNote(146.83, 0.8, 0.6, 1), PhraseNote(196.0, 0.7, 0.7, -1),
             PhraseNote(0.0, 0.3), PhraseNote(110.0, 1.2, 0.5, 1)]
    return write_wav(path, render_audio(controls_from_notes(notes), 16000, "helmholtz", 3),
                     16000)


def _both_reports(tmp_path, audio, refine: bool) -> tuple[dict, dict]:
    motion, generated, checked = (tmp_path / "m.npz", tmp_path / "g.json",
                                  tmp_path / "c.json")
    argv = ["generate", str(audio), "-o", str(motion), "--steps", "2", "--json", str(generated)]
    if refine:
        argv += ["--refine", "--refine-steps", "4"]
    assert main(argv) == 0
    code = main(["check", str(motion), "--audio", str(audio), "--json", str(checked)])
    assert code in (0, 1)
    return json.loads(generated.read_text()), json.loads(checked.read_text())


@pytest.mark.parametrize("refine", [False, True])
@pytest.mark.parametrize("source", ["demo", "phrase"])
def test_generate_and_check_print_the_same_report(tmp_path, source, refine):
    audio = demo_audio_path() if source == "demo" else _phrase_recording(tmp_path / "p.wav")
    generated, checked = _both_reports(tmp_path, audio, refine)
    assert generated["summary"]["pitch_source"].startswith("audio:crepe-full")
    assert generated == checked


def test_the_real_recording_gets_the_same_report_from_both(tmp_path, spd_dir):
    audio = spd_dir / "cello01.wav"
    if not audio.is_file():
        pytest.skip("the real recording is not beside the checkout")
    generated, checked = _both_reports(tmp_path, audio, refine=False)
    assert generated == checked
    assert np.isfinite(generated["summary"]["implied_pitch_accuracy"])


@pytest.mark.parametrize("pitch", ["check", "features"])
def test_the_projection_plays_the_pitch_it_is_told(tmp_path, pitch):
    from elgar_phys.pipeline.generate import GenerateConfig, generate_detailed

    audio = _phrase_recording(tmp_path / "p.wav")
    result = generate_detailed(audio, config=GenerateConfig(steps=2, refine_steps=2,
                                                            refine_pitch=pitch), refine=True)
    source = result.targets.source
    assert source.startswith("audio:crepe-full") if pitch == "check" else source == "features f0"
    assert result.refine_info is not None


def test_an_unknown_refine_pitch_is_refused():
    from elgar_phys.errors import UsageError
    from elgar_phys.pipeline.generate import GenerateConfig

    with pytest.raises(UsageError, match="refine_pitch"):
        GenerateConfig(refine_pitch="audio")
