# defense_v0 scenario (paper Table 4: 25 x 25 m continuous, n in {8, 10, 12, 15}, 5 intruders).
# The defaults live once, in the world's pydantic config (iso_mj.config.DefenseConfig). This
# file holds only what the shipped scenario changes from them, and today it changes nothing.
# Every key must be a field of that config and differ from its default
# (tests/test_scenarios.py); make_env keywords and `--set key=value` override it.
