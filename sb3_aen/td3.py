"""SB3's TD3 with the exploration options AEN-TD3 has (for the paper's centralized baseline).

With ``warmup_action_std=None``, ``actor_init_scale=None`` and ``actor_bc_weight=None`` (the defaults) it is
exactly :class:`stable_baselines3.TD3`, step for step and bit for bit; zips it writes load with either class.
Its ``train`` is SB3's in fewer calls (``sb3_aen.common.fast_update``: the same arithmetic).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import TD3 as SB3TD3
from torch.nn import functional as F

from sb3_aen.common.compiled_update import CompiledUpdateMixin
from sb3_aen.common.exploration import ExplorationOptionsMixin
from sb3_aen.common.fast_update import FastUpdateMixin, SoftUpdate, set_training_mode
from sb3_aen.common.gradient_step import EagerOps, td3_step


class TD3(CompiledUpdateMixin, FastUpdateMixin, ExplorationOptionsMixin, SB3TD3):
    """:class:`stable_baselines3.TD3` plus ``warmup_action_std``, ``actor_init_scale`` and ``actor_bc_weight``.

    :param warmup_action_std: warm-up actions from N(0, std) in the rescaled [-1, 1] action space (None: uniform).
    :param actor_init_scale: scale of the actor's last layer at construction (None: PyTorch's default).
    :param actor_bc_weight: weight of the behaviour-cloning term on the actor (None: TD3's actor loss); see
        :mod:`sb3_aen.common.exploration`.
    :param compile_update: each gradient step as one ``torch.compile``d program (the same math at float tolerance;
        see :mod:`sb3_aen.common.compiled_update`). Saved in the zip.
    Every other parameter as in :class:`stable_baselines3.TD3`, except that ``policy_kwargs["net_arch"]``
    defaults to the paper's centralized baseline, [256, 256] (SB3's default is [400, 300]).
    """

    def __init__(
        self,
        *args: Any,
        warmup_action_std: float | None = None,
        actor_init_scale: float | None = None,
        actor_bc_weight: float | None = None,
        compile_update: bool = False,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        policy_kwargs = dict(kwargs.pop("policy_kwargs", None) or {})
        policy_kwargs.setdefault("net_arch", [256, 256])
        # mypy: *args could fill the positional policy_kwargs; the callers pass policy and env only
        super().__init__(*args, policy_kwargs=policy_kwargs, _init_setup_model=False, **kwargs)  # type: ignore[misc]
        self._set_exploration_options(warmup_action_std, actor_init_scale, actor_bc_weight)
        self._set_compile_update(compile_update)
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        self._apply_actor_init_scale()
        self._setup_compiled_update_check()

    def _target_networks(self) -> SoftUpdate:
        return SoftUpdate(
            [(self.critic.parameters(), self.critic_target.parameters()),
             (self.actor.parameters(), self.actor_target.parameters())],
            [(self.critic_batch_norm_stats, self.critic_batch_norm_stats_target),
             (self.actor_batch_norm_stats, self.actor_batch_norm_stats_target)],
        )

    # -- the step's losses (the compiled step calls the same methods: sb3_aen.common.compiled_update) ---------------
    def td_target(self, batch: Any, noise: th.Tensor | None = None) -> th.Tensor:
        """y = r + gamma (1 - done) min_j Q'_j(x', clip(pi'(x') + clip(noise, -c, c), -1, 1)) (SB3's TD3);
        ``noise`` ~ N(0, target_policy_noise) of the actions' shape, ``None``: drawn here from torch's RNG."""
        discounts = batch.discounts if batch.discounts is not None else self.gamma
        with th.no_grad():
            if noise is None:
                noise = batch.actions.clone().data.normal_(0, self.target_policy_noise)
            noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
            next_actions = (self.actor_target(batch.next_observations) + noise).clamp(-1, 1)
            next_q = th.cat(self.critic_target(batch.next_observations, next_actions), dim=1)
            next_q, _ = th.min(next_q, dim=1, keepdim=True)
            return batch.rewards + (1 - batch.dones) * discounts * next_q

    def critic_loss(self, batch: Any, _partner: None, target_q: th.Tensor) -> th.Tensor:
        """sum_j MSE(Q_j(x, a), y)."""
        loss = sum(F.mse_loss(q, target_q) for q in self.critic(batch.observations, batch.actions))
        assert isinstance(loss, th.Tensor)
        return loss

    def _actor_and_aen_loss_terms(self, batch: Any, _partner: None) -> tuple[th.Tensor, None]:
        """The actor's loss, -Q_1(x, pi(x)) (or TD3+BC's with the behaviour-cloning term); there is no AEN."""
        own = self.actor(batch.observations)
        return self._actor_objective(self.critic.q1_forward(batch.observations, own), own, batch.actions), None

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        # SB3's TD3.train (2.9) with one change of loss: the actor's is _actor_objective (-Q_1 unless the BC term is
        # on). And fewer calls, same arithmetic: the critic frozen for the actor's backward (SB3 lets it collect a
        # gradient that its next zero_grad drops), one flat mode switch, all polyak updates at once.
        if self.compile_update:
            return self._compiled_train(gradient_steps, batch_size, [self.actor.optimizer, self.critic.optimizer])
        set_training_mode(self.policy, [self.actor, self.critic], True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        actor_losses, critic_losses = [], []
        ops = EagerOps(self)
        for _ in range(gradient_steps):
            self._n_updates += 1
            batch = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            critic_loss, actor_loss, _ = td3_step(self, ops, batch, None, self._n_updates % self.policy_delay == 0)
            critic_losses.append(critic_loss.item())  # type: ignore[union-attr]
            if actor_loss is not None:
                actor_losses.append(actor_loss.item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if actor_losses:
            self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
