"""Presenting a check report: a readable table, the JSON file and a timeline plot."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from elgar_phys.check.measure import PITCH_FIGURES, CheckReport, pitch_unmeasured
from elgar_phys.core import atomic
from elgar_phys.scene.queries import PAIR_CLASSES

_SUMMARY_ROWS = (
    ("fcd_mm", "FCD (finger–contact distance)", "{:.2f} mm"),
    ("bsd_mm", "BSD (bow–string distance)", "{:.2f} mm"),
    ("bf1", "BF1 (bow changes vs reference)", "{:.3f}"),
    ("bcs", "BCS (bowing cosine vs reference)", "{:.3f}"),
    ("implied_pitch_accuracy", "implied-pitch accuracy", "{:.1%}"),
    ("played_pitch_accuracy", "played-pitch accuracy", "{:.1%}"),
    ("string_agreement", "string agreement (bowed = stopped)", "{:.1%}"),
    ("fingertip_contact_ratio", "playing fingertip on the string", "{:.1%}"),
    ("bow_contact_ratio", "bow hair on the played string", "{:.1%}"),
    ("foot_float_mm", "foot float", "{:.1f} mm"),
    ("foot_skate_m_s", "foot skate", "{:.3f} m/s"),
    ("jerk_m_s3", "jerk (all joints)", "{:.1f} m/s³"),
)


def _fmt(value, spec: str) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "—"
    return spec.format(value)


def format_report(report: CheckReport) -> str:
    lines = [f"{report.name}: {report.num_frames} frames at {report.fps:g} fps"
             f" ({report.num_frames / report.fps:.1f} s)"]
    src = report.summary.get("pitch_source")
    if src:
        unsure = report.summary.get("pitch_unsure_frames")
        lines.append(f"  pitch targets from {src}, {report.summary.get('voiced_frames')} "
                     "voiced frames" + ("" if unsure is None else
                                        f", {unsure} unsure left out (low tracker confidence)"))
    unmeasured = pitch_unmeasured(report.summary, report.num_frames)
    for key, label, spec in _SUMMARY_ROWS:
        if key in report.summary:
            shown = ("not measured" if unmeasured and key in PITCH_FIGURES
                     else _fmt(report.summary[key], spec))
            lines.append(f"  {label:<38} {shown:>12}")
    lines.append(f"  {'penetration by pair class':<26} {'max':>9} {'mean':>9} {'frames':>8}"
                 f"  {'MuJoCo':>8}  worst")
    for cls in PAIR_CLASSES:
        s = report.classes.get(cls)
        if s is None:
            continue
        mj = "warp" if "mujoco" in s else _fmt(s.get("mujoco_max_mm"), "{:.1f}")
        worst = f"{s['worst_part']} @ {s['worst_frame']}" if s["max_mm"] > 0 else ""
        lines.append(f"  {cls:<26} {s['max_mm']:7.1f}mm {s['mean_mm']:7.1f}mm "
                     f"{s['frame_ratio']:7.1%}  {mj:>8}  {worst}")
    lines += _warp_only_lines(report)
    for event, runs in report.events.items():
        if runs:
            frames = sum(b - a for a, b in runs)
            first = ", ".join(f"{a}-{b - 1}" for a, b in runs[:4]) + (", …" if len(runs) > 4
                                                                      else "")
            lines.append(f"  {event:<26} {frames:5d} frames in {len(runs)} runs: {first}")
    lines.append("  verdict: " + ("PASS" if report.passed else "FAIL"))
    lines += [f"    - {f}" for f in report.failures]
    return "\n".join(lines)


def _warp_only_lines(report: CheckReport) -> list[str]:
    """One line naming the classes the MuJoCo column leaves to warp alone, with each reason."""
    reasons: dict[str, list[str]] = {}
    for cls in PAIR_CLASSES:
        note = report.classes.get(cls, {}).get("mujoco")
        if note:
            reasons.setdefault(note.removeprefix("warp only: "), []).append(cls)
    if not reasons:
        return []
    parts = "; ".join(f"{', '.join(c)} ({why})" for why, c in reasons.items())
    return [f"  MuJoCo column left to warp alone: {parts}"]


def _atomic_write(path: Path, write) -> None:
    atomic.write_with(path, write)


def write_json(reports: list[CheckReport], path: Path) -> None:
    body = [r.to_json() for r in reports]
    payload = body[0] if len(body) == 1 else {"reports": body}
    _atomic_write(path, lambda p: p.write_text(json.dumps(payload, indent=1)))


def plot_report(report: CheckReport, path: Path) -> None:
    """Timeline: penetration per class, finger and bow distances, implied vs audio pitch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(report.num_frames) / report.fps
    s = report.series
    fig, axes = plt.subplots(3, 1, figsize=(12, 8), sharex=True)
    ax = axes[0]
    for key, values in s.items():
        if key.startswith("depth_mm/") and np.max(values) > 0:
            ax.plot(t, values, label=key.split("/", 1)[1], lw=1)
    ax.set_ylabel("penetration (mm)")
    ax.legend(loc="upper right", fontsize=7, ncol=3)
    ax = axes[1]
    for key, label in (("fcd_mm", "fingertip → contact point"), ("bsd_mm", "bow → played string"),
                       ("bow_string_distance_mm", "bow → nearest string")):
        if key in s:
            ax.plot(t, s[key], label=label, lw=1)
    ax.set_ylabel("distance (mm)")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.legend(loc="upper right", fontsize=7)
    ax = axes[2]
    if "f0_hz" in s:
        f0 = np.where(np.asarray(s["f0_hz"]) > 0, s["f0_hz"], np.nan)
        ax.plot(t, f0, label="audio f0", lw=2, color="0.6")
    if "implied_pitch_hz" in s:
        ax.plot(t, s["implied_pitch_hz"], ".", ms=2, label="implied by the left hand")
    if "played_pitch_hz" in s:
        ax.plot(t, s["played_pitch_hz"], ".", ms=2, label="played (bowed string)")
    ax.set_yscale("log")
    ax.set_ylabel("pitch (Hz)")
    ax.set_xlabel("time (s)")
    ax.legend(loc="upper right", fontsize=7)
    fig.suptitle(f"{report.name}: {'PASS' if report.passed else 'FAIL'}")
    fig.tight_layout()
    _atomic_write(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)
