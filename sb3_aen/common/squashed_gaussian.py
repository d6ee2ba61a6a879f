"""The SAC family's action sample with its noise given: ``a = tanh(mu + eps sigma)`` and ``log pi(a|x)``.

SB3's ``actor.action_log_prob(x)`` draws ``eps`` inside the distribution (``Normal.rsample``). A gradient step that
is one compiled program cannot draw inside (inductor's random numbers are not torch's eager stream), so the SAC
family's step draws ``eps`` itself, before the step, in the order the eager step used to draw it, and passes it
here. The arithmetic is SB3's ``SquashedDiagGaussianDistribution`` op for op (``tests/test_squashed_gaussian.py``
checks it bit for bit against ``action_log_prob`` from the same RNG state), so eager training is unchanged.
"""

from __future__ import annotations

import math
from typing import Any

import torch as th

_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))  # as torch.distributions.Normal.log_prob computes it


def draw_noise(actions: th.Tensor) -> th.Tensor:
    """A standard normal of the actions' shape from torch's RNG, drawn as ``Normal.rsample`` draws it."""
    return th.empty(actions.shape, dtype=actions.dtype, device=actions.device).normal_()


def policy_noise(use_sde: bool, actions: th.Tensor) -> th.Tensor | None:
    """The noise of one action sample of the SAC family's step: :func:`draw_noise`, or ``None`` under gSDE."""
    return None if use_sde else draw_noise(actions)


def squashed_sample(actor: Any, obs: th.Tensor, eps: th.Tensor | None) -> tuple[th.Tensor, th.Tensor]:
    """``(a, log pi(a|obs))`` of the SAC-family ``actor`` with the reparametrisation noise ``eps``.

    ``eps=None`` (gSDE, whose noise is the actor's exploration matrix): SB3's own ``actor.action_log_prob``.
    """
    if eps is None:
        return actor.action_log_prob(obs)
    mean, log_std, _ = actor.get_action_dist_params(obs)
    std = th.ones_like(mean) * log_std.exp()  # DiagGaussianDistribution.proba_distribution
    gaussian = mean + eps * std  # Normal.rsample
    actions = th.tanh(gaussian)
    log_prob = (-((gaussian - mean) ** 2) / (2 * std**2) - std.log() - _LOG_SQRT_2PI).sum(dim=1)  # Normal.log_prob
    # the tanh correction of SquashedDiagGaussianDistribution.log_prob (its epsilon keeps the log finite)
    return actions, log_prob - th.sum(th.log(1 - actions**2 + actor.action_dist.epsilon), dim=1)
