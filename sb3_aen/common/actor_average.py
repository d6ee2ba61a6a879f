"""A running (Polyak / EMA) average of the actor's weights, for the policy a run hands out (issue 36, item 2).

A team that has learned the lift can unlearn it for thousands of steps and learn it back (study_local's seed 5
lifts in every evaluation from 8k to 26k, in none from 28k to 40k, again at 48k-50k), so the policy a user gets
depends on when training stops. With ``actor_average_rate=r`` the learner keeps, beside its online actor, the
average ``a' <- (1 - r) a' + r a`` taken after every gradient step (``1/r`` steps is its memory; the average
starts as the actor itself). Deterministic actions come from the average: the periodic evaluation and so
``best/``, ``evaluate``, the judges, ``export`` and ``deploy`` (``policy._predict(obs, deterministic=True)``);
exploration (``deterministic=False``) and every loss read the online actor.

So training itself does not change: with and without the option a seed collects the same transitions and
takes the same gradient steps (the average is read by nothing the update uses, and draws no random number);
``tests/test_actor_average.py`` checks the weights. That also makes every run with the option its own
baseline: judging its snapshots with ``actor="online"`` (:func:`use_online_actor`) is the run without it.

The average lives in the policy (``policy.actor_average``, saved in the zip with the rest of its weights), the
rate in the algorithm (``model.actor_average_rate``, in the zip's data).
"""

from __future__ import annotations

import copy
import math
from typing import Any

import torch as th
from torch import nn


def check_rate(rate: Any, where: str = "actor_average_rate") -> float | None:
    """``None`` (no average) or a float in (0, 1]; anything else is refused by name."""
    if rate is None:
        return None
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 0.0 < float(rate) <= 1.0:
        raise ValueError(
            f"{where} must be None (no average) or a number in (0, 1] (the online actor's weight in the running "
            f"average per gradient step, e.g. 0.0005: a memory of ~2,000 steps), got {rate!r}"
        )
    return float(rate)


def make_average(actor: nn.Module) -> nn.Module:
    """A frozen copy of ``actor`` (same device, no gradients, eval mode): the average's starting point."""
    average = copy.deepcopy(actor)
    average.requires_grad_(False)
    average.train(False)
    optimizer = getattr(average, "optimizer", None)
    if optimizer is not None:  # SB3 hangs the optimizer on the actor: the copy must not carry a second one
        del average.optimizer
    return average


def sync_average(average: nn.Module | None, actor: nn.Module) -> None:
    """Set the average to the actor's current weights (after an initialisation that changed them)."""
    if average is not None:
        average.load_state_dict(actor.state_dict())


def update_average(average: nn.Module, actor: nn.Module, rate: float, steps: int = 1) -> None:
    """``steps`` updates ``a' <- (1 - rate) a' + rate a`` against the actor's weights now, as one.

    For one gradient step per call (``train_freq=1, gradient_steps=1``, every preset) this is the update after
    each step exactly; for several steps per call the steps in between count with the call's final weights.
    """
    if steps <= 0:
        return
    weight = 1.0 - math.pow(1.0 - rate, steps)
    with th.no_grad():
        targets = list(average.parameters()) + list(average.buffers())
        sources = list(actor.parameters()) + list(actor.buffers())
        floats = [(t, s) for t, s in zip(targets, sources, strict=True) if t.is_floating_point()]
        if floats:
            th._foreach_lerp_([t for t, _ in floats], [s for _, s in floats], weight)


def use_online_actor(model: Any) -> bool:
    """Make a loaded model act with its online actor (the run as if trained without the option).

    Returns whether the model had an average to set aside. Used by the judges' ``--actor online``.
    """
    policy = getattr(model, "policy", None)
    if getattr(policy, "actor_average", None) is None:
        return False
    policy.actor_average = None  # type: ignore[union-attr]
    return True
