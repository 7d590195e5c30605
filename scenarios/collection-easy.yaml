# collection_v1 preset "collection-easy": the bottom of the difficulty ladder.
# Layered on collection.yaml and the config defaults (only these keys change); make_env overrides win.
# make_env("collection-easy"), `iso-mj env collection-easy`, `--scenario collection-easy`.
n_resources: 4
n_heavy: 0
arena_size: 10.0
max_steps: 400
