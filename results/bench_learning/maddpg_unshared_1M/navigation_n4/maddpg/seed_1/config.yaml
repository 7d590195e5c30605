learner: maddpg
learner_config:
  actor_hidden:
  - 400
  - 300
  critic_hidden:
  - 400
  - 300
  lr_actor: 0.01
  lr_critic: 0.01
  gamma: 0.95
  tau: 0.01
  batch_size: 1024
  buffer_size: 100000
  learning_starts: 10000
  update_every: 100.0
  grad_clip: 0.5
  gumbel_tau: 1.0
  logit_reg: 0.001
  explore_noise: 0.1
run:
  steps: 1000000
  seed: 1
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
