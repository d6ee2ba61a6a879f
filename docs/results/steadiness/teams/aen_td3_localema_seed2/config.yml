sb3_aen/TwoArmLift-v0:
  n_timesteps: 150000
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 200000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  noise_type: normal
  noise_std: 0.1
  learning_starts: 2000
  warmup_action_std: 0.1
  warmup_policy: scripted
  actor_bc_weight: 0.4
  actor_init_scale: 0.01
  train_freq: 1
  gradient_steps: 1
  actor_view: local
  policy_kwargs: dict(net_arch=[128, 128])
  env_kwargs:
    shared_features: height,tilt,gap
    physics: fast
    init_noise: 1.0
  actor_average_rate: 0.0005
