"""collection_v1: names, grip/carry physics, heavy resources, grip and release actions,
observation bits, reward terms (delivery, cooperation, potential-based shaping), presets,
bad input, and the heuristic. PettingZoo conformance and determinism: tests/test_worlds.py."""

import mujoco
import numpy as np
import pytest

from iso_mj import make_env
from typer.testing import CliRunner

from iso_mj.cli import app
from iso_mj.config import ConfigError
from iso_mj.worlds.collection.task import BACKWARD, FORWARD, GRIP, LEFT, RELEASE, REWARD_TERMS, RIGHT, STOP
from iso_mj.worlds.collection.heuristic import collection_heuristic
from iso_mj.worlds.registry import presets
from iso_mj.experiment.evaluation import run_episodes

FAR = np.array([[-6.0 + 1.3 * (r % 5), 5.0 + 1.3 * (r // 5)] for r in range(10)])  # out of the way


def terms_of(info):
    """One robot's reward terms of a step, by name, from its flat `reward/<term>` infos."""
    return {term: info[f"reward/{term}"] for term in REWARD_TERMS}


def test_make_env_spaces_and_intents():
    env = make_env("collection", n_agents=6, seed=0)
    assert env.name == "collection_v1" and env.frame_skip == 10
    assert env.possible_agents == [f"robot_{i}" for i in range(6)]
    assert env.intents == ("Collect", "Transport", "Cooperate", "Explore")
    assert env.action_space("robot_0").n == 7
    assert env.heavy.sum() == 3 and len(env.heavy) == 10


def test_one_switched_off_connect_per_robot_and_resource():
    m = make_env("collection", n_agents=3).model
    assert m.neq == 3 * 10 and m.nu == 2 * 3
    assert {m.equality(i).name for i in range(m.neq)} == {f"grip_{i}_{r}" for i in range(3) for r in range(10)}
    assert (m.eq_type == mujoco.mjtEq.mjEQ_CONNECT).all()
    assert not m.eq_active0.any()  # every grip starts switched off


# Names, determinism (grips are in the state) and spaces: tests/test_worlds.py.


def test_infos_carry_what_a_labeller_needs():
    env = make_env("collection", n_agents=3)
    _, infos = env.reset(seed=0)
    info = infos["robot_2"]
    for key in ("position", "velocity", "heading", "grip", "resource_positions", "delivered", "depot", "nearest_distance"):
        assert key in info
    assert info["grip"] == -1 and info["resource_positions"].shape == (10, 2)
    expected = min(np.linalg.norm(env.positions[2] - env.positions[j]) for j in (0, 1))
    assert info["nearest_distance"] == pytest.approx(expected)


def _one_robot_at(env, start, yaw, resources):
    env.reset(seed=0)
    starts = np.array([start] + [[-6.5 + 1.0 * i, -6.5] for i in range(env.n_agents - 1)], float)
    env.set_layout(starts, [yaw] + [0.0] * (env.n_agents - 1), resources)


def test_scripted_grip_carries_a_light_resource_with_the_robot():
    env = make_env("collection", n_agents=1)
    res = FAR.copy()
    res[5] = [4.0, 3.0]  # light (the first three are heavy)
    _one_robot_at(env, [3.3, 3.0], 0.0, res)
    start = env.resource_positions[5].copy()
    for _ in range(15):
        if env.pad_contacts()[0, 5]:
            break
        env.step({"robot_0": FORWARD})
    assert env.pad_contacts()[0, 5], "the gripper never touched the resource"
    for _ in range(3):
        env.step({"robot_0": STOP})  # come to rest against it
    assert env.pad_contacts()[0, 5]
    before = env.resource_positions[5].copy()
    env.step({"robot_0": GRIP})
    assert env.grip[0] == 5 and env.data.eq_active[env.physics.eq_ids[0, 5]] == 1
    np.testing.assert_allclose(env.resource_positions[5], before, atol=0.03)  # the hitch holds it where it was
    gap = env.resource_positions[5] - env.positions[0]
    for _ in range(20):
        env.step({"robot_0": FORWARD})
    assert env.resource_positions[5][0] - start[0] > 1.5  # carried well off its start
    np.testing.assert_allclose(env.resource_positions[5] - env.positions[0], gap, atol=0.05)  # moves with the robot
    env.step({"robot_0": RELEASE})
    assert env.grip[0] == -1 and not env.data.eq_active.any()
    for _ in range(10):
        env.step({"robot_0": BACKWARD})
    assert np.linalg.norm(env.resource_positions[5] - env.positions[0]) > np.linalg.norm(gap) + 0.5  # left behind


def _push_heavy(pushers: int) -> float:
    env = make_env("collection", n_agents=2)
    res = FAR.copy()
    res[0] = [4.0, -3.0]  # heavy, radius 0.5
    starts = [[3.24, -3.26], [3.24, -2.74]] if pushers == 2 else [[3.24, -3.0], [-6.0, -6.0]]
    env.reset(seed=0)
    env.set_layout(starts, [0.0, 0.0], res)
    drive = {"robot_0": FORWARD, "robot_1": FORWARD if pushers == 2 else STOP}
    for _ in range(8):
        env.step(drive)
    env.step({"robot_0": GRIP, "robot_1": GRIP if pushers == 2 else STOP})
    assert (env.grip[:pushers] == 0).all()
    start = env.resource_positions[0].copy()
    for _ in range(30):
        env.step(drive)
    return float(np.linalg.norm(env.resource_positions[0] - start))


def test_one_robot_moves_a_heavy_resource_much_less_than_two():
    alone, together = _push_heavy(1), _push_heavy(2)
    assert together > 0.6 and alone < 0.05 * together, (alone, together)


def test_heavy_load_has_a_force_margin_either_way():
    """The physics behind the distances: a heavy resource's static friction lies well
    above one robot's stall force and well below two robots', and the wheels' floor
    traction exceeds the motors' stall force (so the motors, not slip, set it)."""
    env = make_env("collection", n_agents=2)
    env.reset(seed=0)
    env.set_layout([[3.0, -3.0], [-3.0, -3.0]], [0.0, 0.0], FAR)
    for _ in range(5):
        env.step({"robot_0": STOP, "robot_1": STOP})
    m, d = env.model, env.data
    g = -m.opt.gravity[2]
    wheel = m.geom("robot_0/wheel_left")
    stall = 2 * env.config.drive_torque / wheel.size[0]  # both wheels at full torque (gear 1)
    body = m.body("resource_0")
    assert env.heavy[0]
    foot = m.geom("resource_0_foot_0")
    assert foot.priority[0] > 0  # the feet's friction is the one used against the floor
    friction = foot.friction[0] * body.subtreemass[0] * g
    assert 1.3 * stall < friction < 2 * stall / 1.3, (stall, friction)
    floor = m.geom("floor").id
    wheels = {m.geom(f"robot_0/wheel_{side}").id for side in ("left", "right")}
    feet = {m.geom(f"resource_0_foot_{k}").id for k in range(4)}
    load, touching, force = 0.0, set(), np.zeros(6)
    for c in range(d.ncon):
        pair = {int(d.contact[c].geom1), int(d.contact[c].geom2)}
        if floor not in pair:
            continue
        other = (pair - {floor}).pop()
        mujoco.mj_contactForce(m, d, c, force)
        if other in wheels:
            load += force[0]
        if m.geom_bodyid[other] == body.id:
            touching.add(other)
    assert touching == feet  # the resource stands on its four feet, its cylinder clear of the floor
    assert wheel.friction[0] * load > 1.3 * stall, (wheel.friction[0] * load, stall)


def test_delivery_pays_five_to_the_gripper_and_parks_the_resource():
    env = make_env("collection", n_agents=2)
    res = FAR.copy()
    res[4] = [2.7, 0.0]  # light, just outside the 2 m depot
    env.reset(seed=0)
    env.set_layout([[3.4, 0.0], [-6.0, -6.0]], [np.pi, 0.0], res)
    for _ in range(10):
        if env.pad_contacts()[0, 4]:
            break
        env.step({"robot_0": FORWARD, "robot_1": STOP})
    env.step({"robot_0": GRIP, "robot_1": STOP})
    assert env.grip[0] == 4
    for _ in range(20):
        _, rewards, *_ = env.step({"robot_0": FORWARD, "robot_1": STOP})
        if env.delivered[4]:
            break
    assert env.delivered[4]
    assert rewards["robot_0"] == pytest.approx(5.0 - 0.01)
    assert rewards["robot_1"] == pytest.approx(-0.01)
    assert env.grip[0] == -1 and not env.data.eq_active.any()
    assert env.resource_positions[4][0] > env.config.arena_size / 2  # parked outside the walls
    assert env.episode_stats["delivered"] == 1.0


def test_intent_labels_appear_are_valid_and_a_lone_carrier_is_transport():
    env = make_env("collection", n_agents=3)
    _, infos = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(20):
        assert all(0 <= info["intent"] < len(env.intents) for info in infos.values())
        *_, infos = env.step({a: int(rng.integers(7)) for a in env.agents})
    # Robot 0 grips a light resource east of the depot and backs towards the depot with it.
    res = FAR.copy()
    res[5] = [4.4, -3.0]  # light
    env.reset(seed=0)
    env.set_layout([[3.7, -3.0], [-6.0, -6.0], [-4.5, -6.5]], [0.0, 0.0, 0.0], res)
    for _ in range(10):
        if env.pad_contacts()[0, 5]:
            break
        env.step({"robot_0": FORWARD, "robot_1": STOP, "robot_2": STOP})
    env.step({"robot_0": STOP, "robot_1": STOP, "robot_2": STOP})  # grip keeps the wheels' last command
    env.step({"robot_0": GRIP, "robot_1": STOP, "robot_2": STOP})
    assert env.grip[0] == 5
    labels = []
    for _ in range(10):
        *_, infos = env.step({"robot_0": BACKWARD, "robot_1": STOP, "robot_2": STOP})
        labels.append(env.intents[infos["robot_0"]["intent"]])
    assert env.positions[0][0] < 3.4 and env.grip[0] == 5  # it really carried the resource back
    assert labels == ["Transport"] * 10, labels
    env_off = make_env("collection", n_agents=2, intent_labels=False)
    _, infos = env_off.reset(seed=0)
    assert "intent" not in infos["robot_0"]


def _snapshot(env):
    d = env.data
    return d.qpos.copy(), d.qvel.copy(), d.eq_active.copy(), d.time, env.step_count, env.grip.copy()


@pytest.mark.parametrize(
    "bad, culprit",
    [({"robot_0": 7}, "robot_0"), ({"robot_1": -1}, "robot_1"), ({"robot_2": float("nan")}, "robot_2"),
     ({"robot_0": 1.0}, "robot_0"), ({"robot_1": "grip"}, "robot_1")],
)
def test_bad_actions_raise_and_leave_world_untouched(bad, culprit):
    env = make_env("collection", n_agents=3)
    env.reset(seed=0)
    env.step({a: FORWARD for a in env.agents})
    before = _snapshot(env)
    with pytest.raises(ValueError, match=culprit) as info:
        env.step({a: GRIP for a in env.agents} | bad)
    assert "Discrete(7)" in str(info.value)
    after = _snapshot(env)
    for x, y in zip(before, after):
        np.testing.assert_array_equal(x, y)


def test_heuristic_succeeds_on_a_seeded_majority_at_n6():
    env = make_env("collection", n_agents=6)
    summary = run_episodes(env, collection_heuristic, episodes=5, seed=100)
    assert summary.tsr > 0.5, (summary.successes, summary.events.get("delivered"))


# --------------------------------------------------------------------------- grip and release, observation bits


def _light_in_reach(**overrides):
    """One robot at rest with its pad on light resource 5 (east of the depot, robot facing east)."""
    env = make_env("collection", n_agents=2, **overrides)
    res = FAR.copy()
    res[5] = [4.0, 3.0]
    env.reset(seed=0)
    env.set_layout([[3.3, 3.0], [-6.0, -6.0]], [0.0, 0.0], res)
    for _ in range(15):
        if env.pad_contacts()[0, 5]:
            break
        env.step({"robot_0": FORWARD, "robot_1": STOP})
    for _ in range(3):
        env.step({"robot_0": STOP, "robot_1": STOP})
    assert env.pad_contacts()[0, 5]
    return env


def test_grip_holds_grip_again_is_a_no_op_and_release_lets_go():
    env = _light_in_reach()
    idle = {"robot_1": STOP}
    obs, *_ = env.step({"robot_0": STOP} | idle)
    assert obs["robot_0"][10] == 1.0 and obs["robot_1"][10] == 0.0  # "grip would take hold now"
    obs, *_ = env.step({"robot_0": GRIP} | idle)
    assert env.grip[0] == 5 and obs["robot_0"][7] == 1.0 and obs["robot_0"][10] == 0.0
    for _ in range(3):
        env.step({"robot_0": GRIP} | idle)  # gripping again keeps the hold
        assert env.grip[0] == 5 and env.data.eq_active[env.physics.eq_ids[0, 5]] == 1
    env.step({"robot_0": RELEASE} | idle)
    assert env.grip[0] == -1 and not env.data.eq_active.any()
    env.step({"robot_0": RELEASE} | idle)  # nothing held: a no-op
    assert env.grip[0] == -1 and not env.data.eq_active.any()


def test_grip_or_release_with_nothing_in_reach_keeps_the_wheels_driving():
    env = make_env("collection", n_agents=2)
    env.reset(seed=0)
    env.set_layout([[-2.0, -5.0], [-6.0, 6.0]], [0.0, 0.0], FAR)  # open floor ahead of robot 0
    for _ in range(10):
        env.step({"robot_0": FORWARD, "robot_1": STOP})
    speed = np.linalg.norm(env.velocities[0])
    assert speed > 0.8
    start = env.positions[0].copy()
    for action in [GRIP] * 5 + [RELEASE] * 5:
        env.step({"robot_0": action, "robot_1": STOP})
        assert env.grip[0] == -1
        np.testing.assert_allclose(env.data.ctrl[0:2], env.config.drive_torque)  # still driving forward
    assert env.positions[0][0] - start[0] > 0.8 * speed * 1.0  # 10 steps of 0.1 s at (about) the same speed
    assert np.linalg.norm(env.velocities[0]) > 0.8 * speed
    env.step({"robot_0": LEFT, "robot_1": STOP})
    env.step({"robot_0": GRIP, "robot_1": STOP})  # the last motion command, now a turn, goes on
    np.testing.assert_allclose(env.data.ctrl[0:2], [-env.config.turn_torque, env.config.turn_torque])


def test_observe_motion_shows_the_wheels_command_that_grip_and_release_keep():
    """observe_motion appends the wheels' command, one-hot, after v1's columns, which stay as they were."""
    moves = [FORWARD, FORWARD, GRIP, RELEASE, LEFT, GRIP, BACKWARD, STOP, RIGHT]
    wheels = [FORWARD, FORWARD, FORWARD, FORWARD, LEFT, LEFT, BACKWARD, STOP, RIGHT]
    runs = {}
    for observe in (False, True):
        env = make_env("collection", n_agents=2, observe_motion=observe)
        obs, _ = env.reset(seed=0)
        env.set_layout([[-2.0, -5.0], [-6.0, 6.0]], [0.0, 0.0], FAR)
        obs = env._observations()
        rows = [obs]
        for action in moves:
            obs, *_ = env.step({"robot_0": action, "robot_1": STOP})
            rows.append(np.stack([obs["robot_0"], obs["robot_1"]]))
        runs[observe] = np.stack(rows)
    plain, seen = runs[False], runs[True]
    assert seen.shape[-1] == plain.shape[-1] + 5
    np.testing.assert_array_equal(seen[..., :-5], plain)  # v1's columns, the same trajectory
    expected = np.eye(5)[[STOP] + wheels]
    np.testing.assert_array_equal(seen[:, 0, -5:], expected)
    np.testing.assert_array_equal(seen[:, 1, -5:], np.eye(5)[[STOP] * len(expected)])


def test_observe_neighbour_velocity_shows_where_the_other_robot_goes_in_the_observers_frame():
    runs = {}
    for observe in (False, True):
        env = make_env("collection", n_agents=2, observe_neighbour_velocity=observe)
        env.reset(seed=0)
        env.set_layout([[-2.0, -5.0], [-6.0, 3.0]], [np.pi / 2, 0.0], FAR)  # robot 0 faces +y, robot 1 +x
        for _ in range(6):
            obs, *_ = env.step({"robot_0": STOP, "robot_1": FORWARD})
        runs[observe] = np.stack([obs["robot_0"], obs["robot_1"]])
    plain, seen = runs[False], runs[True]
    M = env.config.n_neighbours
    assert seen.shape[-1] == plain.shape[-1] + 2 * M  # (x, y) for each of the M slots
    np.testing.assert_array_equal(seen[:, :-2 * M], plain)  # v1's columns stay put
    block = seen[:, -2 * M:]
    np.testing.assert_array_equal(block[:, 2:], 0.0)  # one neighbour: the other slots are missing
    speed = env.velocities[1, 0]
    assert speed > 0.3  # robot 1 drives east
    # robot 0 faces north, so an eastward velocity is to its right: (0, -speed) / 1.5 m/s
    np.testing.assert_allclose(block[0, :2], [0.0, -speed / 1.5], atol=0.02)
    np.testing.assert_allclose(block[1, :2], env.velocities[0] / 1.5, atol=1e-5)  # robot 0 stands still


def _dock_heavy(first_only: bool = False, **config):
    """Two robots side by side at heavy resource 0, east of the depot, both gripping (or
    robot 0 alone)."""
    env = make_env("collection", n_agents=2, **config)
    res = FAR.copy()
    res[0] = [4.0, -3.0]
    env.reset(seed=0)
    env.set_layout([[3.24, -3.26], [3.24, -2.74]], [0.0, 0.0], res)
    for _ in range(8):
        env.step({"robot_0": FORWARD, "robot_1": FORWARD})
    for _ in range(2):
        env.step({"robot_0": STOP, "robot_1": STOP})
    obs, *_ = env.step({"robot_0": GRIP, "robot_1": STOP})
    assert env.grip[0] == 0 and env.grip[1] == -1
    if not first_only:
        obs, *_ = env.step({"robot_0": STOP, "robot_1": GRIP})
        assert env.grip[1] == 0
    return env, obs


def test_holding_a_heavy_resource_alone_is_an_observation_bit():
    env, obs = _dock_heavy(first_only=True)
    assert obs["robot_0"][8] == 1.0 and obs["robot_0"][9] == 1.0  # heavy, alone
    assert obs["robot_1"][9] == 0.0 and obs["robot_1"][10] == 1.0  # not holding; its pad touches it
    obs, *_ = env.step({"robot_0": STOP, "robot_1": GRIP})
    assert env.grip[1] == 0
    for agent in ("robot_0", "robot_1"):
        assert obs[agent][8] == 1.0 and obs[agent][9] == 0.0  # held by two: not alone
    light = _light_in_reach()
    obs, *_ = light.step({"robot_0": GRIP, "robot_1": STOP})
    assert light.grip[0] == 5 and obs["robot_0"][8] == 0.0 and obs["robot_0"][9] == 0.0


# --------------------------------------------------------------------------- reward terms


def _run(env, actions, steps):
    """Step `actions` (a dict) `steps` times; the sum of each reward term per robot."""
    total = {term: np.zeros(env.n_agents) for term in REWARD_TERMS}
    for _ in range(steps):
        _, rewards, _, _, infos = env.step(actions)
        for i, agent in enumerate(env.possible_agents):
            terms = terms_of(infos[agent])
            assert rewards[agent] == pytest.approx(sum(terms.values()))
            for term in REWARD_TERMS:
                total[term][i] += terms[term]
    return total


def test_cooperation_pays_for_new_progress_of_a_jointly_held_resource_not_for_holding():
    env, _ = _dock_heavy()
    cfg = env.config
    gap = lambda: np.linalg.norm(env.resource_positions[0] - env.depot) - cfg.depot_radius  # noqa: E731
    record = [np.linalg.norm(np.array([4.0, -3.0]) - env.depot) - cfg.depot_radius]  # where it was laid out

    def run(actions, steps):
        paid = np.zeros(2)
        for _ in range(steps):
            paid += _run(env, actions, 1)["coop"]
            record.append(min(record[-1], gap()))
        return paid

    held = run({"robot_0": STOP, "robot_1": STOP}, 20)
    assert (held == 0.0).all()  # holding still pays nothing
    best0 = record[-1]
    home = run({"robot_0": BACKWARD, "robot_1": BACKWARD}, 25)  # tow it towards the depot
    best = record[-1]
    assert best0 - best > 0.3, (best0, best)
    np.testing.assert_allclose(home, cfg.reward_coop * (best0 - best), rtol=1e-6)
    away = run({"robot_0": FORWARD, "robot_1": FORWARD}, 20)  # push it back out
    assert gap() > best + 0.15
    np.testing.assert_allclose(away, cfg.reward_coop * (best - record[-1]), rtol=1e-6)
    assert (away < 0.02 * cfg.reward_coop).all()  # only the coasting of its first step, still homewards
    best, out = record[-1], gap()
    back = run({"robot_0": BACKWARD, "robot_1": BACKWARD}, 35)  # and home again
    assert gap() < best  # past its old record: only that part pays
    np.testing.assert_allclose(back, cfg.reward_coop * (best - record[-1]), rtol=1e-6)
    assert (back < 0.5 * cfg.reward_coop * (out - gap())).all()  # the way back in did not pay again
    assert env.episode_stats["return_coop"] == pytest.approx(2 * cfg.reward_coop * (record[0] - record[-1]))
    env.step({"robot_0": STOP, "robot_1": RELEASE})
    alone = run({"robot_0": BACKWARD, "robot_1": STOP}, 10)
    assert (alone == 0.0).all()  # one robot holding is no cooperation


def test_reward_terms_are_named_in_infos_and_episode_stats():
    env = make_env("collection", n_agents=3, reward_approach=0.5, reward_carry=0.5)
    summary = run_episodes(env, collection_heuristic, episodes=1, seed=100)
    stats = env.episode_stats
    assert stats["return"] == pytest.approx(sum(stats[f"return_{t}"] for t in REWARD_TERMS))
    assert stats["return_delivery"] > 0 and stats["return_approach"] > 0 and stats["return_carry"] > 0
    assert stats["return_step"] == pytest.approx(-0.01 * 3 * summary.lengths[0])
    env.reset(seed=0)
    _, rewards, _, _, infos = env.step({a: FORWARD for a in env.agents})
    assert set(env.reward_terms) == set(REWARD_TERMS)  # the team's sums of the last step, by term
    for term in REWARD_TERMS:
        assert env.reward_terms[term] == pytest.approx(sum(info[f"reward/{term}"] for info in infos.values()))
    assert sum(env.reward_terms.values()) == pytest.approx(sum(rewards.values()))


def test_contact_costs_robots_that_touch_each_other_and_is_off_by_default():
    """Two robots driven nose to nose touch (a MuJoCo contact) and pay reward_contact each
    step they do; a third, far away, pays nothing; with the default (0) nobody pays."""
    paid = {}
    for cost in (0.0, -0.1):
        env = make_env("collection", n_agents=3, reward_contact=cost)
        env.reset(seed=0)
        env.set_layout([[-0.6, -4.0], [0.6, -4.0], [-6.0, 6.0]], [0.0, np.pi, 0.0], FAR)
        drive = {"robot_0": FORWARD, "robot_1": FORWARD, "robot_2": STOP}
        paid[cost], touched = np.zeros(3), 0
        for _ in range(30):
            _, rewards, _, _, infos = env.step(drive)
            touching = env.physics.robot_contacts()
            assert (touching == touching.T).all() and not touching[2].any()
            touched += int(touching[0, 1])
            terms = [infos[f"robot_{i}"]["reward/contact"] for i in range(3)]
            assert terms == pytest.approx([cost * touching[0, 1]] * 2 + [0.0])
            assert sum(rewards.values()) == pytest.approx(sum(env.reward_terms.values()))
            paid[cost] += terms
        assert touched >= 10  # they were pressed together for most of the run
    assert (paid[0.0] == 0.0).all() and paid[-0.1][0] == paid[-0.1][1] < 0.0 and paid[-0.1][2] == 0.0
    with pytest.raises(ConfigError, match="reward_contact"):
        make_env("collection", reward_contact=0.5)  # a cost, never a bonus for bumping


def test_contact_spares_two_robots_holding_the_same_resource(monkeypatch):
    env, _ = _dock_heavy(reward_contact=-0.1)
    # Say they touch (side by side at the load they share) whatever the contacts are.
    monkeypatch.setattr(env.physics, "robot_contacts", lambda: np.array([[False, True], [True, False]]))
    _, _, _, _, infos = env.step({"robot_0": STOP, "robot_1": STOP})
    assert [infos[a]["reward/contact"] for a in ("robot_0", "robot_1")] == [0.0, 0.0]
    _, _, _, _, infos = env.step({"robot_0": STOP, "robot_1": RELEASE})  # now one holds, one does not
    assert [infos[a]["reward/contact"] for a in ("robot_0", "robot_1")] == pytest.approx([-0.1, -0.1])


# --------------------------------------------------------------------------- shaping


def test_shaping_is_off_by_default():
    env = make_env("collection", n_agents=2)
    assert env.config.reward_approach == 0.0 and env.config.reward_carry == 0.0
    env.reset(seed=0)
    total = _run(env, {"robot_0": FORWARD, "robot_1": LEFT}, 10)
    assert (total["approach"] == 0.0).all() and (total["carry"] == 0.0).all()


@pytest.mark.parametrize("discount, split, own", [(1.0, False, False), (0.9, True, False), (1.0, True, True)])
def test_shaping_is_potential_based_over_an_episode(discount, split, own):
    env = make_env("collection", n_agents=6, reward_approach=0.5, reward_carry=0.3,
                   shaping_discount=discount, split_among_holders=split, shaping_own_deliveries=own)
    env.reset(seed=101)
    start = env.shaping_potentials()
    total = {term: np.zeros(6) for term in REWARD_TERMS}
    deliveries, t = 0, 0
    while env.agents:
        before = env.shaping_potentials()
        _, _, _, _, infos = env.step(collection_heuristic(env))
        after = env.shaping_potentials()
        for i, agent in enumerate(env.possible_agents):
            terms = terms_of(infos[agent])
            assert terms["approach"] == pytest.approx(discount * after[0, i] - before[0, i], abs=1e-12)
            assert terms["carry"] == pytest.approx(discount * after[1, i] - before[1, i], abs=1e-12)
            total["approach"][i] += discount**t * terms["approach"]
            total["carry"][i] += discount**t * terms["carry"]
        deliveries, t = int(env.delivered.sum()), t + 1
    assert deliveries >= 5
    # The discounted sum over the episode telescopes to the potentials' change,
    # discount^T Phi_T - Phi_0 (Ng et al. 1999): no loop of states can pay.
    end = env.shaping_potentials()
    np.testing.assert_allclose(total["approach"], discount**t * end[0] - start[0], atol=1e-9)
    np.testing.assert_allclose(total["carry"], discount**t * end[1] - start[1], atol=1e-9)


def _two_robots_at_light_resource(env) -> None:
    """Reset a 3-robot env with light resource 4 at (2.7, 0), 0.7 m beyond the depot's edge,
    between robots 0 (east, facing west) and 1 (west, facing east), robot 2 far away; drive
    robots 0 and 1 forward until both pads touch it."""
    res = FAR.copy()
    res[4] = [2.7, 0.0]
    env.reset(seed=0)
    env.set_layout([[3.4, 0.0], [2.0, 0.0], [-6.0, -6.0]], [np.pi, 0.0, 0.0], res)
    for _ in range(10):
        touching = env.pad_contacts()[:2, 4]
        if touching.all():
            break
        env.step({"robot_0": STOP if touching[0] else FORWARD, "robot_1": STOP if touching[1] else FORWARD,
                  "robot_2": STOP})


def test_split_among_holders_pays_a_team_the_same_however_many_hold_a_resource():
    """Two robots on one light resource: each gets half its carry potential and half its
    delivery, and a third robot's approach potential aims past it at a resource still free."""
    env = make_env("collection", n_agents=3, reward_approach=0.5, reward_carry=0.5, split_among_holders=True)
    cfg = env.config
    _two_robots_at_light_resource(env)
    env.step({"robot_0": GRIP, "robot_1": GRIP, "robot_2": STOP})
    assert (env.grip[:2] == 4).all() and env.holders()[4] == 2
    gap = np.linalg.norm(env.resource_positions[4]) - cfg.depot_radius
    potentials = env.shaping_potentials()
    np.testing.assert_allclose(potentials[1, :2], 0.5 * (env._carry_span - gap) / 2, atol=1e-9)
    np.testing.assert_allclose(potentials[0, :2], 0.5 * env._approach_span / 2, atol=1e-9)  # one hand too many
    free = [r for r in range(cfg.n_resources) if r != 4]  # resource 4 needs no more hands
    reach = np.linalg.norm(env.resource_positions[free] - env.positions[2], axis=1) - env.resource_radii[free] - 0.28
    assert potentials[0, 2] == pytest.approx(0.5 * (env._approach_span - reach.min()), abs=1e-9)
    for _ in range(30):  # both drive west, into the depot
        _, _, _, _, infos = env.step({"robot_0": FORWARD, "robot_1": BACKWARD, "robot_2": STOP})
        if env.delivered[4]:
            break
    assert env.delivered[4]
    assert [infos[f"robot_{i}"]["reward/delivery"] for i in range(3)] == pytest.approx([2.5, 2.5, 0.0])


@pytest.mark.parametrize("split", [False, True])
def test_carry_needs_hands_pays_a_heavy_resource_only_once_it_has_its_two(split):
    """A heavy resource held alone cannot move: with carry_needs_hands its carry potential is
    0 until the second robot hitches, then both get it (halved with the split), and a release
    takes it from both; without the option the lone holder gets it at once."""
    shaping = dict(reward_approach=0.5, reward_carry=0.5, split_among_holders=split)
    alone, _ = _dock_heavy(first_only=True, **shaping)
    assert alone.shaping_potentials()[1, 0] > 0.0  # first published: paid for a load it cannot move
    env, _ = _dock_heavy(first_only=True, carry_needs_hands=True, **shaping)
    assert env.grip[0] == 0 and (env.shaping_potentials()[1] == 0.0).all()
    _, _, _, _, infos = env.step({"robot_0": STOP, "robot_1": GRIP})
    assert env.holders()[0] == 2
    gap = np.linalg.norm(env.resource_positions[0]) - env.config.depot_radius
    full = 0.5 * (env._carry_span - gap)
    each = full / 2 if split else full
    np.testing.assert_allclose(env.shaping_potentials()[1], [each, each], atol=1e-9)
    assert [infos[a]["reward/carry"] for a in ("robot_0", "robot_1")] == pytest.approx([each, each], abs=0.01)
    _, _, _, _, infos = env.step({"robot_0": RELEASE, "robot_1": STOP})
    assert env.grip[0] == -1 and (env.shaping_potentials()[1] == 0.0).all()
    assert [infos[a]["reward/carry"] for a in ("robot_0", "robot_1")] == pytest.approx([-each, -each], abs=0.01)


@pytest.mark.parametrize("own", [False, True])
def test_shaping_pays_approach_and_carry_progress_and_never_punishes_grip_or_delivery(own):
    env = make_env("collection", n_agents=2, reward_approach=0.5, reward_carry=0.5, shaping_own_deliveries=own)
    res = FAR.copy()
    res[4] = [3.4, 0.0]  # light, 1.4 m beyond the depot's edge, robot 0 east of it facing west
    env.reset(seed=0)
    env.set_layout([[4.6, 0.0], [-6.0, 3.6]], [np.pi, 0.0], res)  # robot 1 idles by the far resources
    idle = {"robot_1": STOP}
    reach = lambda: np.linalg.norm(env.resource_positions[4] - env.positions[0]) - 0.2 - 0.28  # noqa: E731
    before = reach()
    _, rewards, _, _, infos = env.step({"robot_0": FORWARD} | idle)
    assert infos["robot_0"]["reward/approach"] == pytest.approx(0.5 * (before - reach()), abs=1e-9)
    assert infos["robot_0"]["reward/approach"] > 0.0 and infos["robot_0"]["reward/carry"] == 0.0
    for _ in range(10):
        if env.pad_contacts()[0, 4]:
            break
        env.step({"robot_0": FORWARD} | idle)
    for _ in range(3):
        env.step({"robot_0": STOP} | idle)
    gap = np.linalg.norm(env.resource_positions[4]) - env.config.depot_radius
    _, _, _, _, infos = env.step({"robot_0": GRIP} | idle)
    assert env.grip[0] == 4
    terms = terms_of(infos["robot_0"])
    assert terms["approach"] >= -1e-3  # a grip never lowers the approach potential ...
    assert terms["carry"] == pytest.approx(0.5 * (env._carry_span - gap), abs=0.02)  # ... and raises carry's
    for _ in range(3):
        env.step({"robot_0": FORWARD} | idle)  # push it home on the hitch
    prev = np.linalg.norm(env.resource_positions[4]) - env.config.depot_radius
    _, _, _, _, infos = env.step({"robot_0": FORWARD} | idle)
    now = np.linalg.norm(env.resource_positions[4]) - env.config.depot_radius
    assert now < prev and infos["robot_0"]["reward/carry"] == pytest.approx(0.5 * (prev - now), abs=1e-9)
    for _ in range(30):
        _, _, _, _, infos = env.step({"robot_0": FORWARD} | idle)
        if env.delivered[4]:
            break
    assert env.delivered[4]
    # The delivery raises its holder's potentials, and the team's deliveries raise everyone's
    # (by g reward_approach + d reward_carry) unless each robot counts only its own.
    assert infos["robot_0"]["reward/approach"] > 0.0 and infos["robot_0"]["reward/carry"] >= 0.0
    idle_gain = infos["robot_1"]["reward/approach"] + infos["robot_1"]["reward/carry"]
    if own:
        assert idle_gain == pytest.approx(0.0, abs=1e-9)  # robot 1 stood still by other resources: nothing of its own changed
        assert env.shaping_potentials()[0, 0] >= 0.5 * env._approach_span  # robot 0's K is 1
    else:
        assert idle_gain == pytest.approx(0.5 * (env._approach_span + env._carry_span), abs=1e-6)
    assert infos["robot_0"]["reward/delivery"] == pytest.approx(5.0)


# --------------------------------------------------------------------------- presets


def test_presets_load_by_name_layered_on_the_defaults():
    assert {"collection-easy", "collection-hard"} <= set(presets("collection"))
    default, easy, hard = (make_env(name).config for name in ("collection", "collection-easy", "collection-hard"))
    assert (easy.n_resources, easy.n_heavy) == (4, 0) and easy.arena_size < default.arena_size
    assert easy.max_steps < default.max_steps < hard.max_steps
    assert hard.n_resources > default.n_resources and hard.n_heavy > default.n_heavy
    assert hard.arena_size > default.arena_size
    assert easy.heavy_mass == default.heavy_mass and easy.reward_delivery == default.reward_delivery  # the rest is the default
    env = make_env("collection-easy", n_agents=2, max_steps=20)
    assert env.name == "collection_v1" and env.config.max_steps == 20 and len(env.heavy) == 4
    with pytest.raises(ConfigError, match="collection-easy"):
        make_env("collection-medium")
    with pytest.raises(ConfigError, match="collection_v1"):
        make_env("collection_v0")


@pytest.mark.parametrize("preset", ["collection-easy", "collection-hard"])
def test_presets_pass_the_pettingzoo_api_test(preset):
    from pettingzoo.test import parallel_api_test

    parallel_api_test(make_env(preset, n_agents=3, max_steps=40), num_cycles=50)


def test_presets_run_from_the_cli():
    result = CliRunner().invoke(app, ["env", "collection-easy", "--agents", "2", "--episodes", "1", "--set", "max_steps=30"])
    assert result.exit_code == 0, result.output
    assert "collection_v1" in result.output


@pytest.mark.parametrize("limit", [False, True])
def test_hands_limit_lets_a_light_resource_take_one_robot(limit):
    """Two robots grip one light resource in the same step: both hold it without the limit;
    with `hands_limit` only the first does, the other's grip is a no-op that keeps its wheels
    on their last command, and its grip-would-take-hold bit is off."""
    env = make_env("collection", n_agents=3, hands_limit=limit)
    _two_robots_at_light_resource(env)
    assert env.pad_contacts()[:2, 4].all()
    wheels = env._motion[1]  # robot 1's last wheel command
    obs, *_ = env.step({"robot_0": GRIP, "robot_1": GRIP, "robot_2": STOP})
    assert env.holders()[4] == (1 if limit else 2)
    assert env.grip[0] == 4 and env.grip[1] == (-1 if limit else 4)
    if limit:
        assert obs["robot_1"][10] == 0.0  # touching a resource that takes no more hands
        assert env._motion[1] == wheels  # the no-op grip left robot 1's wheels on their last command
        env.step({"robot_0": RELEASE, "robot_1": STOP, "robot_2": STOP})
        obs, *_ = env.step({"robot_0": STOP, "robot_1": STOP, "robot_2": STOP})
        assert env.holders()[4] == 0 and obs["robot_1"][10] == float(env.pad_contacts()[1, 4])
