"""Critics with layer normalisation after every hidden layer (issue 36 item 2, issue 37 item 3).

Layer-normalised critics keep the Q-network's hidden activations at a fixed scale while its targets move, which
recent off-policy work (e.g. Ball et al. 2023, "Efficient Online RL with Offline Data"; Nauman et al. 2024,
"BRO") finds steadies Q-learning and lets more gradient steps per env step help. Each hidden layer becomes
Linear -> LayerNorm -> activation (SB3's ``create_mlp`` with ``post_linear_modules=[nn.LayerNorm]``); the output
layer stays a plain Linear. Opt in with ``policy_kwargs=dict(critic_layer_norm=True)``.
"""

from __future__ import annotations

from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from torch import nn


class LayerNormCritic(ContinuousCritic):
    """SB3's :class:`ContinuousCritic` (twin Q-networks on (features, action)) with layer-normalised hidden layers."""

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        n_critics: int = 2,
        share_features_extractor: bool = True,
    ):
        # n_critics=0: SB3's constructor sets everything up but builds no Q-network (so none is built and dropped,
        # and the random initialisation draws only the networks kept)
        super().__init__(observation_space, action_space, net_arch, features_extractor, features_dim, activation_fn,
                         normalize_images, n_critics=0, share_features_extractor=share_features_extractor)
        self.n_critics = n_critics
        action_dim = get_action_dim(self.action_space)
        for idx in range(n_critics):
            layers = create_mlp(features_dim + action_dim, 1, net_arch, activation_fn, post_linear_modules=[nn.LayerNorm])
            q_net = nn.Sequential(*layers)
            self.add_module(f"qf{idx}", q_net)
            self.q_networks.append(q_net)
