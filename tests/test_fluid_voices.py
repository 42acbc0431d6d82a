"""Sampled cellos (FluidSynth): the MIDI follows the plan note for note; the sound plays the
written pitch; the plain voice prefers the training fonts."""

from __future__ import annotations

import io
import shutil

import mido
import numpy as np
import pytest

from elgar_phys.synth import fluid
from elgar_phys.synth.etudes import etude_score
from elgar_phys.synth.plan import plan_performance
from elgar_phys.synth.sound import render_audio
from elgar_phys.synth.voice_policy import soundfont_role

SR = 16000
HAVE_FLUIDSYNTH = shutil.which("fluidsynth") is not None


def _plan(name="repeated_notes"):
    return plan_performance(etude_score(name), 30.0)


def _messages(data: bytes) -> list[tuple[float, mido.Message]]:
    midi = mido.MidiFile(file=io.BytesIO(data))
    out, now = [], 0.0
    for msg in midi:  # iterating a MidiFile yields times in seconds
        now += msg.time
        if not msg.is_meta:
            out.append((now, msg))
    return out


def test_midi_note_ons_at_the_plan_onsets():
    plan = _plan()
    c = plan.controls
    data = fluid.controls_to_midi(c, fluid.draw_variation(np.random.default_rng(0)), seed=1)
    msgs = _messages(data)
    ons = [(t, m) for t, m in msgs if m.type == "note_on" and m.velocity > 0]
    starts = np.flatnonzero(c.note_on & c.sounding)
    assert len(ons) == len(starts)
    expected = np.maximum(starts - 0.5, 0) / c.fps
    assert np.abs(np.array([t for t, _ in ons]) - expected).max() < 2e-3
    written = [plan.notes[plan.note_index[s]].pitch for s in starts]
    assert [m.note for _, m in ons] == written
    # Each note ends before (or as) the next starts: one sounding note at a time.
    sounding = set()
    for _, m in msgs:
        if m.type == "note_on" and m.velocity > 0:
            assert not sounding
            sounding.add(m.note)
        elif m.type in ("note_off", "note_on"):
            sounding.discard(m.note)
    assert not sounding


def test_midi_controls_program_bend_range_loudness_and_no_effects():
    c = _plan("dynamics").controls
    msgs = [m for _, m in _messages(fluid.controls_to_midi(
        c, fluid.draw_variation(np.random.default_rng(0)), seed=0))]
    assert [m.program for m in msgs if m.type == "program_change"] == [fluid.CELLO_PROGRAM]
    cc = [(m.control, m.value) for m in msgs if m.type == "control_change"]
    assert (6, fluid.FluidConfig().bend_range_semitones) in cc and (101, 0) in cc
    assert (91, 0) in cc and (93, 0) in cc
    expression = [v for k, v in cc if k == 11]
    assert max(expression) - min(expression) > 40  # pp .. ff hairpins reach CC 11
    assert sum(m.type == "pitchwheel" for m in msgs) > 10 * c.sounding.sum() / c.fps


def test_vibrato_and_slides_are_bends_around_the_written_key():
    plan = _plan("vibrato")
    msgs = [m for _, m in _messages(fluid.controls_to_midi(
        plan.controls, fluid.draw_variation(np.random.default_rng(0)), seed=2))]
    bends = np.array([m.pitch for m in msgs if m.type == "pitchwheel"])
    cents = bends / 8192 * fluid.FluidConfig().bend_range_semitones * 100
    assert np.quantile(np.abs(cents), 0.9) < 60  # within the note, vibrated ...
    assert np.quantile(np.abs(cents), 0.5) > 3
    assert np.abs(cents).max() > 150  # ... and a shift's slide at a note's end


def test_seed_varies_the_reading_not_the_notes():
    c = _plan().controls
    a = fluid.controls_to_midi(c, fluid.draw_variation(np.random.default_rng(1)), seed=1)
    b = fluid.controls_to_midi(c, fluid.draw_variation(np.random.default_rng(2)), seed=2)
    assert a == fluid.controls_to_midi(c, fluid.draw_variation(np.random.default_rng(1)), seed=1)
    assert a != b

    def notes(data):
        return [(round(t, 3), m.note) for t, m in _messages(data)
                if m.type == "note_on" and m.velocity > 0]

    assert notes(a) == notes(b)


def test_slurred_note_changes_attack_softer():
    plan = _plan("slow_legato")
    v = fluid.draw_variation(np.random.default_rng(0))
    ons = [m for _, m in _messages(fluid.controls_to_midi(plan.controls, v, seed=0))
           if m.type == "note_on" and m.velocity > 0]
    spans = fluid._note_spans(plan.controls)
    slurred = [s for _, _, s in spans]
    assert any(slurred) and not all(slurred)
    loud = plan.controls.loudness[[a for a, _, _ in spans]]
    first = [o.velocity for o, s in zip(ons, slurred, strict=True) if not s]
    later = [o.velocity for o, s in zip(ons, slurred, strict=True) if s]
    assert np.mean(later) < np.mean(first) or np.mean(loud[slurred]) > np.mean(loud)


def test_unknown_font_is_unavailable():
    with pytest.raises(fluid.VoiceUnavailable, match="no such file"):
        fluid.soundfont_path("/nonexistent/font.sf2")


def test_plain_voice_prefers_a_training_font(monkeypatch):
    monkeypatch.delenv("ELGAR_SOUNDFONT", raising=False)
    setup = fluid.fluidsynth_setup()
    if setup is None or not any(fluid.available_soundfonts().get(n)
                                for n in fluid.TRAINING_SOUNDFONTS):
        pytest.skip("fluidsynth or a training soundfont is not installed")
    assert soundfont_role(setup[1]) == "training"


def _need(font: str) -> None:
    if not HAVE_FLUIDSYNTH or font not in fluid.available_soundfonts():
        pytest.skip(f"fluidsynth or soundfont {font} is not installed")


@pytest.mark.parametrize("font", ["timgm6mb", "csound_gm", "opl3"])
def test_training_fonts_sound_the_written_pitch(font):
    _need(font)
    from elgar_phys.synth.phrases import f0_recovery

    c = _plan("slow_legato").controls
    y = render_audio(c, SR, f"sf:{font}", seed=4)
    assert y.shape == (round(len(c) * SR / c.fps),) and np.abs(y).max() > 0.05
    assert np.array_equal(y, render_audio(c, SR, f"sf:{font}", seed=4))
    assert f0_recovery(c, y, SR)["steady"] > 0.9


def test_sound_starts_and_stops_with_the_plan():
    _need("timgm6mb")
    plan = _plan("rests")
    c = plan.controls
    y = render_audio(c, SR, "sf:timgm6mb", seed=0)
    hop = SR / c.fps
    rms = np.array([np.sqrt(np.mean(y[int(t * hop):int((t + 1) * hop)] ** 2))
                    for t in range(len(c))])
    silent = ~np.convolve(c.sounding, np.ones(13), "same").astype(bool)  # 6 frames from sound
    assert silent.any()
    assert rms[silent].max() < 0.1 * np.median(rms[c.sounding])
