"""The paper's Table 7 as data: complete, named after our learners and worlds, printed beside ours."""

from iso_mj.experiment.paper_tables import TABLE7, table7_row
from iso_mj.learners.base import _MODULES
from iso_mj.worlds.registry import WORLDS


def test_table7_names_our_worlds_and_learners():
    paper_learners = {"qmix", "maddpg", "coma", "qtran", "mappo", "mat", "roma", "iso_magcg"}
    assert set(TABLE7) == {"navigation", "collection", "defense"} <= set(WORLDS)
    assert paper_learners <= set(_MODULES)  # every row is a learner `iso-mj train` knows
    for world, rows in TABLE7.items():
        assert set(rows) == paper_learners, world
        for learner, row in rows.items():
            assert set(row) == {"tsr", "acr", "ce"}
            assert all(len(v) == 2 and v[1] > 0 for v in row.values()), (world, learner)
            assert 0 < row["tsr"][0] < 100 and 0 < row["ce"][0] < 100


def test_table7_row_spot_values_and_what_has_no_paper_column():
    assert table7_row("navigation", "mappo")["tsr"] == (81.2, 1.7)  # Table 7, navigation, MAPPO
    assert table7_row("defense", "iso_magcg")["acr"] == (156.2, 4.6)
    assert table7_row("navigation", "ippo") is None  # the paper did not run IPPO
    assert table7_row("collection-easy", "mappo") is None  # a preset is not the paper's scenario
    assert table7_row("mpe2:simple_spread_v4", "mappo") is None
