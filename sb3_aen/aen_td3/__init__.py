from sb3_aen.aen_td3.aen_td3 import AENTD3
from sb3_aen.aen_td3.buffers import AENReplayBuffer, AENReplayBufferSamples
from sb3_aen.aen_td3.layout import ObservationLayout
from sb3_aen.aen_td3.policies import ActionEstimator, AENTD3Policy, MlpPolicy, SliceExtractor

__all__ = [
    "AENTD3",
    "AENReplayBuffer",
    "AENReplayBufferSamples",
    "AENTD3Policy",
    "ActionEstimator",
    "MlpPolicy",
    "ObservationLayout",
    "SliceExtractor",
]
