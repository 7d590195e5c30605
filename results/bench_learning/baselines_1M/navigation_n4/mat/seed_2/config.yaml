learner: mat
learner_config:
  lr_actor: 0.0005
  lr_critic: 0.0005
  adam_eps: 1.0e-05
  gamma: 0.99
  gae_lambda: 0.95
  clip: 0.2
  value_clip: 0.2
  huber_delta: 10.0
  rollout_length: 128
  epochs: 10
  minibatches: 1
  entropy_coef: 0.01
  max_grad_norm: 10.0
  value_norm: true
  advantage_norm: true
  critic_obs: true
  log_std_init: -1.0064088680781682
  d_model: 128
  heads: 4
  layers: 2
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
