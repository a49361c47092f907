"""The network of the dissertation's surrogates: inputs → tanh → tanh → linear (§3.3, Fig. 3-5).

Pure functions on a flat parameter vector, so that the trainer, the gradient and the exported
ONNX graph all read one layout::

    w = [W1 (h1×i, row-major), b1 (h1), W2 (h2×h1), b2 (h2), w3 (h2), b3 (1)]

``x`` here is the *normalised* input (each column mapped to [-1, 1], MATLAB ``mapminmax``)
and the output is the normalised output; :mod:`enginecal.surrogate.mlp` does the scaling.

Checked against: the Jacobian with respect to the weights and the gradient with respect to
the inputs are compared with central finite differences in tests/surrogate/test_network.py.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "forward",
    "init_nguyen_widrow",
    "input_gradient",
    "n_parameters",
    "unpack",
    "value_and_gradient_one",
    "weight_jacobian",
]


def n_parameters(n_in: int, h1: int, h2: int) -> int:
    """Number of weights and biases of an ``n_in-h1-h2-1`` network."""
    return h1 * n_in + h1 + h2 * h1 + h2 + h2 + 1


def unpack(w: np.ndarray, n_in: int, h1: int, h2: int):
    """Views (W1, b1, W2, b2, w3, b3) into the flat parameter vector ``w``."""
    i = 0
    W1 = w[i:i + h1 * n_in].reshape(h1, n_in)
    i += h1 * n_in
    b1 = w[i:i + h1]
    i += h1
    W2 = w[i:i + h2 * h1].reshape(h2, h1)
    i += h2 * h1
    b2 = w[i:i + h2]
    i += h2
    w3 = w[i:i + h2]
    i += h2
    b3 = w[i:i + 1]
    return W1, b1, W2, b2, w3, b3


def forward(w: np.ndarray, x: np.ndarray, h1: int, h2: int, *, hidden: bool = False):
    """Normalised output (N,) for normalised inputs ``x`` (N, i); with ``hidden`` also z1, z2."""
    W1, b1, W2, b2, w3, b3 = unpack(w, x.shape[1], h1, h2)
    z1 = np.tanh(x @ W1.T + b1)
    z2 = np.tanh(z1 @ W2.T + b2)
    y = z2 @ w3 + b3[0]
    return (y, z1, z2) if hidden else y


def weight_jacobian(w: np.ndarray, x: np.ndarray, h1: int, h2: int):
    """Output (N,) and its Jacobian (N, P) with respect to the parameters (back-propagation)."""
    n, n_in = x.shape
    _W1, _b1, W2, _b2, w3, _b3 = unpack(w, n_in, h1, h2)
    y, z1, z2 = forward(w, x, h1, h2, hidden=True)
    d2 = (1.0 - z2 * z2) * w3  # dy/da2 (N, h2)
    d1 = (d2 @ W2) * (1.0 - z1 * z1)  # dy/da1 (N, h1)
    J = np.empty((n, n_parameters(n_in, h1, h2)))
    i = 0
    J[:, i:i + h1 * n_in] = (d1[:, :, None] * x[:, None, :]).reshape(n, -1)
    i += h1 * n_in
    J[:, i:i + h1] = d1
    i += h1
    J[:, i:i + h2 * h1] = (d2[:, :, None] * z1[:, None, :]).reshape(n, -1)
    i += h2 * h1
    J[:, i:i + h2] = d2
    i += h2
    J[:, i:i + h2] = z2
    J[:, -1] = 1.0
    return y, J


def input_gradient(w: np.ndarray, x: np.ndarray, h1: int, h2: int) -> np.ndarray:
    """d(normalised output)/d(normalised input), shape (N, i)."""
    W1, b1, W2, b2, w3, _b3 = unpack(w, x.shape[1], h1, h2)
    z1 = np.tanh(x @ W1.T + b1)
    z2 = np.tanh(z1 @ W2.T + b2)
    d2 = (1.0 - z2 * z2) * w3
    d1 = (d2 @ W2) * (1.0 - z1 * z1)
    return d1 @ W1


def init_nguyen_widrow(rng: np.random.Generator, n_in: int, h1: int, h2: int) -> np.ndarray:
    """Initial weights: Nguyen–Widrow for the tanh layers (MATLAB ``initnw``), small output.

    Each hidden layer gets weight rows of norm β = 0.7·h^(1/n) pointing in random directions
    and biases spread uniformly in [−β, β], so that the active regions of the neurons tile
    the normalised input box [-1, 1]^n (Nguyen & Widrow, IJCNN 1990).
    """
    def layer(n, h):
        beta = 0.7 * h ** (1.0 / n)
        W = rng.uniform(-1.0, 1.0, (h, n))
        W *= beta / np.linalg.norm(W, axis=1, keepdims=True)
        b = rng.uniform(-beta, beta, h)
        return W, b

    W1, b1 = layer(n_in, h1)
    W2, b2 = layer(h1, h2)
    w3 = rng.uniform(-1.0, 1.0, h2) / math.sqrt(h2)
    b3 = rng.uniform(-0.1, 0.1, 1)
    return np.concatenate([W1.ravel(), b1, W2.ravel(), b2, w3, b3])


@numba.njit(cache=True, fastmath=False)
def value_and_gradient_one(x, w, n_in, h1, h2, x_lo, x_gain, y_lo, y_inv_gain, grad):
    """One point in physical units: output and d(output)/d(input) written into ``grad``.

    Written out in numba because one evaluation with its gradient must take a few
    microseconds inside the optimizer and the NMPC (numpy's per-call overhead alone is ~20 µs
    for this chain of small products).
    """
    xn = np.empty(n_in)
    for k in range(n_in):
        xn[k] = (x[k] - x_lo[k]) * x_gain[k] - 1.0
    o1 = h1 * n_in
    o2 = o1 + h1
    o3 = o2 + h2 * h1
    o4 = o3 + h2
    o5 = o4 + h2
    z1 = np.empty(h1)
    for j in range(h1):
        a = w[o1 + j]
        for k in range(n_in):
            a += w[j * n_in + k] * xn[k]
        z1[j] = math.tanh(a)
    d2 = np.empty(h2)
    y = w[o5]
    for m in range(h2):
        a = w[o3 + m]
        for j in range(h1):
            a += w[o2 + m * h1 + j] * z1[j]
        z = math.tanh(a)
        y += w[o4 + m] * z
        d2[m] = (1.0 - z * z) * w[o4 + m]
    for k in range(n_in):
        grad[k] = 0.0
    for j in range(h1):
        s = 0.0
        for m in range(h2):
            s += d2[m] * w[o2 + m * h1 + j]
        d1 = s * (1.0 - z1[j] * z1[j])
        for k in range(n_in):
            grad[k] += d1 * w[j * n_in + k]
    for k in range(n_in):
        grad[k] *= x_gain[k] * y_inv_gain
    return (y + 1.0) * y_inv_gain + y_lo
