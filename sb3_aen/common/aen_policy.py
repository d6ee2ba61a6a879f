"""The policy side of an AEN algorithm: the Action Estimation Network e(s^{-i}) and critics on (x, a^i, a^o).

:class:`AENPolicyMixin` goes in front of an SB3 actor-critic policy (``TD3Policy``, ``SACPolicy``, sb3-contrib's
``TQCPolicy`` and ``CrossQPolicy``) whose ``_build`` creates the actor and the critics through ``make_actor`` /
``make_critic``; it adds the AEN, its target (where the algorithm has target networks) and its optimizer, and
widens the critics' action input to (a^i, a^o).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.td3.policies import Actor

from sb3_aen.common.critic_norm import LayerNormCritic
from sb3_aen.common.fast_update import set_training_mode
from sb3_aen.common.layout import ObservationLayout

# What the actor reads. "own": s^i, the paper's literal actor pi(s^i). "local": the agent's whole observation
# x = (s^i, s^{-i} [, shared]), what the paper's text allows each arm (its partner's joint angles, the pot's
# height and tilt). Neither contains a partner's action: x never does. sb3_aen.deploy.manifest keeps its own copy
# (the controller imports nothing else of sb3_aen).
ACTOR_VIEWS = ("own", "local")


def check_actor_view(actor_view: Any, where: str = "actor_view") -> str:
    if actor_view not in ACTOR_VIEWS:
        raise ValueError(
            f"{where}: actor_view must be one of {ACTOR_VIEWS} ('own': the actor reads s^i only, the paper's "
            f"pi(s^i); 'local': the agent's whole observation x), got {actor_view!r}"
        )
    return str(actor_view)


# The keys of an actor's kwargs the AEN takes (SAC's actor has more: use_sde, log_std_init, ...).
_AEN_KWARGS = ("observation_space", "action_space", "net_arch", "activation_fn", "normalize_images")


class SliceExtractor(BaseFeaturesExtractor):
    """Features = a fixed subset of the flat observation (s^i for the actor, s^{-i} for the AEN).

    :param observation_space: the agent's whole observation space (x).
    :param indices: which entries of x to keep, in order.
    """

    _index: th.Tensor  # registered as a buffer in __init__

    def __init__(self, observation_space: spaces.Box, indices: list[int] | np.ndarray):
        indices = [int(i) for i in indices]
        super().__init__(observation_space, features_dim=len(indices))
        self.indices = indices
        # A buffer (not a parameter): moves with .to(device), saved in state_dict, never trained.
        self.register_buffer("_index", th.as_tensor(indices, dtype=th.long), persistent=False)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return observations.flatten(1).index_select(1, self._index)


class ActionEstimator(Actor):
    """The AEN: TD3's actor structure (MLP, tanh) on the partners' state, estimating their actions.

    Outputs are in [-1, 1], the partners' action space rescaled like SB3 rescales the agent's own actions;
    :meth:`AENPolicyMixin.unscale_partner_action` maps them to the partners' bounds. It is deterministic
    for every AEN algorithm (AEN-SAC's actor is stochastic, its estimate of the partners is not).
    """


# The checks of the two AEN settings, one place for the algorithms (AENMixin) and their policies (AENPolicyMixin).
def require_layout(observation_layout: Any, who: str = "An AEN policy") -> ObservationLayout:
    if observation_layout is None:
        raise ValueError(
            f"{who} needs observation_layout=ObservationLayout(own=..., partners=..., shared=...) telling which "
            "entries of the observation are the agent's own state, its partners' state and shared features "
            "(sb3_aen.multiagent builds it for you from a PettingZoo env)"
        )
    return ObservationLayout.coerce(observation_layout)


def require_partner_space(partner_action_space: Any, who: str = "An AEN policy") -> spaces.Box:
    if partner_action_space is None:
        raise ValueError(f"{who} needs partner_action_space, a gymnasium Box of the partners' joint action")
    if not isinstance(partner_action_space, spaces.Box) or len(partner_action_space.shape) != 1:
        raise ValueError(f"partner_action_space must be a 1-D gymnasium Box, got {partner_action_space}")
    if not (np.all(np.isfinite(partner_action_space.low)) and np.all(np.isfinite(partner_action_space.high))):
        raise ValueError("partner_action_space must be bounded: the AEN's tanh output is scaled to its bounds")
    return partner_action_space


class AENPolicyMixin:
    """Adds the AEN e(s^{-i}) and its target, and critics on (x, a^i, a^o), to an SB3 actor-critic policy.

    The subclass calls :meth:`_init_aen_policy` before the SB3 policy's ``__init__`` and builds its actor
    on :meth:`actor_extractor` in ``make_actor``.
    """

    observation_layout: ObservationLayout
    partner_action_space: spaces.Box
    independent: bool
    aen_net_arch: list[int] | None
    actor_view: str
    aen: ActionEstimator | None
    aen_target: ActionEstimator | None
    #: whether the algorithm keeps a target AEN e' (False for CrossQ, which has no target networks: its TD
    #: target reads the online networks, so it reads the online AEN too)
    has_aen_target: ClassVar[bool] = True

    def _init_aen_policy(
        self,
        observation_space: spaces.Space,
        observation_layout: ObservationLayout | dict[str, Any] | None,
        partner_action_space: spaces.Box | None,
        independent: bool,
        aen_net_arch: list[int] | None,
        share_features_extractor: bool,
        actor_view: str = "own",
    ) -> None:
        self.observation_layout = require_layout(observation_layout)
        self.observation_layout.validate(observation_space)
        self.partner_action_space = require_partner_space(partner_action_space)
        if share_features_extractor:
            raise ValueError(
                f"{type(self).__name__}: share_features_extractor=True is not supported "
                "(actor and critic see different inputs)"
            )
        self.independent = bool(independent)
        self.aen_net_arch = aen_net_arch
        self.actor_view = check_actor_view(actor_view, type(self).__name__)

    # -- network construction ------------------------------------------------------------------------
    @property
    def partner_action_dim(self) -> int:
        return int(self.partner_action_space.shape[0])

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)  # type: ignore[misc]  # actor, critics, targets, optimizers
        if self.independent:
            self.aen, self.aen_target = None, None
            return
        self.aen = self.make_aen()
        self.aen_target = self.make_aen() if self.has_aen_target else None
        if self.aen_target is not None:
            self.aen_target.load_state_dict(self.aen.state_dict())
        self.aen.optimizer = self.optimizer_class(  # type: ignore[attr-defined]
            self.aen.parameters(),
            lr=lr_schedule(1),  # type: ignore[call-arg]
            **self.optimizer_kwargs,  # type: ignore[attr-defined]
        )
        if self.aen_target is not None:
            self.aen_target.set_training_mode(False)

    def actor_indices(self) -> np.ndarray:
        """Which entries of x the actor reads: s^i (``actor_view="own"``) or all of x (``"local"``)."""
        if self.actor_view == "local":
            return np.arange(int(np.prod(self.observation_space.shape)))  # type: ignore[attr-defined]
        return self.observation_layout.own_indices

    def actor_extractor(self) -> SliceExtractor:
        """The actor's features: s^i, or the whole observation x (see :data:`ACTOR_VIEWS`)."""
        return SliceExtractor(self.observation_space, self.actor_indices())  # type: ignore[attr-defined]

    def aen_kwargs(self) -> dict[str, Any]:
        """The AEN's constructor arguments: the actor's structure on s^{-i}, sized to the partners' action."""
        extractor = SliceExtractor(self.observation_space, self.observation_layout.partner_indices)  # type: ignore[attr-defined]
        base = {k: v for k, v in self.actor_kwargs.items() if k in _AEN_KWARGS}  # type: ignore[attr-defined]
        kwargs = self._update_features_extractor(base, extractor)  # type: ignore[attr-defined]
        kwargs["action_space"] = self.partner_action_space
        if self.aen_net_arch is not None:
            kwargs["net_arch"] = list(self.aen_net_arch)
        return kwargs

    def make_aen(self) -> ActionEstimator:
        return ActionEstimator(**self.aen_kwargs()).to(self.device)  # type: ignore[attr-defined]

    def aen_critic_kwargs(self, features_extractor: BaseFeaturesExtractor | None = None) -> dict[str, Any]:
        """The SB3 policy's critic arguments with the critics' "action" input widened to (a^i, a^o)."""
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)  # type: ignore[attr-defined]
        if not self.independent:
            own = self.action_space  # type: ignore[attr-defined]
            low = np.concatenate([-np.ones(own.shape), -np.ones(self.partner_action_space.shape)]).astype(np.float32)
            critic_kwargs["action_space"] = spaces.Box(low=low, high=-low, dtype=np.float32)
        return critic_kwargs

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> ContinuousCritic:
        # critic_layer_norm: a policy keyword of the policies that offer it (AEN-TD3's); the others have plain MLPs
        critic_class = LayerNormCritic if getattr(self, "critic_layer_norm", False) else ContinuousCritic
        return critic_class(**self.aen_critic_kwargs(features_extractor)).to(self.device)  # type: ignore[attr-defined]

    # -- helpers used by the algorithm ----------------------------------------------------------------
    def critic_input(self, actions: th.Tensor, partner_actions: th.Tensor | None) -> th.Tensor:
        """The action part of the critics' input: (a^i, a^o), or a^i alone for the independent ablation."""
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
        """SB3's (actor and critics) plus the AEN, as one flat switch (``sb3_aen.common.fast_update``)."""
        roots = [self.actor, self.critic] if self.aen is None else [self.actor, self.critic, self.aen]  # type: ignore[attr-defined]
        set_training_mode(self, roots, mode)  # type: ignore[arg-type]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()  # type: ignore[misc]
        data.update(
            observation_layout=self.observation_layout.to_dict(),
            partner_action_space=self.partner_action_space,
            independent=self.independent,
            aen_net_arch=self.aen_net_arch,
            actor_view=self.actor_view,
        )
        return data
