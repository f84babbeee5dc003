"""Continuous-time recurrent neural network (Bongard 2011, eqs. 1 and 2; Beer 1995).

    tau_i y_i' = -y_i + sum_j w_ji sigma(y_j - theta_j) + sum_j n_ji r_j

Euler-integrated once per control step of length ``dt``. The paper lets ``tau`` go down to
1e-4 s, far below any control step, where the plain Euler update (gain ``dt / tau`` up to 500)
diverges. The gain is therefore capped at 1: a neuron faster than the control step settles on
its input within the step, which is what the continuous system does. Outputs
``sigma(y - theta)`` lie in [0, 1].

The step is written for tiny networks (10-21 neurons): one matrix product over the
concatenated [neuron outputs, sensors] vector into preallocated buffers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from evo_iupg.common.core.genome import BoxSpace, GeneBlock

TAU_RANGE = (1e-4, 1.0)
WEIGHT_RANGE = (-16.0, 16.0)
BIAS_RANGE = (-4.0, 4.0)


@dataclass(frozen=True)
class CTRNNShape:
    """``neurons`` neurons (motor neurons first, then hidden ones) fed by ``sensors`` inputs."""

    neurons: int
    sensors: int

    def gene_blocks(self) -> list[GeneBlock]:
        n, s = self.neurons, self.sensors
        return [
            GeneBlock("tau", n, *TAU_RANGE),
            GeneBlock("bias", n, *BIAS_RANGE),
            GeneBlock("w", n * n, *WEIGHT_RANGE),
            GeneBlock("n", s * n, *WEIGHT_RANGE),
        ]

    def space(self) -> BoxSpace:
        return BoxSpace.of(self.gene_blocks())


class CTRNN:
    """One controller instance; state ``y`` starts at 0."""

    def __init__(self, shape: CTRNNShape, genes: np.ndarray, dt: float) -> None:
        slices = shape.space().slices()
        genes = np.asarray(genes, dtype=np.float64)
        n, s = shape.neurons, shape.sensors
        self.n = n
        self.theta = genes[slices["bias"]].copy()
        tau = genes[slices["tau"]]
        self.gain = np.minimum(1.0, dt / tau)
        w = genes[slices["w"]].reshape(n, n)  # w[j, i]: from neuron j to neuron i
        sensor_w = genes[slices["n"]].reshape(s, n)  # n[j, i]: from sensor j to neuron i
        self.matrix = np.vstack([w, sensor_w])  # (n + s, n)
        self.y = np.zeros(n)
        self._inputs = np.zeros(n + s)
        self._buf = np.zeros(n)
        self.out = self._sigma(self.y)

    def _sigma(self, y: np.ndarray) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(self.theta - y))

    def step(self, sensors: np.ndarray | list[float]) -> np.ndarray:
        """Advance one control step on ``sensors``; returns sigma(y - theta) (n values)."""
        inputs = self._inputs
        inputs[: self.n] = self.out
        inputs[self.n :] = sensors
        net = inputs @ self.matrix
        buf = self._buf
        np.subtract(net, self.y, out=buf)
        buf *= self.gain
        self.y += buf
        np.subtract(self.theta, self.y, out=buf)
        np.exp(buf, out=buf)
        buf += 1.0
        self.out = np.reciprocal(buf)
        return self.out
