"""Progress and logging: bars only on a terminal and never with -q; messages by verbosity."""

from __future__ import annotations

import io
import logging
import sys

import numpy as np
import pytest
import torch
from test_generate import SPEC, _features
from tiny_checkpoint import save_tiny_checkpoint

from elgar_phys.cli import main
from elgar_phys.core import log

torch.set_num_threads(1)


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return save_tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny", SPEC, window=30,
                                motion_std=0.02)


@pytest.fixture(autouse=True)
def unconfigured():
    yield
    log.configure(0)
    log._bars = None  # this module's own state, back to "follow the terminal"


def _generate(checkpoint, tmp_path, *flags: str) -> int:
    feats = tmp_path / "f.npy"
    # Long enough for several chunks of windows, so the sampling bar is drawn.
    np.save(feats, _features(200, 220.0))
    return main(["generate", "--features", str(feats), "--checkpoint", str(checkpoint),
                 "-o", str(tmp_path / "m.npz"), "--steps", "2", "--no-check", *flags])


@pytest.mark.parametrize("flags, terminal, drawn", [
    ((), True, True), (("-q",), True, False), ((), False, False), (("-v",), False, False)])
def test_sampling_bar_only_on_a_terminal_and_not_quiet(checkpoint, tmp_path, monkeypatch,
                                                       capsys, flags, terminal, drawn):
    err = Terminal() if terminal else io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    assert _generate(checkpoint, tmp_path, *flags) == 0
    assert ("sampling" in err.getvalue()) == drawn, err.getvalue()
    assert "wrote" in capsys.readouterr().out  # the report stays on stdout either way


@pytest.mark.parametrize("verbosity, terminal, shown", [
    (0, True, {"info", "warning"}), (0, False, {"warning"}), (-1, True, {"warning"}),
    (1, False, {"info", "warning"}), (2, False, {"debug", "info", "warning"})])
def test_message_levels(monkeypatch, verbosity, terminal, shown):
    err = Terminal() if terminal else io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    log.configure(verbosity)
    logger = logging.getLogger("elgar_phys.anything")
    logger.debug("debug")
    logger.info("info")
    logger.warning("warning")
    assert set(err.getvalue().split()) == shown
    assert log.bars_enabled() == (terminal and verbosity >= 0)
