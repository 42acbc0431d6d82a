"""benchmarks/bench_host.py runs end to end and reports each host-side stage."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_host_bench_times_every_stage():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks/bench_host.py"), "--seconds", "1",
                          "--repeats", "1", "--threads", "1"],
                         capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    line = out.stdout.strip().splitlines()[-1]
    assert line.startswith("1 s of audio (30 frames)"), line
    stages = ("features without the pitch network", "from_model_vector", "with_targets",
              "host total")
    times = [float(re.search(rf"{stage} ([0-9.]+) ms", line).group(1)) for stage in stages]
    assert all(t > 0 for t in times)
    assert abs(sum(times[:3]) - times[3]) < 0.2  # the total is the stages' sum
