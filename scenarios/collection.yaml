# collection_v1 scenario (paper Table 4: 15 x 15 m, depot, 10 resources, n in {6, 8, 10, 12}).
# The defaults live once, in the world's pydantic config (iso_mj.config.CollectionConfig).
# This file holds only what the shipped scenario changes from them, and today it changes
# nothing. Presets (collection-easy.yaml, collection-hard.yaml) list only what they change.
# Every key must be a field of that config and differ from its default
# (tests/test_scenarios.py); make_env keywords and `--set key=value` override it.
