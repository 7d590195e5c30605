# navigation_v0 scenario (paper Table 4: 20 x 20 m, n in {4, 6, 8, 10}).
# The defaults live once, in the world's pydantic config (iso_mj.config.NavigationConfig,
# one description per field). This file holds only what the shipped scenario changes from
# them, and today it changes nothing.
# Every key must be a field of that config and differ from its default
# (tests/test_scenarios.py); make_env keywords and `--set key=value` override it.
