# ITD3: independent TD3 ablation (AENTD3 with independent=True; sb3-aen train --algo itd3)
# rl-zoo3 format, keyed by env id. Read by sb3_aen.workflows.config.load_hyperparams; --set key=value overrides.
# noise_std is in SB3's rescaled [-1, 1] action units (0.1 = 10 % of the +-0.04 rad/s range).
sb3_aen/TwoArmLift-v0:
  # the studies' budget: every holding result on docs/RESULTS.md was measured at 50k steps
  n_timesteps: 50000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  # >= the 150k-step study budget, so nothing is forgotten; 1e6 would make each resumable checkpoint ~120 MB
  buffer_size: 200000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  noise_type: 'normal'
  noise_std: 0.1
  learning_starts: 2000
  warmup_action_std: 0.1
  # the warm-up acts the scripted lift (each arm on its own joint angles, plus N(0, 0.1) noise): 10 lifts in
  # the buffer; and a behaviour-cloning term keeps the actor near the buffer's actions (TD3+BC's regulariser,
  # weight 0.4 = TD3+BC's alpha 2.5). Found by measurement (docs/RESULTS.md, "Choosing the settings"): without
  # them one run of six lifted the pot, once, in up to 150k steps; with both, 17 of 25 seeds (AEN-TD3, TD3,
  # ITD3) lift within 10k steps.
  warmup_policy: 'scripted'
  actor_bc_weight: 0.4
  actor_init_scale: 0.01
  train_freq: 1
  gradient_steps: 1
  # each arm's actor reads its whole observation x (its own and the partner's joint angles, pot height, tilt and
  # gripper gap; never the partner's action), not only its own joints: issue 25's screen (docs/RESULTS.md,
  # session 8). 'own' is the paper's literal pi(s^i), for the reproduction (--set actor_view=own).
  actor_view: 'local'
  policy_kwargs: "dict(net_arch=[128, 128])"
  env_kwargs:
    # pot height and tilt (the paper's shared features) plus 'gap' = (d_t - d_0) / delta, the safety margin,
    # which is locally observable (forward kinematics of both arms) and lets the critic see the limit coming
    shared_features: 'height,tilt,gap'
    # the studies' env (issues 14-36): 10 ms implicitfast physics (judged on the reference physics
    # afterwards) and training episodes from the perturbed starts of the training bank. The robosuite
    # backend runs neither: --set env_kwargs.physics=reference env_kwargs.init_noise=0 there.
    physics: 'fast'
    init_noise: 1.0

# The fast cooperative bar-lift (sb3_aen.envs.cooperative), centralized view registered as a gymnasium id by
# sb3_aen.zoo (`python -m sb3_aen.zoo train --env sb3_aen/CooperativeLift-v0`) and known to sb3-aen's
# workflows as --env cooperative: seconds per thousand steps, used by the demo and the (zoo) tests.
# Small settings on purpose: 2 agents x 2-dim observations, 40-step episodes, so 64x64 nets, a 100k buffer,
# 500 warm-up steps and gamma 0.95 (a 20-step horizon) learn it within n_timesteps.
sb3_aen/CooperativeLift-v0:
  n_timesteps: 5000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  buffer_size: 100000
  batch_size: 128
  gamma: 0.95
  tau: 0.005
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  noise_type: 'normal'
  noise_std: 0.1
  learning_starts: 500
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[64, 64])"
  env_kwargs:
    shared_features: true
