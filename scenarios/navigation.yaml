# navigation_v0 defaults (paper Table 4: 20 x 20 m, n in {4, 6, 8, 10}).
# Every key is a field of iso_mj.config.NavigationConfig; make_env overrides win.
n_agents: 4
seed: 0
max_steps: 200
timestep: 0.01
frame_skip: 10
arena_size: 20.0
n_obstacles: 6
obstacle_radius: [0.4, 0.9]
target_radius: 0.5
max_speed: 2.0
min_start_goal_distance: 4.0
n_neighbours: 3
n_obstacles_observed: 3
reward_target: 10.0
reward_collision: -5.0
reward_step: -0.1
intent_labels: true
