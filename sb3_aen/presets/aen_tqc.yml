# AEN-TQC (decentralized team, one model per arm; sb3-aen train --algo aen_tqc; needs sb3-aen[contrib])
# rl-zoo3 format, keyed by env id. Read by sb3_aen.workflows.config.load_hyperparams; --set key=value overrides.
# sb3-contrib's TQC with the AEN of AEN-TD3 (sb3_aen.AENTQC). The settings are aen_sac.yml's where the two share a
# setting (buffer, batch, gamma, tau, warm-up, networks, entropy coefficient); TQC's own ones are sb3-contrib's
# defaults: 2 critics of 25 quantiles, the 2 largest per critic dropped from the target.
# Not tuned on the lift; with them 2 of 3 seeds hold it at 50k (docs/RESULTS.md, issue 29; AEN-TD3: 3 of 3).
sb3_aen/TwoArmLift-v0:
  # the studies' budget: every holding result on docs/RESULTS.md was measured at 50k steps
  n_timesteps: 50000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  buffer_size: 200000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  # aen_sac.yml's: alpha learned from 0.01, not SAC's 1.0 (tuned on AEN-SAC, the same entropy machinery)
  ent_coef: 'auto_0.01'
  target_update_interval: 1
  top_quantiles_to_drop_per_net: 2
  learning_starts: 2000
  warmup_action_std: 0.1
  # as for AEN-TD3 and AEN-SAC: the warm-up acts the scripted lift, and a behaviour-cloning term keeps the actor
  # near the buffer's actions (on TQC's soft value mean Z - alpha log pi, see sb3_aen.AENTQC)
  warmup_policy: 'scripted'
  actor_bc_weight: 0.4
  actor_init_scale: 0.01
  train_freq: 1
  gradient_steps: 1
  # each arm's actor reads its whole observation x, as in aen_td3.yml (issue 25's screen, measured on AEN-TD3 and
  # ITD3; AEN-TQC takes the same default, used in issue 29's runs). 'own' is the paper's literal pi(s^i).
  actor_view: 'local'
  policy_kwargs: "dict(net_arch=[128, 128], n_quantiles=25, n_critics=2)"
  env_kwargs:
    shared_features: 'height,tilt,gap'
    # the studies' env (issues 14-36): 10 ms implicitfast physics (judged on the reference physics
    # afterwards) and training episodes from the perturbed starts of the training bank. The robosuite
    # backend runs neither: --set env_kwargs.physics=reference env_kwargs.init_noise=0 there.
    physics: 'fast'
    init_noise: 1.0

# The fast cooperative bar-lift (sb3_aen.envs.cooperative): aen_sac.yml's entry, TQC's own settings at their defaults.
sb3_aen/CooperativeLift-v0:
  n_timesteps: 5000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  buffer_size: 100000
  batch_size: 128
  gamma: 0.95
  tau: 0.005
  # aen_sac.yml's: alpha learned from 0.01, not SAC's 1.0 (tuned on AEN-SAC, the same entropy machinery)
  ent_coef: 'auto_0.01'
  top_quantiles_to_drop_per_net: 2
  learning_starts: 500
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[64, 64])"
  env_kwargs:
    shared_features: true
