"""A fixed-shape x0 predictor replayed as one CUDA graph.

On a GPU a short clip's sampling is bound by kernel launches, not arithmetic: one DDIM step of
the paper configuration is a few hundred small kernels (8 blocks, the windows' conditional and
null rows), about 9 ms a step on an H200 for 10 s of audio. Captured once, a step is one graph
launch. The predictor must be a pure function of its two tensors (no host synchronisation, no
shape that depends on values): the long-form sampler's window predictor is.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

Predictor = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


class GraphedPredictor:
    """`predict(x_t, t)` run eagerly for its first `eager_calls` calls (they warm up the
    kernels and libraries the capture must not initialise), then captured with the next
    call's shapes and replayed; a call with other shapes, dtypes or device runs eagerly.

    Autocast is captured with its weight cache off: a cast weight cached by an eager call
    would otherwise be read by every replay after the cache that owns it had been dropped.
    """

    def __init__(self, predict: Predictor, eager_calls: int = 1):
        self._predict = predict
        self._eager_left = eager_calls
        self._graph: torch.cuda.CUDAGraph | None = None
        self._x = self._t = self._out = None

    @property
    def captured(self) -> bool:
        return self._graph is not None

    def __call__(self, x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        if self._graph is None:
            if self._eager_left > 0 or x_t.device.type != "cuda":
                self._eager_left -= 1
                return self._predict(x_t, t)
            self._capture(x_t, t)
        elif not (_same(self._x, x_t) and _same(self._t, t)):
            return self._predict(x_t, t)
        self._x.copy_(x_t)
        self._t.copy_(t)
        self._graph.replay()
        return self._out.clone()  # the next replay overwrites the static output

    def _capture(self, x_t: torch.Tensor, t: torch.Tensor) -> None:
        self._x, self._t = x_t.clone(), t.clone()
        graph = torch.cuda.CUDAGraph()
        cast = torch.get_autocast_dtype("cuda")
        with torch.autocast("cuda", dtype=cast, enabled=torch.is_autocast_enabled("cuda"),
                            cache_enabled=False), torch.cuda.graph(graph):
            self._out = self._predict(self._x, self._t)
        self._graph = graph


def _same(a: torch.Tensor, b: torch.Tensor) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.device == b.device
