"""Networks of AEN-TQC: squashed-Gaussian actor pi(.|s^i), AEN e(s^{-i}), quantile critics Z_j(x, a^i, a^o)."""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from sb3_contrib.tqc.policies import Actor, Critic, TQCPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from sb3_aen.common.aen_policy import AENPolicyMixin
from sb3_aen.common.layout import ObservationLayout

__all__ = ["AENTQCPolicy", "MlpPolicy"]


class AENTQCPolicy(AENPolicyMixin, TQCPolicy):
    """TQC's policy with the actor restricted to s^i, an AEN on s^{-i} and quantile critics on (x, a^i, a^o).

    The actor is TQC's squashed Gaussian; the AEN is deterministic (tanh), as in AEN-TD3 and AEN-SAC.

    :param observation_space: the agent's observation space x = (s^i, s^{-i} [, shared]).
    :param action_space: the agent's own action space (a^i).
    :param lr_schedule: learning rate schedule.
    :param observation_layout: :class:`ObservationLayout` (or its dict form) splitting x.
    :param partner_action_space: Box of the partners' actions a^{-i} (concatenated in partner order).
    :param independent: ablation: no AEN, critics on (x, a^i) only (independent TQC).
    :param net_arch: hidden layers; a list for all networks or ``dict(pi=..., qf=...)`` (default 128, 128 as
        AEN-TD3's, not TQC's 256, 256).
    :param aen_net_arch: hidden layers of the AEN; defaults to the actor's.
    :param n_quantiles: quantiles per critic.
    :param n_critics: number of quantile critics.
    :param actor_view: what the actor reads: ``"own"`` (s^i, the paper's pi(s^i)) or ``"local"`` (all of x).
    Other parameters as in :class:`sb3_contrib.tqc.policies.TQCPolicy`.
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        observation_layout: ObservationLayout | dict[str, Any] | None = None,
        partner_action_space: spaces.Box | None = None,
        independent: bool = False,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        aen_net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        use_sde: bool = False,
        log_std_init: float = -3,
        use_expln: bool = False,
        clip_mean: float = 2.0,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_quantiles: int = 25,
        n_critics: int = 2,
        share_features_extractor: bool = False,
        actor_view: str = "own",
    ):
        self._init_aen_policy(
            observation_space, observation_layout, partner_action_space, independent, aen_net_arch,
            share_features_extractor, actor_view,
        )
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=[128, 128] if net_arch is None else net_arch,
            activation_fn=activation_fn,
            use_sde=use_sde,
            log_std_init=log_std_init,
            use_expln=use_expln,
            clip_mean=clip_mean,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            n_quantiles=n_quantiles,
            n_critics=n_critics,
            share_features_extractor=False,
        )

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> Actor:
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, self.actor_extractor())
        return Actor(**actor_kwargs).to(self.device)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> Critic:  # type: ignore[override]
        return Critic(**self.aen_critic_kwargs(features_extractor)).to(self.device)


MlpPolicy = AENTQCPolicy
