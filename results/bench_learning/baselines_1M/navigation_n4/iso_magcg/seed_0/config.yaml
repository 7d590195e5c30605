learner: iso_magcg
learner_config:
  gain_hidden: 128
  gain_heads: 4
  gain_layers: 3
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
  - 256
  - 128
  - 64
  critic_hidden:
  - 256
  - 128
  - 64
  activation: relu
  lr_actor: 0.0003
  lr_critic: 0.001
  adam_eps: 1.0e-05
  gamma: 0.99
  gae_lambda: 0.95
  clip: 0.2
  value_clip: 0.2
  huber_delta: 10.0
  rollout_length: 256
  epochs: 5
  minibatches: 4
  entropy_coef: 0.01
  max_grad_norm: 10.0
  value_norm: true
  advantage_norm: true
  agent_id: true
  critic_obs: true
  log_std_init: 0.0
  gain_epochs: 4
  gain_batch: 256
  agea_beta: 0.2
  agea_mask_prob: 0.25
run:
  steps: 1000000
  seed: 0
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
