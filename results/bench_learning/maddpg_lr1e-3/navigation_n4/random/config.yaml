learner: random
learner_config: {}
run:
  steps: 1
  seed: 0
  num_envs: 8
  threads: 1
  eval_every: 1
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
meta: {}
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
