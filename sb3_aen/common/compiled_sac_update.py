"""AEN-SAC's and AEN-TQC's gradient step as one compiled program (``compile_update=True``, issue 38).

The machinery is :mod:`sb3_aen.common.compiled_update`'s: the learner's tensors gathered once, each gradient step
one call of a pure function of them that ``torch.compile`` compiles once, Adam written out, the results copied
back into the learner's parameters and optimizer states, Adam's scalars and the random draws made outside.

The step itself is :func:`~sb3_aen.common.gradient_step.sac_step`, the function the eager ``train`` of AEN-SAC
and AEN-TQC runs too; here it runs on :class:`~sb3_aen.common.compiled_update.FunctionalOps` (each loss, a learner
method, inside one ``torch.func.functional_call`` of all its networks, differentiated by ``torch.func.grad``, Adam
written out). What this module adds is the SAC family's inputs (the noises, alpha) and state (alpha's tensor and
its Adam).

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

from typing import Any, NamedTuple

import torch as th

from sb3_aen.common.buffers import AENReplayBufferSamples
from sb3_aen.common.compiled_update import CompiledTD3Update, FunctionalOps
from sb3_aen.common.gradient_step import sac_step
from sb3_aen.common.squashed_gaussian import draw_noise

SAC_NETWORKS = ("critic", "critic_target", "actor", "aen", "aen_target")


class SACStepConfig(NamedTuple):
    """The plain values of a SAC-family step (see :class:`~sb3_aen.common.compiled_update.StepConfig`)."""

    tau: float
    target_entropy: float
    adam: tuple[tuple[str, float, float, float], ...]
    names: tuple[tuple[str, tuple[str, ...]], ...]  # (key, its parameter names) for every tensor set


def _apply(model, nets, config, s, inputs, scalars, flag: bool) -> list[th.Tensor | None]:
    """One SAC-family step (:func:`~sb3_aen.common.gradient_step.sac_step`) on ``s``, written into it."""
    batch, noise_pi, noise_next, fixed_ent_coef = inputs
    ops = FunctionalOps(nets, config, s, scalars, fixed_ent_coef)
    outputs = sac_step(model, ops, batch, noise_pi, noise_next, flag)  # flag: the targets move this step
    ops.write_back()
    return outputs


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

    program = staticmethod(_apply)

    @property
    def state_keys(self) -> list[str]:
        return [*self.nets, *(["ent_coef"] if self._learns_alpha else [])]

    def _parameters(self, key: str) -> list[th.Tensor]:
        return [self.model.log_ent_coef] if key == "ent_coef" else super()._parameters(key)

    def _first_parameter(self, key: str) -> th.Tensor:
        return self.model.log_ent_coef if key == "ent_coef" else super()._first_parameter(key)

    def config(self) -> SACStepConfig:  # type: ignore[override]
        m = self.model
        return SACStepConfig(tau=float(m.tau), target_entropy=float(m.target_entropy), adam=self._adam_config(),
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
