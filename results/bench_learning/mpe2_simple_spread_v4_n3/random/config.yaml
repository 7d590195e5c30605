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
  n_agents: 3
  obs_dim: 18
  state_dim: 54
  action_space:
    type: Discrete
    n: 5
    start: 0
  n_intents: 0
  intents: []
meta: {}
env:
  name: aec_to_parallel_wrapper
  config: null
versions:
  iso_mj: 0.1.0
  checkpoint_format: '2'
  mujoco: 4.1.0
  torch: 2.13.0+cpu
  numpy: 2.4.6
