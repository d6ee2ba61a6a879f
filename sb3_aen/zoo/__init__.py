"""rl-baselines3-zoo plugin: train, tune and evaluate AEN-TD3 teams and the TD3 baseline with rl-zoo3.

``python -m sb3_aen.zoo train --algo aen_td3 --env sb3_aen/TwoArmLift-v0`` is rl-zoo3's own ``train`` after
:func:`register` added ``aen_td3``, ``itd3``, ``aen_sac``, ``aen_tqc``, ``aen_crossq`` and ``centralized_td3`` (our TD3
baseline) to its algorithm, sampler and converter tables (adding only: rl-zoo3's own ``td3`` stays SB3's). A script can do the
same::

    import sb3_aen.zoo
    sb3_aen.zoo.register()
    from rl_zoo3.train import train
    train()

See ``docs/zoo.md``. Importing this package needs the ``zoo`` extra only for :func:`register` and the CLI;
:class:`AENTeam` works with SB3 alone.
"""

from sb3_aen.zoo.envs import COOPERATIVE_LIFT_ID, CentralizedCooperativeLift
from sb3_aen.zoo.hyperparams_opt import convert_aen_td3_params, sample_aen_td3_params
from sb3_aen.zoo.registration import ZOO_ALGOS, ZOO_NAMES, register
from sb3_aen.zoo.structure import TeamStructure
from sb3_aen.zoo.team_facade import AENTeam, ITD3Team, team_folder_of

__all__ = [
    "COOPERATIVE_LIFT_ID",
    "ZOO_ALGOS",
    "ZOO_NAMES",
    "AENTeam",
    "CentralizedCooperativeLift",
    "ITD3Team",
    "TeamStructure",
    "convert_aen_td3_params",
    "register",
    "sample_aen_td3_params",
    "team_folder_of",
]
