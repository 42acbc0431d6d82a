"""Evaluation-only soundfonts never sound a training or model-selection set."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from elgar_phys.synth import voice_policy
from elgar_phys.synth.voice_policy import (
    TRAINING_SOUNDFONTS,
    assert_training_voices,
    soundfont_role,
)

ROOT = Path(__file__).resolve().parents[1]
FLUIDR3 = Path("/usr/share/sounds/sf2/FluidR3_GM.sf2")


def _manifest(*voices: str) -> dict:
    return {"clips": [{"name": f"clip{i:03d}", "voice": v} for i, v in enumerate(voices)]}


@pytest.fixture
def fake_fonts(tmp_path, monkeypatch):
    """A fake training font and a fake evaluation font, the registry pointed at them."""
    train = tmp_path / "fonts" / "Train.sf2"
    evaluation = tmp_path / "fonts" / "Eval.sf2"
    train.parent.mkdir()
    train.write_bytes(b"RIFF training font")
    evaluation.write_bytes(b"RIFF evaluation font")
    font = voice_policy.SoundFont("faketrain", "faketrain", (str(train),),
                                  (voice_policy.file_sha256(train),))
    monkeypatch.setitem(voice_policy.TRAINING_SOUNDFONTS, "faketrain", font)
    monkeypatch.setitem(voice_policy.SOUNDFONTS, "faketrain", font)
    ev = voice_policy.SoundFont("fakeeval", "fakeeval", (str(evaluation),))
    monkeypatch.setitem(voice_policy.EVALUATION_SOUNDFONTS, "fakeeval", ev)
    monkeypatch.setitem(voice_policy.SOUNDFONTS, "fakeeval", ev)
    return train, evaluation


def test_training_fonts_are_exactly_the_three_banks():
    assert set(TRAINING_SOUNDFONTS) == {"timgm6mb", "csound_gm", "opl3"}
    for name in TRAINING_SOUNDFONTS:
        assert soundfont_role(name) == soundfont_role(f"sf:{name}") == "training"
    assert_training_voices(_manifest("bowed", "helmholtz", "waveguide", "sf:timgm6mb",
                                     "sf:csound_gm", "sf:opl3"))


@pytest.mark.parametrize("voice", ["sf:fluidr3", "sf:musescore_general", f"sf:{FLUIDR3}",
                                   "sf:somebody_elses_font"])
def test_evaluation_fonts_fail_naming_clip_and_font(voice):
    with pytest.raises(ValueError, match=r"clip001.*evaluation-only"):
        assert_training_voices(_manifest("bowed", voice))


def test_voice_lists_variants_and_soundfont_fields_are_checked():
    with pytest.raises(ValueError, match="clip007"):
        assert_training_voices({"clips": [{"name": "clip007",
                                           "voices": ["bowed", "sf:opl3", "sf:fluidr3"]}]})
    with pytest.raises(ValueError, match="clip002"):
        assert_training_voices({"clips": [{"name": "clip002", "voice": "bowed", "variants": [
            {"voice": "sf:musescore_general", "features": "x.npy"}]}]})
    with pytest.raises(ValueError, match="evaluation-only"):
        assert_training_voices({"clips": [{"name": "c", "soundfont": str(FLUIDR3)}]})
    with pytest.raises(ValueError, match="evaluation-only"):
        assert_training_voices({"variant_voices": ["sf:fluidr3"], "clips": []})


def test_file_role_is_by_content_not_by_name(fake_fonts, tmp_path):
    train, evaluation = fake_fonts
    assert soundfont_role(train) == "training"
    assert soundfont_role(evaluation) == "evaluation"
    # An evaluation font copied or linked under a training font's name stays evaluation-only.
    disguised = tmp_path / "TimGM6mb.sf2"
    shutil.copy(evaluation, disguised)
    link = tmp_path / "sf_GMbank.sf2"
    link.symlink_to(evaluation)
    for path in (disguised, link):
        assert soundfont_role(path) == "evaluation"
        with pytest.raises(ValueError, match="evaluation-only"):
            assert_training_voices(_manifest(f"sf:{path}"))
    # A copy of a training font is that font.
    copy = tmp_path / "renamed.sf2"
    shutil.copy(train, copy)
    assert soundfont_role(copy) == "training"
    assert_training_voices(_manifest(f"sf:{copy}", "sf:faketrain"))
    with pytest.raises(ValueError, match="fakeeval"):
        assert_training_voices(_manifest("sf:fakeeval"))


def test_training_name_with_a_different_file_is_not_installed(fake_fonts, monkeypatch):
    train, evaluation = fake_fonts
    font = voice_policy.SoundFont("faketrain", "faketrain", (str(evaluation),),
                                  (voice_policy.file_sha256(train),))
    monkeypatch.setitem(voice_policy.SOUNDFONTS, "faketrain", font)
    monkeypatch.setitem(voice_policy.TRAINING_SOUNDFONTS, "faketrain", font)
    assert voice_policy.installed_soundfont("faketrain") is None


@pytest.mark.skipif(not FLUIDR3.is_file(), reason="FluidR3_GM.sf2 is not installed")
def test_real_fluidr3_copy_under_another_name_fails(tmp_path):
    copy = tmp_path / "TimGM6mb.sf2"
    copy.symlink_to(FLUIDR3)
    assert soundfont_role(FLUIDR3) == soundfont_role(copy) == "evaluation"
    with pytest.raises(ValueError, match="evaluation-only"):
        assert_training_voices(_manifest(f"sf:{copy}"))


def test_installed_training_fonts_match_their_hashes():
    for name in TRAINING_SOUNDFONTS:
        path = voice_policy.installed_soundfont(name)
        if path is not None:
            assert soundfont_role(path) == "training"


def test_plain_fluidsynth_voice_is_judged_by_its_font(monkeypatch, fake_fonts):
    train, evaluation = fake_fonts
    monkeypatch.setenv(voice_policy.SOUNDFONT_ENV, str(evaluation))
    with pytest.raises(ValueError, match="fluidsynth"):
        assert_training_voices(_manifest("fluidsynth"))
    monkeypatch.setenv(voice_policy.SOUNDFONT_ENV, str(train))
    assert_training_voices(_manifest("fluidsynth"))


def _committed_manifests() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files", "-z", "--", "*manifest.json"], cwd=ROOT,
                             capture_output=True, check=True).stdout
        return [ROOT / p for p in out.decode().split("\0") if p]
    except (OSError, subprocess.CalledProcessError):  # not a git checkout
        return [p for p in ROOT.rglob("manifest.json")
                if not {".venv", ".cache", ".git"} & set(p.relative_to(ROOT).parts)]


def test_no_committed_manifest_names_an_evaluation_font():
    for path in _committed_manifests():
        if path.is_file():
            assert_training_voices(json.loads(path.read_text()))


def test_synthetic_test_set_manifest_passes(tmp_path):
    from synthetic_dataset import make_dataset

    root = make_dataset(tmp_path / "set", clips=2, frames=30)
    assert_training_voices(json.loads((root / "manifest.json").read_text()))
