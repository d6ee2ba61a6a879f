"""Teams of SB3 off-policy learners on one shared PettingZoo env (the decentralized setting of AEN-TD3)."""

from sb3_aen.multiagent.team_callbacks import TeamCheckpointCallback, TeamEvalCallback, TeamProgressBarCallback
from sb3_aen.multiagent.coordinator import Coordinator, TrainingInterrupted
from sb3_aen.multiagent.diagnostics import AENErrorCallback
from sb3_aen.multiagent.team_evaluation import TeamEvaluation, evaluate_team
from sb3_aen.multiagent.team import make_team, resolve_algorithm
from sb3_aen.multiagent.views import AgentView, AgentViewSpec, CentralizedEnv, make_view_specs, make_views

__all__ = [
    "AENErrorCallback",
    "AgentView",
    "AgentViewSpec",
    "CentralizedEnv",
    "Coordinator",
    "TeamCheckpointCallback",
    "TeamEvalCallback",
    "TeamEvaluation",
    "TeamProgressBarCallback",
    "TrainingInterrupted",
    "evaluate_team",
    "make_team",
    "make_view_specs",
    "make_views",
    "resolve_algorithm",
]
