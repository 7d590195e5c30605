learner: roma
learner_config:
  rnn_hidden: 64
  lr: 0.0005
  optimizer: rmsprop
  gamma: 0.99
  batch_size: 32
  seq_len: 64
  buffer_size: 50000
  learning_starts: 2000
  update_every: 64.0
  target_update_every: 200
  tau: 0.0
  epsilon_start: 1.0
  epsilon_finish: 0.05
  epsilon_anneal_steps: 50000
  double_q: true
  grad_clip: 10.0
  hypernet_hidden: 64
  mixing_embed: 32
  n_roles: 4
  role_dim: 64
  role_hidden: 64
  lambda_h: 0.0001
  lambda_kl: 0.0001
  lambda_d: 0.001
  soft_constraint: 1.0
run:
  steps: 1000000
  seed: 2
  num_envs: 8
  threads: 1
  eval_every: 100000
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
