"""The benchmark of unseen timbres: only evaluation fonts, and scores against the written notes."""

from __future__ import annotations

import numpy as np
import pytest

from elgar_phys.evaluation.unseen import UnseenConfig, f0_accuracy, summarise
from elgar_phys.synth.etudes import etude_score
from elgar_phys.synth.plan import plan_performance


@pytest.fixture(scope="module")
def plan():
    return plan_performance(etude_score("slow_legato"), 30.0)


@pytest.mark.parametrize("voice", ["sf:timgm6mb", "sf:csound_gm", "sf:opl3", "bowed",
                                   "waveguide"])
def test_the_benchmark_refuses_every_training_voice(voice):
    with pytest.raises(ValueError, match="evaluation-only"):
        UnseenConfig(voices=(voice,))


def test_f0_accuracy_reads_the_written_notes(plan):
    written = plan.controls.f0_hz
    exact = f0_accuracy(written, written > 0, plan)
    assert exact["f0_steady"] == 1.0 and exact["f0_octave_miss"] == 0.0
    octave = f0_accuracy(2 * written, written > 0, plan)
    assert octave["f0_steady"] == 0.0 and octave["f0_octave_miss"] == 1.0
    quarter_tone = f0_accuracy(written * 2 ** (60 / 1200), written > 0, plan)
    assert quarter_tone["f0_steady"] == 0.0 and quarter_tone["f0_octave_miss"] == 0.0
    silent = f0_accuracy(np.zeros_like(written), np.zeros(len(written), bool), plan)
    assert silent["f0_steady"] == 0.0


def test_summaries_skip_what_was_not_measured():
    rows = [{"voice": "a", "x": 1.0}, {"voice": "a", "x": float("nan")}, {"voice": "b", "x": 3.0}]
    assert summarise(rows, ("x",)) == {"all": {"x": 2.0}}
    assert summarise(rows, ("x",), by="voice") == {"a": {"x": 1.0}, "b": {"x": 3.0}}
