"""One gradient step per algorithm family, written once: the eager ``train`` runs it, ``compile_update`` compiles it.

A step is a short sequence: evaluate a target, take an optimizer step on a loss, soft-update the targets. The two
ways of running it differ only in what those three verbs do, so each family's step below is written against a
small interface (the *ops*), and the learner's own methods supply every loss (``td_target``, ``critic_loss``,
``_actor_and_aen_loss_terms``, :func:`~sb3_aen.common.entropy.ent_coef_loss`):

- :class:`EagerOps` (here): the learner's modules and its torch optimizers, exactly as SB3's ``train`` does it
  (``zero_grad``, ``backward``, ``step``; the critics frozen for the actor's loss; the learner's foreach soft
  update), so eager training is what it was, bit for bit (``benchmarks/check_same_result.py``);
- :class:`~sb3_aen.common.compiled_update.FunctionalOps`: the same verbs on a dict of tensors with
  ``torch.func.functional_call`` / ``grad`` and Adam written out, which ``torch.compile`` turns into one program.

:func:`td3_step` is Algorithm 1 of the paper (AEN-TD3; ITD3 and ``sb3_aen.TD3`` without the AEN), :func:`sac_step`
SAC's step with the AEN (AEN-SAC, AEN-TQC). AEN-CrossQ keeps its own ``train`` (its critics run the current and
the next batch in one Batch Renorm forward; it has no compiled step).
"""

from __future__ import annotations

from contextlib import nullcontext
from typing import Any

import torch as th

from sb3_aen.common.fast_update import frozen
from sb3_aen.common.squashed_gaussian import squashed_sample


def _partner_actions(model: Any, batch: Any) -> tuple[th.Tensor | None, th.Tensor | None]:
    """(a^o for the critics' loss, a^o for the actor's): the AEN learner's choice; none without an AEN."""
    choose = getattr(model, "_update_partner_actions", None)
    return (None, None) if choose is None else choose(batch)


def td3_step(model: Any, ops: Any, batch: Any, noise: th.Tensor | None, delayed: bool) -> list[th.Tensor | None]:
    """One gradient step of Algorithm 1: TD target, critics' step; every ``policy_delay``-th (``delayed``) the actor's
    and the AEN's step against the stepped critics and the soft update of every target. Returns the critics',
    the actor's and the AEN's losses (None where a step did not happen or there is no AEN).

    :param noise: the target-policy noise, N(0, target_policy_noise) of the actions' shape; None: ``td_target``
        draws it (the eager step, right after the sample).
    """
    critic_partner, partner = _partner_actions(model, batch)
    target_q = ops.evaluate(model.td_target, batch, noise)
    (critic_loss,) = ops.minimize(("critic",), model.critic_loss, batch, critic_partner, target_q)
    if not delayed:
        return [critic_loss, None, None]
    actor_loss, aen_loss = ops.minimize(("actor", "aen"), model._actor_and_aen_loss_terms, batch, partner,
                                        freeze_critic=True)
    ops.soft_update()
    return [critic_loss, actor_loss, aen_loss]


def _log_prob(model: Any, obs: th.Tensor, noise: th.Tensor | None) -> th.Tensor:
    return squashed_sample(model.actor, obs, noise)[1].reshape(-1, 1)


def _actor_terms(model: Any, batch: Any, partner: th.Tensor | None, noise: th.Tensor | None,
                 ent_coef: th.Tensor) -> tuple[th.Tensor, th.Tensor | None]:
    """a ~ pi(.|x) with the step's noise, then the learner's actor and AEN losses on it."""
    actions_pi, log_prob = squashed_sample(model.actor, batch.observations, noise)
    return model._actor_and_aen_loss_terms(batch, partner, actions_pi, log_prob.reshape(-1, 1), ent_coef)


def sac_step(model: Any, ops: Any, batch: Any, noise_pi: th.Tensor | None, noise_next: th.Tensor | None,
             update_targets: bool) -> list[th.Tensor | None]:
    """SAC's gradient step with the AEN: alpha's loss on log pi(a|x) (alpha itself taken before that step, as SAC
    uses it), the TD target and the critics' step, the actor's and the AEN's step against the stepped critics,
    and (``update_targets``) the soft update of the target critics and the target AEN. Returns the critics', the
    actor's and the AEN's losses, alpha and alpha's loss (None where there is none).

    :param noise_pi: the reparametrisation noise of a ~ pi(.|x); ``noise_next`` that of a' ~ pi(.|x') in the
        target. Drawn before the step in this order (None under gSDE: the actor's own noise).
    """
    critic_partner, partner = _partner_actions(model, batch)
    log_prob = ops.evaluate(_log_prob, model, batch.observations, noise_pi)
    ent_coef = ops.ent_coef()
    ent_loss = ops.minimize_ent_coef(log_prob)
    target = ops.evaluate(model.td_target, batch, ent_coef, noise_next)
    (critic_loss,) = ops.minimize(("critic",), model.critic_loss, batch, critic_partner, target)
    actor_loss, aen_loss = ops.minimize(("actor", "aen"), _actor_terms, model, batch, partner, noise_pi, ent_coef,
                                        freeze_critic=True)
    if update_targets:
        ops.soft_update()
    return [critic_loss, actor_loss, aen_loss, ent_coef.reshape(()), ent_loss]


class EagerOps:
    """The verbs of a step on the learner's own modules and torch optimizers (what SB3's ``train`` does)."""

    def __init__(self, model: Any) -> None:
        self.model = model

    def evaluate(self, fn: Any, *args: Any) -> Any:
        return fn(*args)

    def minimize(self, keys: tuple[str, ...], fn: Any, *args: Any, freeze_critic: bool = False) -> tuple[Any, ...]:
        """One optimizer step of the networks ``keys`` (those the learner has) on the sum of ``fn``'s losses: one
        backward for all (each loss depends on its own network only), then each optimizer's step."""
        with frozen(self.model.critic) if freeze_critic else nullcontext():
            out = fn(*args)
        losses = out if isinstance(out, tuple) else (out,)
        optimizers = [getattr(self.model, key).optimizer for key in keys if getattr(self.model, key, None) is not None]
        for optimizer in optimizers:
            optimizer.zero_grad()
        total = losses[0] if len(losses) == 1 or losses[1] is None else losses[0] + losses[1]
        total.backward()
        for optimizer in reversed(optimizers):  # the AEN's before the actor's, as the step always did (independent)
            optimizer.step()
        return losses

    def ent_coef(self) -> th.Tensor:
        return self.model._current_ent_coef()

    def minimize_ent_coef(self, log_prob: th.Tensor) -> th.Tensor | None:
        return self.model._step_ent_coef(log_prob)

    def soft_update(self) -> None:
        self.model._soft_update_targets()
