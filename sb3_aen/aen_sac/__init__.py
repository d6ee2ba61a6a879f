from sb3_aen.aen_sac.aen_sac import AENSAC
from sb3_aen.aen_sac.policies import AENSACPolicy, MlpPolicy

__all__ = ["AENSAC", "AENSACPolicy", "MlpPolicy"]
