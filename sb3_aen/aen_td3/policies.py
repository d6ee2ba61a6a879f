"""Networks of AEN-TD3: actor pi(s^i), Action Estimation Network e(s^{-i}), twin critics Q_j(x, a^i, a^o)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.td3.policies import Actor, TD3Policy
from torch import nn

from sb3_aen.aen_td3.layout import ObservationLayout


class SliceExtractor(BaseFeaturesExtractor):
    """Features = a fixed subset of the flat observation (s^i for the actor, s^{-i} for the AEN).

    :param observation_space: the agent's whole observation space (x).
    :param indices: which entries of x to keep, in order.
    """

    def __init__(self, observation_space: spaces.Box, indices: list[int] | np.ndarray):
        indices = [int(i) for i in indices]
        super().__init__(observation_space, features_dim=len(indices))
        self.indices = indices
        # A buffer (not a parameter): moves with .to(device), saved in state_dict, never trained.
        self.register_buffer("_index", th.as_tensor(indices, dtype=th.long), persistent=False)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return observations.flatten(1).index_select(1, self._index)


class ActionEstimator(Actor):
    """The AEN: the actor's structure (MLP, tanh) on the partners' state, estimating their actions.

    Outputs are in [-1, 1], the partners' action space rescaled like SB3 rescales the agent's own actions;
    :meth:`AENTD3Policy.unscale_partner_action` maps them to the partners' bounds.
    """


def _require_layout(observation_layout: Any) -> ObservationLayout:
    if observation_layout is None:
        raise ValueError(
            "AEN-TD3 needs observation_layout=ObservationLayout(own=..., partners=..., shared=...) telling which "
            "entries of the observation are the agent's own state, its partners' state and shared features "
            "(sb3_aen.multiagent builds it for you from a PettingZoo env)"
        )
    return ObservationLayout.coerce(observation_layout)


def _require_partner_space(partner_action_space: Any) -> spaces.Box:
    if partner_action_space is None:
        raise ValueError("AEN-TD3 needs partner_action_space, a gymnasium Box of the partners' joint action")
    if not isinstance(partner_action_space, spaces.Box) or len(partner_action_space.shape) != 1:
        raise ValueError(f"partner_action_space must be a 1-D gymnasium Box, got {partner_action_space}")
    if not (np.all(np.isfinite(partner_action_space.low)) and np.all(np.isfinite(partner_action_space.high))):
        raise ValueError("partner_action_space must be bounded: the AEN's tanh output is scaled to its bounds")
    return partner_action_space


class AENTD3Policy(TD3Policy):
    """TD3's policy with the actor restricted to s^i, an AEN on s^{-i} and critics on (x, a^i, a^o).

    :param observation_space: the agent's observation space x = (s^i, s^{-i} [, shared]).
    :param action_space: the agent's own action space (a^i).
    :param lr_schedule: learning rate schedule.
    :param observation_layout: :class:`ObservationLayout` (or its dict form) splitting x.
    :param partner_action_space: Box of the partners' actions a^{-i} (concatenated in partner order).
    :param independent: ablation "ITD3": no AEN, critics on (x, a^i) only.
    :param net_arch: hidden layers; a list for all networks or ``dict(pi=..., qf=...)``. The paper uses
        128-unit layers for the decentralized agents.
    :param aen_net_arch: hidden layers of the AEN; defaults to the actor's (the paper: same structure).
    Other parameters as in :class:`stable_baselines3.td3.policies.TD3Policy`.
    """

    aen: ActionEstimator | None
    aen_target: ActionEstimator | None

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
    ):
        self.observation_layout = _require_layout(observation_layout)
        self.observation_layout.validate(observation_space)
        self.partner_action_space = _require_partner_space(partner_action_space)
        if share_features_extractor:
            raise ValueError(
                "AENTD3Policy: share_features_extractor=True is not supported (actor and critic see different inputs)"
            )
        self.independent = bool(independent)
        self.aen_net_arch = aen_net_arch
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

    # -- network construction ------------------------------------------------------------------------
    @property
    def partner_action_dim(self) -> int:
        return int(self.partner_action_space.shape[0])

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)  # actor, critics, their targets and optimizers (via make_actor / make_critic)
        if self.independent:
            self.aen, self.aen_target = None, None
            return
        self.aen = self.make_aen()
        self.aen_target = self.make_aen()
        self.aen_target.load_state_dict(self.aen.state_dict())
        self.aen.optimizer = self.optimizer_class(
            self.aen.parameters(),
            lr=lr_schedule(1),  # type: ignore[call-arg]
            **self.optimizer_kwargs,
        )
        self.aen_target.set_training_mode(False)

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> Actor:
        extractor = SliceExtractor(self.observation_space, self.observation_layout.own_indices)  # type: ignore[arg-type]
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, extractor)
        return Actor(**actor_kwargs).to(self.device)

    def make_aen(self) -> ActionEstimator:
        extractor = SliceExtractor(self.observation_space, self.observation_layout.partner_indices)  # type: ignore[arg-type]
        kwargs = self._update_features_extractor(self.actor_kwargs, extractor)
        kwargs["action_space"] = self.partner_action_space
        if self.aen_net_arch is not None:
            kwargs["net_arch"] = list(self.aen_net_arch)
        return ActionEstimator(**kwargs).to(self.device)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> ContinuousCritic:
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        if not self.independent:
            # The critic's "action" input is the concatenation (a^i, a^o).
            own = self.action_space
            low = np.concatenate([-np.ones(own.shape), -np.ones(self.partner_action_space.shape)]).astype(np.float32)
            critic_kwargs["action_space"] = spaces.Box(low=low, high=-low, dtype=np.float32)
        return ContinuousCritic(**critic_kwargs).to(self.device)

    # -- helpers used by the algorithm ----------------------------------------------------------------
    def critic_input(self, actions: th.Tensor, partner_actions: th.Tensor | None) -> th.Tensor:
        """The action part of the critics' input: (a^i, a^o), or a^i alone for the ITD3 ablation."""
        if self.independent or partner_actions is None:
            return actions
        return th.cat([actions, partner_actions], dim=1)

    def unscale_partner_action(self, scaled: np.ndarray) -> np.ndarray:
        low, high = self.partner_action_space.low, self.partner_action_space.high
        return low + 0.5 * (scaled + 1.0) * (high - low)

    def scale_partner_action(self, action: np.ndarray) -> np.ndarray:
        low, high = self.partner_action_space.low, self.partner_action_space.high
        return 2.0 * (action - low) / (high - low) - 1.0

    def set_training_mode(self, mode: bool) -> None:
        super().set_training_mode(mode)
        if self.aen is not None:
            self.aen.set_training_mode(mode)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            observation_layout=self.observation_layout.to_dict(),
            partner_action_space=self.partner_action_space,
            independent=self.independent,
            aen_net_arch=self.aen_net_arch,
        )
        return data


MlpPolicy = AENTD3Policy
