# AEN-CrossQ (decentralized team, one model per arm; sb3-aen train --algo aen_crossq; needs sb3-aen[contrib])
# rl-zoo3 format, keyed by env id. Read by sb3_aen.workflows.config.load_hyperparams; --set key=value overrides.
# sb3-contrib's CrossQ with the AEN of AEN-TD3 (sb3_aen.AENCrossQ): no target networks (so no tau), Batch Renorm in
# actor, AEN and critics, actor and AEN updated every 3rd critic step, Adam betas (0.5, 0.999), CrossQ's learning
# rate 1e-3. The settings are aen_sac.yml's where the two share a setting (buffer, batch, gamma, warm-up); the
# critics are wider than the actor, as in CrossQ (1024-unit critics, 256-unit actors), here 256 against 128 for a CPU:
# one gradient step on the lift agent's sizes, batch 256, one thread took 24 ms with 256-unit critics, 52 ms with
# 512 (AEN-SAC's: 9.5 ms; measured for issue 29). Not tuned on the lift;
# with them 2 of 3 seeds hold it at 50k (docs/RESULTS.md, issue 29; AEN-TD3: 3 of 3).
sb3_aen/TwoArmLift-v0:
  # the studies' budget: every holding result on docs/RESULTS.md was measured at 50k steps
  n_timesteps: 50000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  buffer_size: 200000
  batch_size: 256
  gamma: 0.99
  # aen_sac.yml's: alpha learned from 0.01, not SAC's 1.0 (tuned on AEN-SAC, the same entropy machinery)
  ent_coef: 'auto_0.01'
  policy_delay: 3
  learning_starts: 2000
  warmup_action_std: 0.1
  # as for AEN-TD3 and AEN-SAC: the warm-up acts the scripted lift, and a behaviour-cloning term keeps the actor
  # near the buffer's actions (on the soft value min_j Q_j - alpha log pi, see sb3_aen.AENCrossQ)
  warmup_policy: 'scripted'
  actor_bc_weight: 0.4
  actor_init_scale: 0.01
  train_freq: 1
  gradient_steps: 1
  # each arm's actor reads its whole observation x, as in aen_td3.yml (issue 25's screen, measured on AEN-TD3 and
  # ITD3; AEN-CrossQ takes the same default, used in issue 29's runs). 'own' is the paper's literal pi(s^i).
  actor_view: 'local'
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], qf=[256, 256]))"
  env_kwargs:
    shared_features: 'height,tilt,gap'
    # the studies' env (issues 14-36): 10 ms implicitfast physics (judged on the reference physics
    # afterwards) and training episodes from the perturbed starts of the training bank. The robosuite
    # backend runs neither: --set env_kwargs.physics=reference env_kwargs.init_noise=0 there.
    physics: 'fast'
    init_noise: 1.0

# The fast cooperative bar-lift (sb3_aen.envs.cooperative): aen_sac.yml's entry, CrossQ's own settings at their defaults.
sb3_aen/CooperativeLift-v0:
  n_timesteps: 5000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  buffer_size: 100000
  batch_size: 128
  gamma: 0.95
  # aen_sac.yml's: alpha learned from 0.01, not SAC's 1.0 (tuned on AEN-SAC, the same entropy machinery)
  ent_coef: 'auto_0.01'
  policy_delay: 3
  learning_starts: 500
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], qf=[256, 256]))"
  env_kwargs:
    shared_features: true
