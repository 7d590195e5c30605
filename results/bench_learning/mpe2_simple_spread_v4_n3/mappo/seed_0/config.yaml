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
run:
  steps: 300000
  seed: 0
  num_envs: 8
  threads: 1
  eval_every: 50000
  eval_episodes: 20
  torch_threads: 1
  max_episode_steps: null
spec:
  n_agents: 3
  obs_dim: 18
  state_dim: 54
  action_space:
    type: Discrete
    n: 5
    start: 0
  n_intents: 0
  intents: []
meta:
  world: mpe2:simple_spread_v4
  n_agents: 3
env:
  name: aec_to_parallel_wrapper
  config: null
versions:
  iso_mj: 0.1.0
  checkpoint_format: '2'
  mujoco: 4.1.0
  torch: 2.13.0+cpu
  numpy: 2.4.6
