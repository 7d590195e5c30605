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
run:
  steps: 1000000
  seed: 2
  num_envs: 8
  threads: 1
  eval_every: 40000
  eval_episodes: 20
  torch_threads: 1
  max_episode_steps: null
spec:
  n_agents: 8
  obs_dim: 38
  state_dim: 84
  action_space:
    type: Discrete
    n: 9
    start: 0
  n_intents: 5
  intents:
  - Intercept
  - Patrol
  - Support
  - Retreat
  - Hold
meta:
  world: defense
  n_agents: 8
env:
  name: defense_v0
  config:
    n_agents: 8
    seed: 0
    max_steps: 300
    timestep: 0.01
    frame_skip: 10
    arena_size: 25.0
    intent_labels: true
    n_intruders: 5
    base_radius: 1.5
    ring_radius: 6.0
    spawn_radius: 5.0
    max_force: 10.0
    max_speed: 2.5
    intruder_force: 6.0
    intruder_speed: 1.5
    dodge_radius: 3.0
    dodge_gain: 1.5
    capture_margin: 0.05
    support_radius: 3.0
    n_intruders_observed: 3
    n_neighbours: 3
    reward_interception: 8.0
    reward_support: 3.0
    reward_area: 0.01
    reward_ring: -0.05
    reward_breach: -10.0
versions:
  iso_mj: 0.1.0
  checkpoint_format: '2'
  mujoco: 4.1.0
  torch: 2.13.0+cpu
  numpy: 2.4.6
