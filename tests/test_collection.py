"""collection_v1: PettingZoo conformance, names, grip/carry physics, heavy resources,
delivery reward, determinism, bad input, and the heuristic."""

import mujoco
import numpy as np
import pytest

from iso_mj import make_env
from iso_mj.envs.collection import BACKWARD, FORWARD, GRIP, STOP
from iso_mj.envs.heuristics import collection_heuristic
from iso_mj.experiment.evaluation import run_episodes

FAR = np.array([[-6.0 + 1.3 * (r % 5), 5.0 + 1.3 * (r // 5)] for r in range(10)])  # out of the way


def test_make_env_spaces_and_intents():
    env = make_env("collection", n_agents=6, seed=0)
    assert env.name == "collection_v1" and env.frame_skip == 10
    assert env.possible_agents == [f"robot_{i}" for i in range(6)]
    assert env.intents == ("Collect", "Transport", "Cooperate", "Explore")
    assert env.action_space("robot_0").n == 6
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
    assert env.grip[0] == 5 and env.data.eq_active[env._eq_ids[0, 5]] == 1
    np.testing.assert_allclose(env.resource_positions[5], before, atol=0.03)  # the hitch holds it where it was
    gap = env.resource_positions[5] - env.positions[0]
    for _ in range(20):
        env.step({"robot_0": FORWARD})
    assert env.resource_positions[5][0] - start[0] > 1.5  # carried well off its start
    np.testing.assert_allclose(env.resource_positions[5] - env.positions[0], gap, atol=0.05)  # moves with the robot
    env.step({"robot_0": GRIP})  # release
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
        *_, infos = env.step({a: int(rng.integers(6)) for a in env.agents})
    # Robot 0 grips a light resource east of the depot and backs towards the depot with it.
    res = FAR.copy()
    res[5] = [4.4, -3.0]  # light
    env.reset(seed=0)
    env.set_layout([[3.7, -3.0], [-6.0, -6.0], [-4.5, -6.5]], [0.0, 0.0, 0.0], res)
    for _ in range(10):
        if env.pad_contacts()[0, 5]:
            break
        env.step({"robot_0": FORWARD, "robot_1": STOP, "robot_2": STOP})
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
    [({"robot_0": 6}, "robot_0"), ({"robot_1": -1}, "robot_1"), ({"robot_2": float("nan")}, "robot_2"),
     ({"robot_0": 1.0}, "robot_0"), ({"robot_1": "grip"}, "robot_1")],
)
def test_bad_actions_raise_and_leave_world_untouched(bad, culprit):
    env = make_env("collection", n_agents=3)
    env.reset(seed=0)
    env.step({a: FORWARD for a in env.agents})
    before = _snapshot(env)
    with pytest.raises(ValueError, match=culprit) as info:
        env.step({a: GRIP for a in env.agents} | bad)
    assert "Discrete(6)" in str(info.value)
    after = _snapshot(env)
    for x, y in zip(before, after):
        np.testing.assert_array_equal(x, y)


def test_heuristic_succeeds_on_a_seeded_majority_at_n6():
    env = make_env("collection", n_agents=6)
    summary = run_episodes(env, collection_heuristic, episodes=5, seed=100)
    assert summary.tsr > 0.5, (summary.successes, summary.events.get("delivered"))
