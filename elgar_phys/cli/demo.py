"""`elgar-phys demo`: the built-in performance checked and rendered, then the shipped model on
the demo recording."""

from __future__ import annotations

import argparse
from pathlib import Path

from elgar_phys.motion.file import demo_motion_path, load_motion


def register(subparsers) -> None:
    p = subparsers.add_parser("demo", help="check and render the built-in performance")
    p.add_argument("-o", "--output", type=Path, default=Path("demo_out"))
    p.add_argument("--no-render", action="store_true")
    p.add_argument("--no-generate", action="store_true",
                   help="skip generating from the demo recording with the shipped model")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """The built-in performance: check it, write its report and plot, render three frames; then
    the shipped model's motion for the demo recording, plain and refined, checked and
    rendered."""
    import shutil

    from elgar_phys.scene.offscreen import RenderingUnavailable, select_offscreen_backend

    render_error = None
    if not args.no_render:  # the GL backend must be chosen before MuJoCo is first imported
        try:
            select_offscreen_backend()
        except RenderingUnavailable as err:
            render_error = err
    from elgar_phys.audio.targets import targets_for_motion
    from elgar_phys.check.measure import check_motion
    from elgar_phys.check.report import format_report, plot_report, write_json

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "demo.npz"
    shutil.copyfile(demo_motion_path(), path)
    motion = load_motion(path)
    report = check_motion(motion, targets_for_motion(motion), name=path.name)
    print(format_report(report))
    write_json([report], out / "demo_check.json")
    plot_report(report, out / "demo_check.png")
    written = ["demo.npz", "demo_check.json", "demo_check.png"]
    if render_error is not None:
        print(f"no frame rendered: {render_error}")
    elif not args.no_render:
        from elgar_phys.render.viewer import RenderConfig, render_png

        for camera in ("front", "left_hand", "bow"):
            render_png(motion, out / f"demo_{camera}.png", motion.num_frames // 2,
                       RenderConfig(camera=camera))
            written.append(f"demo_{camera}.png")
    if not args.no_generate:
        written += _demo_generation(out, render=render_error is None and not args.no_render)
    print(f"wrote {out}/: {', '.join(written)}")
    return 0 if report.passed else 1


def _demo_generation(out: Path, render: bool) -> list[str]:
    """The shipped model on the demo recording, plain and with `--refine`: generate, check
    against the recording, render a still. The verdicts are printed, not returned: an
    imperfect sample is a finding, not a failed demo."""
    from elgar_phys.audio.targets import targets_from_audio
    from elgar_phys.check.measure import check_motion
    from elgar_phys.check.report import format_report, write_json
    from elgar_phys.motion.file import save_motion
    from elgar_phys.pipeline.generate import default_model_dir, demo_audio_path, generate

    if not (default_model_dir() / "config.json").is_file():
        print("no shipped model: skipping generation")
        return []
    if render:
        from elgar_phys.render.viewer import RenderConfig, render_png
    audio = demo_audio_path()
    written: list[str] = []
    verdicts = []
    for name, refine in (("generated", False), ("refined", True)):
        motion = generate(audio, refine=refine)
        path = save_motion(motion, out / f"{name}.npz")
        how = "generate --refine" if refine else "generated"
        report = check_motion(motion, targets_from_audio(audio, motion.num_frames, motion.fps),
                              name=f"{path.name} ({how} from {audio.name})")
        print(format_report(report))
        write_json([report], out / f"{name}_check.json")
        written += [path.name, f"{name}_check.json"]
        verdicts.append(f"{name} {'PASS' if report.passed else 'FAIL'}")
        if render:
            render_png(motion, out / f"{name}_front.png", motion.num_frames // 2,
                       RenderConfig(camera="front"))
            written.append(f"{name}_front.png")
    print(f"the shipped model on {audio.name}: {', '.join(verdicts)}")
    return written
