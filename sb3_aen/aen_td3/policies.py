"""Networks of AEN-TD3: actor pi(s^i), Action Estimation Network e(s^{-i}), twin critics Q_j(x, a^i, a^o)."""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.td3.policies import Actor, TD3Policy
from torch import nn

from sb3_aen.common.actor_average import make_average
from sb3_aen.common.aen_policy import ActionEstimator, AENPolicyMixin, SliceExtractor
from sb3_aen.common.layout import ObservationLayout

__all__ = ["AENTD3Policy", "ActionEstimator", "MlpPolicy", "SliceExtractor"]


class AENTD3Policy(AENPolicyMixin, TD3Policy):
    """TD3's policy with the actor restricted to s^i, an AEN on s^{-i} and critics on (x, a^i, a^o).

    :param observation_space: the agent's observation space x = (s^i, s^{-i} [, shared]).
    :param action_space: the agent's own action space (a^i).
    :param lr_schedule: learning rate schedule.
    :param observation_layout: :class:`ObservationLayout` (or its dict form) splitting x.
    :param partner_action_space: Box of the partners' actions a^{-i} (concatenated in partner order).
    :param independent: ablation "ITD3": no AEN, critics on (x, a^i) only.
    :param net_arch: hidden layers; a list for all networks or ``dict(pi=..., qf=...)``. The paper uses
        128-unit layers for the decentralized agents.
    :param actor_view: what the actor reads: ``"own"`` (s^i, the paper's pi(s^i)) or ``"local"`` (all of x).
    :param aen_net_arch: hidden layers of the AEN; defaults to the actor's (the paper: same structure).
    :param actor_average: keep ``actor_average``, a running average of the actor's weights that deterministic
        actions use (the algorithm's ``actor_average_rate`` sets it and moves it; see
        :mod:`sb3_aen.common.actor_average`).
    :param critic_layer_norm: layer normalisation after every hidden layer of the critics
        (:class:`~sb3_aen.common.critic_norm.LayerNormCritic`).
    Other parameters as in :class:`stable_baselines3.td3.policies.TD3Policy`.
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
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = False,
        actor_view: str = "own",
        actor_average: bool = False,
        critic_layer_norm: bool = False,
    ):
        if not isinstance(critic_layer_norm, bool):
            raise ValueError(f"critic_layer_norm must be True or False, got {critic_layer_norm!r}")
        self.critic_layer_norm = critic_layer_norm  # read by make_critic, which the SB3 constructor calls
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
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            n_critics=n_critics,
            share_features_extractor=False,
        )
        self.keeps_actor_average = bool(actor_average)
        self.actor_average = make_average(self.actor) if self.keeps_actor_average else None

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        # Exploration (deterministic=False) and every loss read the online actor; what a run hands out, the average.
        actor = self.actor_average if deterministic and self.actor_average is not None else self.actor
        return actor(observation)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "actor_average": self.keeps_actor_average,
                "critic_layer_norm": self.critic_layer_norm}

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> Actor:
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, self.actor_extractor())
        return Actor(**actor_kwargs).to(self.device)


MlpPolicy = AENTD3Policy
