"""Controllers that see or act on the plant imperfectly: robustness experiments for any law.

* :class:`MeasurementNoise`: the controller reads the chained state with Gaussian noise
  added, drawn afresh at every sample (a digital controller: it runs on the sampled engine).
  The noise of sample k is drawn from a generator seeded by ``(seed, k)``, so a run is
  reproducible and the same noise reaches every controller of a comparison.
* :class:`InputGainError`: the plant receives ``(1 + delta_i) u_i`` instead of ``u_i``: an
  actuator (or model) gain error the controller does not know of.

Both wrap any :class:`~labc.controllers.Controller` and change nothing else of it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from labc.controllers.base import Controller, Evaluation, WrappedController

#: Sample time of a noisy controller whose law has none of its own, seconds.
NOISE_SAMPLE_TIME = 0.01


class MeasurementNoise(WrappedController):
    """``inner`` fed the chained state plus white Gaussian noise of standard deviation ``std``.

    Parameters
    ----------
    inner : Controller
        The controller (chained coordinates).
    std : float or sequence of 6 floats
        Standard deviation of the noise on (xi1, xi2, xi3, xi1', xi2', xi3').
    seed : int
        Seed of the noise (sample k uses ``numpy.random.default_rng((seed, k))``).
    sample_time : float, optional
        The sample time (default: the inner controller's, else :data:`NOISE_SAMPLE_TIME`).
    plant : Plant, optional
        Measure in this plant's own coordinates: ``std`` is then on its six states (a
        machine's q and q_dot), the noise is added there and the noisy state mapped to
        chained coordinates by the plant's map. Default: the chained state itself.
    """

    def __init__(self, inner: Controller, std: float | tuple[float, ...], seed: int = 0,
                 sample_time: float | None = None, plant: Any = None) -> None:
        if inner.coordinates != "chained":
            raise ValueError("MeasurementNoise: the controller must work in chained coordinates")
        super().__init__(inner)
        self.std = np.broadcast_to(np.asarray(std, dtype=float), (6,)).copy()
        if not np.all(np.isfinite(self.std)) or np.any(self.std < 0):
            raise ValueError(f"MeasurementNoise.std: {std!r} must be finite and >= 0")
        self.seed = int(seed)
        self.plant = None if plant is None or plant.is_chained else plant
        if self.plant is not None and self.plant.n_states != 6:
            raise ValueError("MeasurementNoise.plant: the plant must have six states (q and q_dot)")
        self.discrete = True
        self.sample_time = float(sample_time if sample_time is not None
                                 else getattr(inner, "sample_time", None) or NOISE_SAMPLE_TIME)

    def noise(self, k: int, shape: tuple[int, ...]) -> np.ndarray:
        """The noise of sample ``k`` for states of batch shape ``shape`` (shape + (6,))."""
        return np.random.default_rng((self.seed, int(k))).standard_normal(shape + (6,)) * self.std

    def initial_memory(self, t0: float, x0: np.ndarray) -> Any:
        return (0, self.inner.initial_memory(t0, x0))

    def evaluate(self, t, x, refs, memory=None) -> Evaluation:
        k, inner_memory = memory if memory is not None else (0, None)
        x = np.array(x, dtype=float)
        if self.plant is None:
            x[..., :6] += self.noise(k, x.shape[:-1])
        else:  # the sensors read the machine's coordinates: noise there, then the map
            x[..., :6] = self.plant.to_chained(self.plant.from_chained(x[..., :6]) + self.noise(k, x.shape[:-1]))
        ev = self.inner.evaluate(t, x, refs, inner_memory)
        return Evaluation(u=ev.u, signals=ev.signals, memory=(k + 1, ev.memory), state_rate=ev.state_rate)

    def members(self, indices: np.ndarray) -> Controller:
        # The same noise (seed, std, T0) on the members' law: a member's run draws what its single run draws.
        return MeasurementNoise(self.inner.members(indices), self.std, self.seed, self.sample_time, self.plant)

    def describe(self) -> dict[str, Any]:
        return {**self.inner.describe(), "measurement_noise": {
            "std": self.std.tolist(), "seed": self.seed, "sample_time": self.sample_time,
            "coordinates": "chained" if self.plant is None else list(self.plant.state_names)}}

    def __repr__(self) -> str:
        return f"MeasurementNoise({self.inner!r}, std={self.std.tolist()}, seed={self.seed})"


class InputGainError(WrappedController):
    """``inner`` whose inputs reach the plant multiplied by ``1 + delta``.

    Parameters
    ----------
    inner : Controller
        The controller.
    delta : dict of str to float
        Relative gain error per input name (``{"u1": 0.1, "u2": -0.1}``); others exact.
    """

    def __init__(self, inner: Controller, delta: Mapping[str, float]) -> None:
        unknown = [k for k in delta if k not in inner.input_names]
        if unknown:
            raise ValueError(f"InputGainError: no input named {', '.join(map(repr, unknown))}")
        super().__init__(inner)
        self.delta = {k: float(v) for k, v in delta.items()}
        self._factor = np.array([1.0 + self.delta.get(n, 0.0) for n in inner.input_names])

    def evaluate(self, t, x, refs, memory=None) -> Evaluation:
        ev = self.inner.evaluate(t, x, refs, memory)
        return Evaluation(u=np.asarray(ev.u, dtype=float) * self._factor, signals=ev.signals, memory=ev.memory,
                          state_rate=ev.state_rate)

    def members(self, indices: np.ndarray) -> Controller:
        return InputGainError(self.inner.members(indices), self.delta)

    def describe(self) -> dict[str, Any]:
        return {**self.inner.describe(), "input_gain_error": dict(self.delta)}

    def __repr__(self) -> str:
        return f"InputGainError({self.inner!r}, {self.delta!r})"
