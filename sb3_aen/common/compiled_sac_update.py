"""AEN-SAC's and AEN-TQC's gradient step as one compiled program (``compile_update=True``, issue 38).

The machinery is :mod:`sb3_aen.common.compiled_update`'s: the learner's tensors gathered once, each gradient step
one call of a pure function of them that ``torch.compile`` compiles once, Adam written out, the results copied
back into the learner's parameters and optimizer states, Adam's scalars and the random draws made outside.

What this module does not do is restate the losses. They are the learner's own methods, the ones its eager
``train`` calls: ``td_target``, ``critic_loss``, ``_actor_and_aen_loss_terms`` and
:func:`~sb3_aen.common.entropy.ent_coef_loss`. The program runs each inside one ``torch.func.functional_call`` of
all the learner's networks (:class:`~sb3_aen.common.compiled_update.Networks`),
which puts the tensors being differentiated into the very modules those methods read (``self.critic``,
``self.actor``, ``self.aen_target``, ...). So a change to a loss is made once,
in the algorithm class, and reaches both paths. Written here is only the order of one step, which is SAC's
(and the eager ``train``'s): alpha's loss on log pi(a|x), then the TD target with alpha before that step, the
critics' loss and Adam step, the actor's and the AEN's losses against the stepped critics (one gradient for both)
and their Adam steps, and every ``target_update_interval``-th step of the call the soft update of the target
critics and the target AEN.

Random numbers: the two reparametrisation noises of a step (a ~ pi(.|x) for the actor and alpha, a' ~ pi(.|x')
in the target) are drawn before the program from torch's RNG, in the order the eager step draws them
(:func:`~sb3_aen.common.squashed_gaussian.policy_noise`), so the compiled and the eager learner see the same
noise; inductor's own random numbers would not be torch's stream.

Covered: AEN-SAC and AEN-TQC (and their ``independent=True`` ablations) with Adam (no weight decay, amsgrad or
maximize), MLP networks, a learned or fixed alpha, the paper's AEN objective and critics on the stored estimate,
the behaviour-cloning term, either ``actor_view``. Not covered, refused by name: gSDE (``use_sde``), the observed
AEN objectives, ``critic_partner_action="observed"``. AEN-CrossQ has no compiled step (its Batch Renorm layers
update running statistics inside the critics' forward, which this functional form does not carry).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import torch as th
from torch.func import functional_call, grad

from sb3_aen.common.buffers import AENReplayBufferSamples
from sb3_aen.common.compiled_update import CompiledTD3Update, Networks, _adam, network_weights
from sb3_aen.common.entropy import ent_coef_loss
from sb3_aen.common.squashed_gaussian import draw_noise, squashed_sample

SAC_NETWORKS = ("critic", "critic_target", "actor", "aen", "aen_target")


class SACStepConfig(NamedTuple):
    """The plain values of a SAC-family step (see :class:`~sb3_aen.common.compiled_update.StepConfig`)."""

    has_aen: bool
    learns_ent_coef: bool
    tau: float
    target_entropy: float
    adam: tuple[tuple[str, float, float, float], ...]
    names: tuple[tuple[str, tuple[str, ...]], ...]  # (key, its parameter names) for every tensor set


def _actor_terms(model: Any, batch: AENReplayBufferSamples, partner: th.Tensor | None, noise: th.Tensor,
                 ent_coef: th.Tensor) -> tuple[th.Tensor, th.Tensor | None]:
    """a ~ pi(.|x) with the step's noise, then the learner's actor and AEN losses on it."""
    actions_pi, log_prob = squashed_sample(model.actor, batch.observations, noise)
    return model._actor_and_aen_loss_terms(batch, partner, actions_pi, log_prob.reshape(-1, 1), ent_coef)


def _step(model: Any, nets: Networks, config: SACStepConfig, s: dict[str, list[th.Tensor]], inputs: tuple[Any, ...],
          scalars: dict[str, th.Tensor], update_targets: bool) -> tuple[dict[str, list[th.Tensor]], list[th.Tensor | None]]:
    """One SAC-family gradient step on the tensors ``s``: the new values of those it changes, and its outputs
    (critic loss, actor loss, AEN loss, alpha, alpha's loss)."""
    batch, noise_pi, noise_next, fixed_ent_coef = inputs
    partner = batch.partner_actions if config.has_aen else None
    weights = network_weights(config, s)
    new: dict[str, list[th.Tensor]] = {}

    # alpha: its loss on log pi(a|x) of this batch, alpha itself taken before its step (as SAC uses it)
    _, log_prob = functional_call(nets, weights, (squashed_sample, model.actor, batch.observations, noise_pi))
    log_prob = log_prob.reshape(-1, 1)
    if config.learns_ent_coef:
        ent_coef = th.exp(s["ent_coef"][0])

        def temperature_loss(params: list[th.Tensor]) -> tuple[th.Tensor, th.Tensor]:
            loss = ent_coef_loss(params[0], log_prob, config.target_entropy)
            return loss, loss

        grads, alpha_loss = grad(temperature_loss, has_aux=True)(s["ent_coef"])
        new["ent_coef"], new["ent_coef_m"], new["ent_coef_v"] = _adam(
            config, "ent_coef", s["ent_coef"], grads, s["ent_coef_m"], s["ent_coef_v"], scalars["ent_coef"])
        outputs_alpha: list[th.Tensor | None] = [ent_coef.reshape(()), alpha_loss]
    else:
        ent_coef = fixed_ent_coef
        outputs_alpha = [ent_coef.reshape(())]

    target = functional_call(nets, weights, (model.td_target, batch, ent_coef, noise_next))

    def critic_loss(params: list[th.Tensor]) -> tuple[th.Tensor, th.Tensor]:
        loss = functional_call(nets, network_weights(config, s, critic=params), (model.critic_loss, batch, partner, target))
        return loss, loss

    grads, c_loss = grad(critic_loss, has_aux=True)(s["critic"])
    new["critic"], new["critic_m"], new["critic_v"] = _adam(config, "critic", s["critic"], grads, s["critic_m"],
                                                            s["critic_v"], scalars["critic"])
    trained = ("actor", "aen") if config.has_aen else ("actor",)

    def actor_and_aen_loss(params: tuple[list[th.Tensor], ...]) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor]]:
        # the actor and the AEN against the critics after their step (constants here)
        w = network_weights(config, s, critic=new["critic"], **dict(zip(trained, params, strict=True)))
        a_loss, e_loss = functional_call(nets, w, (_actor_terms, model, batch, partner, noise_pi, ent_coef))
        if e_loss is None:
            return a_loss, (a_loss, a_loss)
        return a_loss + e_loss, (a_loss, e_loss)  # one gradient for both, as the eager step

    grads, (a_loss, e_loss) = grad(actor_and_aen_loss, has_aux=True)(tuple(s[key] for key in trained))
    for k, key in enumerate(trained):
        new[key], new[key + "_m"], new[key + "_v"] = _adam(config, key, s[key], grads[k], s[key + "_m"],
                                                           s[key + "_v"], scalars[key])
    if update_targets:  # SB3's polyak update, per tensor: target.mul_(1 - tau); target.add_(online, alpha=tau)
        for key in ("critic", "aen") if config.has_aen else ("critic",):
            new[key + "_target"] = [th.add(t * (1 - config.tau), o, alpha=config.tau)
                                    for t, o in zip(s[key + "_target"], new[key], strict=True)]
    return new, [c_loss, a_loss, e_loss if config.has_aen else None, *outputs_alpha]


def _apply(model, nets, config, s, inputs, scalars, update_targets: bool) -> list[th.Tensor | None]:
    new, outputs = _step(model, nets, config, s, inputs, scalars, update_targets)
    for key, values in new.items():  # in the compiled program: mutations of its inputs
        for tensor, value in zip(s[key], values, strict=True):
            tensor.copy_(value)
    return outputs


_compiled_apply: Any = None


def _compiled() -> Any:
    """The one compiled ``_apply`` of this process (built on first use)."""
    global _compiled_apply
    if _compiled_apply is None:
        _compiled_apply = th.compile(_apply, fullgraph=True, dynamic=False)
    return _compiled_apply


class CompiledSACUpdate(CompiledTD3Update):
    """``model.train(gradient_steps, batch_size)`` for AEN-SAC / AEN-TQC, each step one call of :func:`_step`.

    :param model: an ``AENSAC`` or ``AENTQC`` (see the module's "Covered").
    :param compiled: ``False`` runs the same function eagerly (the tests' control).
    """

    networks = SAC_NETWORKS
    outputs = (("critic", "critic_loss"), ("actor", "actor_loss"), ("aen", "aen_loss"), ("ent_coef", "ent_coef"),
               ("ent_coef_loss", "ent_coef_loss"))

    def __init__(self, model: Any, compiled: bool = True) -> None:
        super().__init__(model, compiled)
        self._names = (*self._names, *((("ent_coef", ("log_ent_coef",)),) if self._learns_alpha else ()))

    @property
    def _learns_alpha(self) -> bool:
        return getattr(self.model, "ent_coef_optimizer", None) is not None

    @staticmethod
    def _pure_step(*args: Any) -> Sequence[th.Tensor | None]:
        return _apply(*args)

    @staticmethod
    def _compile() -> Any:
        return _compiled()

    @property
    def state_keys(self) -> list[str]:
        return [*self.nets, *(["ent_coef"] if self._learns_alpha else [])]

    def _parameters(self, key: str) -> list[th.Tensor]:
        return [self.model.log_ent_coef] if key == "ent_coef" else super()._parameters(key)

    def _first_parameter(self, key: str) -> th.Tensor:
        return self.model.log_ent_coef if key == "ent_coef" else super()._first_parameter(key)

    def config(self) -> SACStepConfig:  # type: ignore[override]
        m = self.model
        return SACStepConfig(has_aen=getattr(m, "aen", None) is not None, learns_ent_coef=self._learns_alpha,
                             tau=float(m.tau), target_entropy=float(m.target_entropy), adam=self._adam_config(),
                             names=self._names)

    def _begin_step(self, index: int) -> bool:
        """Whether step ``index`` of this call moves the targets (SAC counts ``index``, not ``_n_updates``)."""
        return index % self.model.target_update_interval == 0

    def _end_train(self, gradient_steps: int) -> None:
        self.model._n_updates += gradient_steps

    def _inputs(self, sample: Any) -> tuple[Any, ...]:
        batch = AENReplayBufferSamples(sample.observations, sample.actions, sample.next_observations, sample.dones,
                                       sample.rewards, sample.partner_actions, getattr(sample, "discounts", None))
        # the eager step's two draws, in its order: a ~ pi(.|x), then a' ~ pi(.|x') in the target
        noise_pi, noise_next = draw_noise(sample.actions), draw_noise(sample.actions)
        return batch, noise_pi, noise_next, getattr(self.model, "ent_coef_tensor", None)  # None: alpha is learned

    def _optimized(self, flag: bool) -> tuple[str, ...]:
        return ("ent_coef", "critic", "actor", "aen")

    def _step_args(self, config: Any, state: dict, batch: tuple, scalars: dict, flag: bool) -> tuple[Any, ...]:
        return (self.model, self.modules, config, state, batch, scalars, flag)
