"""How far two CPUs may disagree on a learned policy's output: a float32 error bound.

The deployed networks are float32 MLPs (``Linear`` layers with ``tanh`` or ``relu`` between
them). Another CPU runs other kernels (AVX-512, AVX2, the portable default; one or several
threads): the same dot products are summed in another order, with or without fused
multiply-adds, and ``tanh`` comes from another vectorised routine. The result is still
within a bound that the arithmetic gives (Higham, *Accuracy and Stability of Numerical
Algorithms*, 2nd ed., eq. 3.5 and lemma 3.1: a computed inner product of length ``n`` plus a
bias, in any order, with or without FMA, is within ``gamma(n + 1) * (|W| |x| + |b|)`` of
the exact one, ``gamma(k) = k u / (1 - k u)``, ``u = 2**-24`` for float32).

Through the layers, with ``e`` the bound on the error of a layer's input and ``m`` a bound on
its magnitude (the observation is clipped to ``+-clip``; ``tanh`` is at most 1 in size; a
``relu`` passes ``|z|``):

    |z_hat - z| <= |W| e + gamma(n + 1) (|W| m + |b|)
    e_next      <= |z_hat - z| + ACTIVATION_ULPS * u * m_next     (both activations are
                                                                   1-Lipschitz)

Every kernel path's output is within ``e_out`` of the exact output, so two paths differ by at
most ``2 e_out``: that is the tolerance a golden replay allows for a policy's action (and,
through the action map, for its moves). It is a worst case over every observation inside the
clip box, so it is pessimistic (typical differences are ~1e3 times smaller), and it is small
against any real change of the policy (a retrained or edited network moves actions by
percent, not by 1e-4).
"""

from __future__ import annotations

import numpy as np

FLOAT32_UNIT_ROUNDOFF = 2.0**-24
ACTIVATION_ULPS = 4.0
"""Allowance for the activation routine: vectorised ``tanhf`` variants are within 1-2 ulps
of the correctly rounded value (SLEEF's ``u10`` routines: 1.0 ulp; glibc: 2 ulps); 4 is
this module's margin. ``relu`` is exact."""


def gamma(k: int, u: float = FLOAT32_UNIT_ROUNDOFF) -> float:
    """Higham's ``gamma_k = k u / (1 - k u)`` (dimensionless)."""
    if k * u >= 1.0:
        raise ValueError(f"gamma({k}) undefined: k u = {k * u} >= 1")
    return k * u / (1.0 - k * u)


def mlp_output_bound(
    weights: list[np.ndarray], biases: list[np.ndarray], activation: str, input_bound: float
) -> np.ndarray:
    """Per output, the largest distance of a float32 evaluation from the exact output.

    ``weights[i]`` is layer i's (out x in) matrix and ``biases[i]`` its bias, as stored in a
    ``torch.nn.Linear``; the activation sits between layers, not after the last. Every
    input component is at most ``input_bound`` in size (the observation clip).
    """
    if activation not in ("tanh", "relu"):
        raise ValueError(f"no float32 error bound for activation '{activation}'")
    magnitude = None
    error = None
    for i, (w, b) in enumerate(zip(weights, biases)):
        w, b = np.abs(np.asarray(w, float)), np.abs(np.asarray(b, float))
        m_in = np.full(w.shape[1], input_bound) if magnitude is None else magnitude
        e_in = np.zeros(w.shape[1]) if error is None else error
        z_error = w @ e_in + gamma(w.shape[1] + 1) * (w @ m_in + b)
        z_magnitude = w @ m_in + b
        if i == len(weights) - 1:
            return z_error
        magnitude = np.minimum(z_magnitude, 1.0) if activation == "tanh" else z_magnitude
        ulps = ACTIVATION_ULPS if activation == "tanh" else 0.0
        error = z_error + ulps * FLOAT32_UNIT_ROUNDOFF * magnitude
    raise ValueError("a network needs at least one layer")


def policy_disagreement(policy) -> dict[str, np.ndarray]:
    """How far two CPUs may disagree on a :class:`~chem_apc.learning.policy.LearnedPolicy`.

    Returns ``action`` (per action component: twice the output bound; for a discrete policy
    the Q-values' bound, which tells how close two Q-values must be before the argmax may
    flip) and, for a continuous policy, ``u`` [input units] per MV: ``half * action``, the
    action map being affine (an absolute MV or an increment on the recorded last move).
    """
    linears = [m for m in policy.network if hasattr(m, "weight")]
    weights = [m.weight.detach().numpy() for m in linears]
    biases = [m.bias.detach().numpy() for m in linears]
    activation = policy.config["network"]["activation"]
    action = 2.0 * mlp_output_bound(weights, biases, activation, policy.scaling.clip)
    out = {"action": action}
    if policy.actions.kind == "box":
        out["u"] = policy.actions.half * action
    return out
