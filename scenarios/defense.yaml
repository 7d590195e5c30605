# defense_v0 defaults (paper Table 4: 25 x 25 m continuous, n in {8, 10, 12, 15}, 5 intruders).
# Every key is a field of iso_mj.config.DefenseConfig; make_env overrides win.
n_agents: 8
seed: 0
max_steps: 300
timestep: 0.01
frame_skip: 10
arena_size: 25.0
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
intent_labels: true
