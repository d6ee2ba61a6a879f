# AEN-SAC (decentralized team, one model per arm; sb3-aen train --algo aen_sac)
# rl-zoo3 format, keyed by env id. Read by sb3_aen.workflows.config.load_hyperparams; --set key=value overrides.
# SAC with the AEN of AEN-TD3 (sb3_aen.AENSAC). The settings follow aen_td3.yml where the two algorithms share
# a setting (buffer, batch, gamma, tau, warm-up, networks); SAC's own ones are SB3's defaults: the entropy
# coefficient is learned ('auto', target entropy -dim(a^i)) and there is no action noise (SAC explores
# through its Gaussian). One setting tuned (session 13, issue 29): the entropy coefficient starts at 0.01
# ('auto_0.01'), not SAC's 1.0, measured on the cooperative env below (docs/RESULTS.md, "AEN-SAC's entropy
# coefficient"); the lift takes the same start, untuned beyond it.
sb3_aen/TwoArmLift-v0:
  # the studies' budget: every holding result on docs/RESULTS.md was measured at 50k steps
  n_timesteps: 50000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  buffer_size: 200000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  # learned, from 0.01: SAC's default start of 1.0 keeps the policy wide for much of a short run (cooperative env,
  # 3 seeds x 3000 steps: final return 9.5 with 'auto', 16.3 with 'auto_0.01', 18.1 fixed at 0.01; AEN-TD3 22.8)
  ent_coef: 'auto_0.01'
  target_update_interval: 1
  learning_starts: 2000
  warmup_action_std: 0.1
  # as for AEN-TD3: the warm-up acts the scripted lift, and a behaviour-cloning term keeps the actor near the
  # buffer's actions (on SAC's soft value min_j Q_j - alpha log pi, see sb3_aen.AENSAC)
  warmup_policy: 'scripted'
  actor_bc_weight: 0.4
  actor_init_scale: 0.01
  train_freq: 1
  gradient_steps: 1
  # each arm's actor reads its whole observation x (its own and the partner's joint angles, pot height, tilt and
  # gripper gap; never the partner's action), not only its own joints: issue 25's screen (docs/RESULTS.md,
  # session 8). 'own' is the paper's literal pi(s^i), for the reproduction (--set actor_view=own).
  # (measured on AEN-TD3 and ITD3; AEN-SAC takes the same default; issue 29 trained AEN-SAC on the lift with it)
  actor_view: 'local'
  policy_kwargs: "dict(net_arch=[128, 128])"
  env_kwargs:
    shared_features: 'height,tilt,gap'
    # the studies' env (issues 14-36): 10 ms implicitfast physics (judged on the reference physics
    # afterwards) and training episodes from the perturbed starts of the training bank. The robosuite
    # backend runs neither: --set env_kwargs.physics=reference env_kwargs.init_noise=0 there.
    physics: 'fast'
    init_noise: 1.0

# The fast cooperative bar-lift (sb3_aen.envs.cooperative): the settings of aen_td3.yml's entry, SAC's own
# ones at SB3's defaults.
sb3_aen/CooperativeLift-v0:
  n_timesteps: 5000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  buffer_size: 100000
  batch_size: 128
  gamma: 0.95
  tau: 0.005
  # learned, from 0.01: SAC's default start of 1.0 keeps the policy wide for much of a short run (cooperative env,
  # 3 seeds x 3000 steps: final return 9.5 with 'auto', 16.3 with 'auto_0.01', 18.1 fixed at 0.01; AEN-TD3 22.8)
  ent_coef: 'auto_0.01'
  learning_starts: 500
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[64, 64])"
  env_kwargs:
    shared_features: true
