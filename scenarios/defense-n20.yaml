# defense_v0 preset "defense-n20": 20 defenders, past the paper's largest team (15).
# The arena is scaled as in the paper's Table 11 (side = 2.5 n m); the spawn disc and the
# area-control ring grow with it (0.16 and 0.2 of the side; the defaults' are 0.2 and 0.24 of
# 25 m, and the config caps ring_radius at 100 m); the base stays 1.5 m. About 5 intruders per
# 8 defenders (the config's cap is 64), and a step budget of twice an intruder's trip from
# the edge to the base (side / 2 at 1.5 m/s, 0.1 s a step).
# Layered on defense.yaml and the config defaults; make_env("defense-n20"), --scenario.
n_agents: 20
arena_size: 50.0
spawn_radius: 8.0
ring_radius: 10.0
n_intruders: 12
max_steps: 340
