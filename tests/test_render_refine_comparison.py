"""experiments/render_refine_comparison.py: which frame it picks, and that every part the check can
name is a geom of the MuJoCo scene it recolours."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from project_scripts import load_script


@pytest.fixture(scope="module")
def script():
    return load_script("render_refine_comparison")


def _report(**depths):
    series = {f"depth_mm/{k}": np.asarray(v, float) for k, v in depths.items()}
    return SimpleNamespace(classes={k: {} for k in depths}, series=series)


def test_picks_the_deepest_penetration_that_refinement_removed(script):
    before = _report(a=[0.0, 3.0, 9.0, 0.2], b=[4.0, 0.0, 0.0, 0.0])
    after = _report(a=[0.0, 0.0, 2.0, 0.0], b=[0.4, 0.0, 0.0, 0.0])
    # a's 9 mm is still 2 mm deep after; b's 4 mm went to touching (<= 0.5 mm): b wins.
    assert script.deepest_fixed(before, after, 0.5) == ("b", 0)
    after.series["depth_mm/b"][0] = 1.0
    assert script.deepest_fixed(before, after, 0.5) == ("a", 1)
    after.series["depth_mm/a"][1] = 3.0
    assert script.deepest_fixed(before, after, 0.5) is None


def test_every_part_the_check_names_is_a_scene_geom(script):
    from elgar_phys.geometry.kinematics import BodyModel
    from elgar_phys.scene.pose import scene_model
    from elgar_phys.scene.primitives import primitive_layout

    model = scene_model()
    geoms = {model.geom(i).name for i in range(model.ngeom)}
    layout = primitive_layout(BodyModel.from_betas(None))
    parts = [*layout.capsule_names, "left_palm", "right_palm", *layout.bow_names,
             f"stick/{layout.capsule_names[0]}", "left_index3/A"]
    for part in parts:
        names = script.geom_names(part)
        assert names and set(names) <= geoms, (part, names)
    for parts in script.SEE_THROUGH.values():
        assert {f"cello/{p}" for p in parts} <= geoms


def test_missing_motion_is_a_usage_error(script, tmp_path, capsys):
    assert script.main([str(tmp_path / "missing.npz"), "--out", str(tmp_path / "x.png")]) == 2
    assert "no such motion file" in capsys.readouterr().err
    assert script.main(["--out", str(tmp_path / "x.jpg")]) == 2
