learner: random
learner_config: {}
run:
  steps: 1
  seed: 0
  num_envs: 8
  threads: 1
  eval_every: 1
  eval_episodes: 10
  torch_threads: 1
  max_episode_steps: null
spec:
  n_agents: 6
  obs_dim: 50
  state_dim: 94
  action_space:
    type: Discrete
    n: 7
    start: 0
  n_intents: 4
  intents:
  - Collect
  - Transport
  - Cooperate
  - Explore
meta: {}
env:
  name: collection_v1
  config:
    n_agents: 6
    seed: 0
    max_steps: 600
    timestep: 0.01
    frame_skip: 10
    arena_size: 15.0
    intent_labels: false
    n_resources: 10
    n_heavy: 0
    light_radius: 0.2
    light_mass: 1.0
    heavy_radius: 0.5
    heavy_mass: 8.5
    resource_friction: 0.5
    depot_position:
    - 0.0
    - 0.0
    depot_radius: 2.0
    drive_torque: 1.2
    turn_torque: 0.8
    d_coop: 3.0
    n_resources_observed: 4
    n_neighbours: 3
    reward_delivery: 5.0
    reward_coop: 1.0
    reward_step: -0.01
    reward_contact: 0.0
    reward_approach: 0.5
    reward_carry: 0.5
    shaping_discount: 1.0
    split_among_holders: true
    observe_motion: true
    hands_limit: true
versions:
  iso_mj: 0.1.0
  checkpoint_format: '2'
  mujoco: 4.1.0
  torch: 2.13.0+cpu
  numpy: 2.4.6
