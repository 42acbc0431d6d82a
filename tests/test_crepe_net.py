"""CrepeNet computes torchcrepe's activations, for both shipped capacities."""

import numpy as np
import pytest
import torch

from elgar_phys.audio.f0 import crepe_model, torchcrepe_model


@pytest.mark.parametrize("capacity", ["tiny", "full"])
def test_same_activations_as_torchcrepe(capacity):
    rng = np.random.default_rng(0)
    t = np.arange(1024) / 16000
    tones = [np.sin(2 * np.pi * f * t) + 0.3 * np.sin(4 * np.pi * f * t) for f in (65.4, 220, 880)]
    frames = np.stack(tones + [rng.standard_normal(1024)]).astype(np.float32)
    frames = (frames - frames.mean(1, keepdims=True)) / frames.std(1, keepdims=True)
    x = torch.from_numpy(frames)
    with torch.inference_mode():
        ours = crepe_model(capacity)(x)
        theirs = torchcrepe_model(capacity)(x)
    assert ours.shape == theirs.shape == (4, 360)
    assert torch.allclose(ours, theirs, atol=1e-5)
    # The tones' peaks sit where CREPE puts them: the networks agree on the pitch, not only
    # on the numbers.
    assert torch.equal(ours[:3].argmax(1), theirs[:3].argmax(1))
