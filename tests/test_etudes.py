"""The fixed test études: playable, in range, the lengths and registers they promise."""

import numpy as np
import pytest

from elgar_phys.synth.etudes import etude_description, etude_names, etude_score
from elgar_phys.synth.plan import plan_performance
from elgar_phys.synth.score import HIGHEST_PITCH, LOWEST_PITCH


def test_at_least_twelve_distinct_etudes():
    names = etude_names()
    assert len(names) >= 12 and len(set(names)) == len(names)
    assert all(etude_description(n) for n in names)


@pytest.mark.parametrize("name", etude_names())
def test_etude_plays_in_range_and_length(name):
    score = etude_score(name)
    assert 10.0 <= score.duration_s <= 20.0
    assert LOWEST_PITCH <= min(score.pitches) and max(score.pitches) <= HIGHEST_PITCH
    plan = plan_performance(score, 30.0)
    c = plan.controls
    assert len(c) == plan.num_frames and c.sounding.any()
    # The plan sounds the written pitch wherever a note is played.
    idx = plan.note_index
    played = (idx >= 0) & c.sounding
    written = np.array([plan.notes[i].pitch for i in idx[played]])
    sounding = 69 + 12 * np.log2(c.f0_hz[played] / 440.0)
    assert np.mean(np.abs(sounding - written) < 0.5) > 0.9


def test_etudes_are_fixed():
    assert etude_score("arpeggios") == etude_score("arpeggios")


def test_registers_covered():
    def span(name):
        p = etude_score(name).pitches
        return min(p), max(p)

    assert span("registers_to_thumb") == (38, 81)  # D2 .. A5
    assert span("arpeggios") == (38, 81)
    assert span("high_melody") == (66, 79)  # F#4 .. G5
    assert span("low_passages") == (36, 41)  # C2 .. F2
    assert any(n.is_rest for n in etude_score("rests").notes)
    plan = plan_performance(etude_score("open_strings"), 30.0)
    assert {n.string for n in plan.notes if n.finger == 0} == {0, 1, 2, 3}


def test_unknown_etude_names_the_known_ones():
    with pytest.raises(KeyError, match="arpeggios"):
        etude_score("nope")
