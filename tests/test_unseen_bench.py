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


def test_saved_rows_print_as_one_table(tmp_path):
    """`bench_unseen.py --tables` joins the rows of runs made side by side (a None is a figure
    that was not measured); a file it cannot read is one line and exit 2."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_unseen.py"
    row = {"voice": "sf:fluidr3", "model": "m", "seed": 0, "played_pitch_accuracy": 0.5}
    halves = [tmp_path / "a.json", tmp_path / "b.json"]
    halves[0].write_text(json.dumps([dict(row, etude="slow_legato")]))
    halves[1].write_text(json.dumps([dict(row, etude="rests", played_pitch_accuracy=0.7,
                                          bsd_mm=None)]))
    out = subprocess.run([sys.executable, str(script), "--tables", *map(str, halves)],
                         capture_output=True, text=True, check=True).stdout
    assert "m: 2 pieces x seeds [0]" in out
    assert any(line.startswith("| all | 60.0 |") for line in out.splitlines())
    assert "| rests | 70.0 |" in out and "below 60 % played pitch in some voice or seed: " \
        "slow_legato" in out
    bad = subprocess.run([sys.executable, str(script), "--tables", str(tmp_path / "none")],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
