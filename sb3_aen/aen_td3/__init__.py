from sb3_aen.aen_td3.aen_td3 import AENTD3
from sb3_aen.aen_td3.policies import ActionEstimator, AENTD3Policy, MlpPolicy, SliceExtractor
from sb3_aen.common.buffers import AENReplayBuffer, AENReplayBufferSamples
from sb3_aen.common.layout import ObservationLayout

# the module names of sb3-aen 0.1 (sb3_aen.aen_td3.buffers, ...) that its zips pickle: importable for loading them
from sb3_aen.aen_td3 import _legacy_names  # noqa: F401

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
