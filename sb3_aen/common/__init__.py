"""Pieces shared by the AEN algorithms and the multi-agent layer: the observation layout, the replay buffer
that stores a^o, the exploration options, the AEN mixins (:mod:`sb3_aen.common.aen_mixin` for the
algorithm, :mod:`sb3_aen.common.aen_policy` for its policy), and the joint view of a multi-agent task
(:mod:`sb3_aen.common.joint_view`)."""
