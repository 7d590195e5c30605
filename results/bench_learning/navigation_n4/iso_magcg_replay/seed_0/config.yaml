learner: iso_magcg_replay
learner_config:
  gain_hidden: 64
  gain_heads: 4
  gain_layers: 1
  gain_attention: dense
  lambda_kl: 0.1
  lr_intent: 0.0005
  alpha1: 1.0
  alpha2: 1.0
  gain: true
  iso: true
  agea: true
  fallback_intents: 4
  agea_tau: 1.0
  agea_mu: 0.1
  agea_eps: 0.01
  actor_hidden:
  - 128
  - 64
  critic_hidden:
  - 128
  - 64
  lr_actor: 0.0003
  lr_critic: 0.001
  gamma: 0.99
  tau: 0.05
  target_update_every: 0
  twin_pessimism: 0.25
  batch_size: 128
  buffer_size: 100000
  learning_starts: 2000
  update_every: 4.0
  agea_beta: 0.01
  critic_mask_prob: 0.25
  entropy_coef: 0.05
  explore_noise: 0.1
  target_noise: 0.2
  target_noise_clip: 0.5
  grad_clip: 10.0
  agent_id: true
run:
  steps: 60000
  seed: 0
  num_envs: 8
  threads: 1
  eval_every: 20000
  eval_episodes: 20
  torch_threads: 1
  max_episode_steps: null
spec:
  n_agents: 4
  obs_dim: 31
  state_dim: 46
  action_space:
    type: Discrete
    n: 5
    start: 0
  n_intents: 4
  intents:
  - Navigate
  - Avoid
  - Wait
  - Replan
meta:
  world: navigation
  n_agents: 4
env:
  name: navigation_v0
  config:
    n_agents: 4
    seed: 0
    max_steps: 200
    timestep: 0.01
    frame_skip: 10
    arena_size: 20.0
    intent_labels: true
    n_obstacles: 6
    obstacle_radius:
    - 0.4
    - 0.9
    target_radius: 0.5
    max_speed: 2.0
    min_start_goal_distance: 4.0
    n_neighbours: 3
    n_obstacles_observed: 3
    reward_target: 10.0
    reward_collision: -5.0
    reward_step: -0.1
    reward_progress: 2.0
versions:
  iso_mj: 0.1.0
  checkpoint_format: '2'
  mujoco: 4.1.0
  torch: 2.13.0+cpu
  numpy: 2.4.6
