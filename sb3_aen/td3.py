"""SB3's TD3 with the exploration options AEN-TD3 has (for the paper's centralized baseline).

With ``warmup_action_std=None`` and ``actor_init_scale=None`` (the defaults) it is exactly
:class:`stable_baselines3.TD3`; zips it writes load with either class.
"""

from __future__ import annotations

from typing import Any

from stable_baselines3 import TD3 as SB3TD3

from sb3_aen.aen_td3.exploration import ExplorationOptionsMixin


class TD3(ExplorationOptionsMixin, SB3TD3):
    """:class:`stable_baselines3.TD3` plus ``warmup_action_std`` and ``actor_init_scale``.

    :param warmup_action_std: warm-up actions from N(0, std) in the rescaled [-1, 1] action space (None: uniform).
    :param actor_init_scale: scale of the actor's last layer at construction (None: PyTorch's default).
    Every other parameter as in :class:`stable_baselines3.TD3`, except that ``policy_kwargs["net_arch"]``
    defaults to the paper's centralized baseline, [256, 256] (SB3's default is [400, 300]).
    """

    def __init__(
        self,
        *args: Any,
        warmup_action_std: float | None = None,
        actor_init_scale: float | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        policy_kwargs = dict(kwargs.pop("policy_kwargs", None) or {})
        policy_kwargs.setdefault("net_arch", [256, 256])
        super().__init__(*args, policy_kwargs=policy_kwargs, _init_setup_model=False, **kwargs)
        self._set_exploration_options(warmup_action_std, actor_init_scale)
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        self._apply_actor_init_scale()
