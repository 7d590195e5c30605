# collection_v1 defaults (paper Table 4: 15 x 15 m, depot, 10 resources, n in {6, 8, 10, 12}).
# Every key is a field of iso_mj.config.CollectionConfig; make_env overrides win.
# Presets (collection-easy.yaml, collection-hard.yaml) list only what they change from this file.
n_agents: 6
seed: 0
max_steps: 600
timestep: 0.01
frame_skip: 10
arena_size: 15.0
n_resources: 10
n_heavy: 3
light_radius: 0.2
light_mass: 1.0
heavy_radius: 0.5
heavy_mass: 8.5
resource_friction: 0.5
depot_position: [0.0, 0.0]
depot_radius: 2.0
drive_torque: 1.2
turn_torque: 0.8
d_coop: 3.0
n_resources_observed: 4
n_neighbours: 3
reward_delivery: 5.0
reward_coop: 1.0
reward_step: -0.01
reward_approach: 0.0
reward_carry: 0.0
intent_labels: true
