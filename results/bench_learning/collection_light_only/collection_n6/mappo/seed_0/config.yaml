learner: mappo
learner_config:
  actor_hidden:
  - 64
  - 64
  critic_hidden:
  - 64
  - 64
  activation: tanh
  lr_actor: 0.0005
  lr_critic: 0.0005
  adam_eps: 1.0e-05
  gamma: 0.99
  gae_lambda: 0.95
  clip: 0.2
  value_clip: 0.2
  huber_delta: 10.0
  rollout_length: 128
  epochs: 5
  minibatches: 4
  entropy_coef: 0.01
  max_grad_norm: 10.0
  value_norm: true
  advantage_norm: true
  agent_id: true
  critic_obs: true
  log_std_init: 0.0
  recurrent: true
  rnn_hidden: 64
  chunk_length: 16
run:
  steps: 2000000
  seed: 0
  num_envs: 8
  threads: 1
  eval_every: 100000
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
meta:
  world: collection
  n_agents: 6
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
    carry_needs_hands: false
    hands_limit: true
versions:
  iso_mj: 0.1.0
  checkpoint_format: '2'
  mujoco: 4.1.0
  torch: 2.13.0+cpu
  numpy: 2.4.6
