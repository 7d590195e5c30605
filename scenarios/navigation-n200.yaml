# navigation_v0 preset "navigation-n200": 200 robots, past the paper's largest team (20).
# The arena is scaled as in the paper's Table 11 (side = 2.5 n m); one obstacle per robot keeps
# the world as cluttered per robot as the default's 6 obstacles for 4-10 robots, and the step
# budget is 8 steps per metre of side (a robot crosses the diagonal, 1.41 side, at 0.2 m a step).
# Layered on navigation.yaml and the config defaults; make_env("navigation-n200"), --scenario.
n_agents: 200
arena_size: 500.0
n_obstacles: 200
max_steps: 4000
