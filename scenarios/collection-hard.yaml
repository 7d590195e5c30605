# collection_v1 preset "collection-hard": the top of the difficulty ladder.
# Layered on collection.yaml and the config defaults (only these keys change); make_env overrides win.
# make_env("collection-hard"), `iso-mj env collection-hard`, `--scenario collection-hard`.
n_resources: 12
n_heavy: 5
arena_size: 18.0
max_steps: 800
