from sb3_aen.aen_tqc.aen_tqc import AENTQC
from sb3_aen.aen_tqc.policies import AENTQCPolicy, MlpPolicy

__all__ = ["AENTQC", "AENTQCPolicy", "MlpPolicy"]
