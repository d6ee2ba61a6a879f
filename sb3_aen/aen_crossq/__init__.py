from sb3_aen.aen_crossq.aen_crossq import AENCrossQ
from sb3_aen.aen_crossq.policies import AENCrossQPolicy, BatchRenormActionEstimator, MlpPolicy

__all__ = ["AENCrossQ", "AENCrossQPolicy", "BatchRenormActionEstimator", "MlpPolicy"]
