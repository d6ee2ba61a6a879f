"""Networks of AEN-CrossQ: actor pi(.|s^i), AEN e(s^{-i}) and critics Q_j(x, a^i, a^o), with batch renormalisation.

CrossQ (sb3-contrib) has no target networks: batch renormalisation in its actor and critics stands in for them.
Its AEN is therefore built like its actor (Batch Renorm before every linear layer, when ``batch_norm=True``) and
has no target copy: the TD target reads the online AEN, as it reads the online actor and critics.
"""

from __future__ import annotations

from functools import partial
from typing import Any, ClassVar

import torch as th
from gymnasium import spaces
from sb3_contrib.common.torch_layers import BatchRenorm1d
from sb3_contrib.crossq.policies import Actor, CrossQCritic, CrossQPolicy
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor, create_mlp
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from sb3_aen.common.aen_policy import ActionEstimator, AENPolicyMixin
from sb3_aen.common.layout import ObservationLayout

__all__ = ["AENCrossQPolicy", "BatchRenormActionEstimator", "MlpPolicy"]

# CrossQ's actor arguments that the AEN takes too
_BATCH_NORM_KWARGS = ("batch_norm", "batch_norm_momentum", "batch_norm_eps", "renorm_warmup_steps")


class BatchRenormActionEstimator(ActionEstimator):
    """The AEN of CrossQ: the deterministic tanh MLP of :class:`ActionEstimator` with CrossQ's actor's Batch Renorm.

    :param observation_space: the agent's observation space (x; the features extractor picks s^{-i}).
    :param action_space: the partners' action space.
    :param net_arch: hidden layers.
    :param features_extractor: the extractor of s^{-i}.
    :param features_dim: size of s^{-i}.
    :param activation_fn: activation function.
    :param normalize_images: as in SB3 (unused for flat observations).
    :param batch_norm: Batch Renorm before every linear layer (CrossQ's default); False: a plain MLP.
    :param batch_norm_momentum: rate of the running statistics.
    :param batch_norm_eps: added to the variance.
    :param renorm_warmup_steps: training forwards that use the batch statistics before the running ones take over.
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: nn.Module,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        batch_norm: bool = True,
        batch_norm_momentum: float = 0.01,
        batch_norm_eps: float = 0.001,
        renorm_warmup_steps: int = 100_000,
    ):
        super().__init__(
            observation_space, action_space, net_arch, features_extractor, features_dim, activation_fn,  # type: ignore[arg-type]
            normalize_images,
        )
        self.batch_norm_params = {
            "batch_norm": batch_norm,
            "batch_norm_momentum": batch_norm_momentum,
            "batch_norm_eps": batch_norm_eps,
            "renorm_warmup_steps": renorm_warmup_steps,
        }
        if batch_norm:
            renorm = partial(BatchRenorm1d, momentum=batch_norm_momentum, eps=batch_norm_eps, warmup_steps=renorm_warmup_steps)
            layers = create_mlp(
                features_dim, get_action_dim(action_space), net_arch, activation_fn, squash_output=True,
                pre_linear_modules=[renorm],  # type: ignore[list-item]
            )
            self.mu = nn.Sequential(*layers)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(self.batch_norm_params)
        return data

    def set_bn_training_mode(self, mode: bool) -> None:
        """Train mode (batch statistics, running statistics updated) or eval mode for the Batch Renorm layers only."""
        for module in self.modules():
            if isinstance(module, BatchRenorm1d):
                module.train(mode)


class AENCrossQPolicy(AENPolicyMixin, CrossQPolicy):
    """CrossQ's policy with the actor restricted to s^i, an AEN on s^{-i} and critics on (x, a^i, a^o); no targets.

    :param observation_space: the agent's observation space x = (s^i, s^{-i} [, shared]).
    :param action_space: the agent's own action space (a^i).
    :param lr_schedule: learning rate schedule.
    :param observation_layout: :class:`ObservationLayout` (or its dict form) splitting x.
    :param partner_action_space: Box of the partners' actions a^{-i} (concatenated in partner order).
    :param independent: ablation: no AEN, critics on (x, a^i) only (independent CrossQ).
    :param net_arch: hidden layers; a list for all networks or ``dict(pi=..., qf=...)`` (default
        ``dict(pi=[128, 128], qf=[256, 256])``: AEN-TD3's actor and critics twice as wide, as CrossQ's are, at a
        quarter of CrossQ's 256 / 1024 for CPU training).
    :param aen_net_arch: hidden layers of the AEN; defaults to the actor's.
    :param batch_norm: Batch Renorm in actor, AEN and critics (CrossQ's default).
    :param batch_norm_momentum: rate of the running statistics.
    :param batch_norm_eps: added to the variance.
    :param renorm_warmup_steps: training forwards that use the batch statistics before the running ones take over.
    :param actor_view: what the actor reads: ``"own"`` (s^i, the paper's pi(s^i)) or ``"local"`` (all of x).
    Other parameters as in :class:`sb3_contrib.crossq.policies.CrossQPolicy` (Adam's betas default to (0.5, 0.999),
    CrossQ's, for the AEN too).
    """

    has_aen_target: ClassVar[bool] = False
    aen: BatchRenormActionEstimator | None  # type: ignore[assignment]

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
        batch_norm: bool = True,
        batch_norm_momentum: float = 0.01,
        batch_norm_eps: float = 0.001,
        renorm_warmup_steps: int = 100_000,
        use_sde: bool = False,
        log_std_init: float = -3,
        use_expln: bool = False,
        clip_mean: float = 2.0,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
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
            net_arch={"pi": [128, 128], "qf": [256, 256]} if net_arch is None else net_arch,
            activation_fn=activation_fn,
            batch_norm=batch_norm,
            batch_norm_momentum=batch_norm_momentum,
            batch_norm_eps=batch_norm_eps,
            renorm_warmup_steps=renorm_warmup_steps,
            use_sde=use_sde,
            log_std_init=log_std_init,
            use_expln=use_expln,
            clip_mean=clip_mean,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            n_critics=n_critics,
            share_features_extractor=False,
        )

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> Actor:
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, self.actor_extractor())
        return Actor(**actor_kwargs).to(self.device)

    def make_aen(self) -> BatchRenormActionEstimator:
        batch_norm: dict[str, Any] = {k: v for k, v in self.actor_kwargs.items() if k in _BATCH_NORM_KWARGS}
        return BatchRenormActionEstimator(**self.aen_kwargs(), **batch_norm).to(self.device)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> CrossQCritic:  # type: ignore[override]
        return CrossQCritic(**self.aen_critic_kwargs(features_extractor)).to(self.device)


MlpPolicy = AENCrossQPolicy
