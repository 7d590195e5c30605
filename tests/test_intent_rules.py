"""Navigation and collection intention rules (paper 3.2.4): every rule, every
precedence case, online == batch, and the auto-checks."""

from __future__ import annotations

import numpy as np
import pytest

from iso_mj.intent import (
    COLLECTION_INTENTS,
    NAVIGATION_INTENTS,
    NO_LABEL,
    CollectionLabeller,
    CollectionTrajectory,
    NavigationLabeller,
    NavigationParams,
    NavigationTrajectory,
    auto_check_collection,
    auto_check_navigation,
    collection_targets,
    label_collection,
    label_navigation,
    navigation_rule_masks,
)

NAV, AVO, WAI, REP = (NAVIGATION_INTENTS.index(k) for k in ("Navigate", "Avoid", "Wait", "Replan"))
COL, TRA, COO, EXP = (COLLECTION_INTENTS.index(k) for k in ("Collect", "Transport", "Cooperate", "Explore"))
DT = 0.1


def integrate(start: np.ndarray, vel: np.ndarray) -> np.ndarray:
    """Positions (T, n, 2) from a start (n, 2) and velocities (T, n, 2): p[t+1] = p[t] + v[t] dt."""
    steps = np.concatenate([np.zeros_like(vel[:1]), vel[:-1] * DT], axis=0)
    return start[None] + np.cumsum(steps, axis=0)


def nav_traj(vel, start, goal, alive=None) -> NavigationTrajectory:
    vel = np.asarray(vel, dtype=float)
    return NavigationTrajectory(integrate(np.asarray(start, float), vel), vel, goal, alive)


def online_nav(traj: NavigationTrajectory, params=NavigationParams()) -> np.ndarray:
    lab = NavigationLabeller(traj.n_agents, params)
    return np.stack(
        [lab.step(traj.pos[t], traj.vel[t], traj.goal[t], traj.alive[t]) for t in range(traj.n_steps)]
    )


def const_vel(v, T, n=1):
    return np.tile(np.asarray(v, float), (T, n, 1))


# ---------------------------------------------------------------------------
# Navigation rules
# ---------------------------------------------------------------------------


def test_intent_tuples_match_the_paper():
    assert NAVIGATION_INTENTS == ("Navigate", "Avoid", "Wait", "Replan")
    assert COLLECTION_INTENTS == ("Collect", "Transport", "Cooperate", "Explore")


def test_navigate_when_velocity_points_to_goal():
    # 30 degrees off the goal direction: cos = 0.866 > 0.8.
    v = [np.cos(np.pi / 6), np.sin(np.pi / 6)]
    traj = nav_traj(const_vel(v, 10), [[0, 0]], [[100, 0]])
    assert (label_navigation(traj) == NAV).all()


def test_deviation_without_neighbour_fires_no_rule_and_falls_back_to_navigate():
    # First 5 steps straight at the goal, then 45 degrees off (cos 0.707 <= 0.8)
    # with nobody near: no rule fires, the fallback is Navigate.
    vel = np.concatenate([const_vel([1, 0], 5), const_vel([1, 1], 5)])
    traj = nav_traj(vel, [[0, 0]], [[100, 0]])
    masks = navigation_rule_masks(traj)
    assert not any(m[5:].any() for m in masks.values())
    assert (label_navigation(traj) == NAV).all()


def test_first_step_with_no_rule_falls_back_to_navigate():
    # Moving away from the goal, alone, from the first step: fallback Navigate.
    traj = nav_traj(const_vel([-1, 0], 4), [[0, 0]], [[100, 0]])
    assert (label_navigation(traj) == NAV).all()


def test_wait_after_more_than_three_stationary_steps():
    vel = np.concatenate([const_vel([1, 0], 3), const_vel([0.05, 0], 6)])
    traj = nav_traj(vel, [[0, 0]], [[100, 0]])
    lab = label_navigation(traj)[:, 0]
    # Stationary from step 3; 1, 2, 3 stationary steps are not "more than 3".
    np.testing.assert_array_equal(lab, [NAV, NAV, NAV, NAV, NAV, NAV, WAI, WAI, WAI])


def test_stationary_steps_before_wait_fall_back_to_navigate():
    # Avoiding a close robot, then stopping: the 3 stationary steps before Wait
    # fire no rule (Avoid needs motion), so they are the Navigate fallback.
    vel = np.zeros((8, 2, 2))
    vel[:3, 0] = [0, 1]  # perpendicular to its goal
    traj = nav_traj(vel, [[0, 0], [1, 0]], [[100, 0], [1, 0]])
    masks = navigation_rule_masks(traj)
    assert not any(m[3:6, 0].any() for m in masks.values())
    lab = label_navigation(traj)[:, 0]
    np.testing.assert_array_equal(lab, [AVO, AVO, AVO, NAV, NAV, NAV, WAI, WAI])


def test_avoid_needs_a_neighbour_within_d_safe():
    vel = np.zeros((4, 2, 2))
    vel[:, 0] = [0, 1]  # robot 0 moves across its goal direction
    goal = [[100, 0], [0, 0]]
    close = nav_traj(vel, [[0, 0], [1.5, 0]], goal)
    far = nav_traj(vel, [[0, 0], [5.0, 0]], goal)
    assert (label_navigation(close)[:, 0] == AVO).all()
    assert (label_navigation(far)[:, 0] == NAV).all()  # fallback, no neighbour
    # A dead neighbour does not count.
    dead = nav_traj(vel, [[0, 0], [1.5, 0]], goal, alive=np.array([[True, False]] * 4))
    assert (label_navigation(dead)[:, 0] == NAV).all()
    assert (label_navigation(dead)[:, 1] == NO_LABEL).all()


def test_avoid_needs_deviation():
    # Straight at the goal with a robot 1 m away: Navigate, not Avoid.
    vel = np.zeros((4, 2, 2))
    vel[:, 0] = [1, 0]
    traj = nav_traj(vel, [[0, 0], [0, 1]], [[100, 0], [0, 1]])
    assert (label_navigation(traj)[:, 0] == NAV).all()


def test_replan_on_a_turn_over_90_degrees_within_horizon():
    # Heading +x (away from a goal at -x: fallback Navigate), then turning to
    # -x straight at the goal: Navigate fires too, Replan wins while the old
    # heading is within the last H - 1 = 4 steps.
    vel = np.concatenate([const_vel([1, 0], 6), const_vel([-1, 0], 8)])
    traj = nav_traj(vel, [[0, 0]], [[-100, 0]])
    masks = navigation_rule_masks(traj)
    assert masks["Replan"][6:10, 0].all() and masks["Navigate"][6:10, 0].all()
    lab = label_navigation(traj)[:, 0]
    np.testing.assert_array_equal(lab[6:10], REP)
    np.testing.assert_array_equal(lab[10:], NAV)
    np.testing.assert_array_equal(lab[:6], NAV)


def test_turn_of_90_degrees_or_less_is_not_replan():
    # Exactly 80 degrees per turn, each turn compared with up to 4 steps back:
    # once the earlier heading is out of the window no pair exceeds 90 degrees.
    vel = np.concatenate([const_vel([1, 0], 6), const_vel([np.cos(1.396), np.sin(1.396)], 6)])
    traj = nav_traj(vel, [[0, 0]], [[100, 0]])
    assert not navigation_rule_masks(traj)["Replan"].any()


def test_slow_turn_outside_horizon_is_not_replan():
    # 180 degrees in 6 steps of 36 degrees: within any 5 steps only 144 > 90,
    # so this does replan; at 20 degrees per step 4 steps span 80: no replan.
    angles_fast = np.deg2rad(np.arange(6) * 36.0)
    angles_slow = np.deg2rad(np.arange(10) * 20.0)
    for angles, expect in ((angles_fast, True), (angles_slow, False)):
        vel = np.stack([np.cos(angles), np.sin(angles)], -1)[:, None, :]
        traj = nav_traj(vel, [[0, 0]], [[0, 100]])
        assert navigation_rule_masks(traj)["Replan"].any() == expect


def test_replan_across_a_short_stop():
    # +x, stop 2 steps (not Wait), then -x: the +x heading 3 steps back counts.
    vel = np.concatenate([const_vel([1, 0], 4), const_vel([0, 0], 2), const_vel([-1, 0], 4)])
    traj = nav_traj(vel, [[0, 0]], [[-100, 0]])
    lab = label_navigation(traj)[:, 0]
    assert lab[6] == REP
    assert not (lab == WAI).any()


def test_precedence_avoid_over_replan():
    # Robot 0 turns around beside robot 1, its goal off to the side: both rules fire.
    vel = np.zeros((10, 2, 2))
    vel[:5, 0] = [0, 1]
    vel[5:, 0] = [0, -1]
    traj = nav_traj(vel, [[0, 0], [1, 0.5]], [[100, 0], [1, 0.5]])
    masks = navigation_rule_masks(traj)
    both = masks["Avoid"][:, 0] & masks["Replan"][:, 0]
    assert both[5:9].all()
    assert (label_navigation(traj)[both, 0] == AVO).all()


def test_precedence_wait_over_everything_and_rules_are_exclusive_but_replan():
    rng = np.random.default_rng(3)
    traj = random_nav_traj(rng, T=300, n=6)
    m = navigation_rule_masks(traj)
    lab = label_navigation(traj)
    # Wait, Avoid, Navigate never overlap (stationary vs moving, cos > vs <=).
    assert not (m["Wait"] & m["Avoid"]).any()
    assert not (m["Wait"] & m["Navigate"]).any()
    assert not (m["Avoid"] & m["Navigate"]).any()
    assert not (m["Wait"] & m["Replan"]).any()
    # Where several fire, the label is the highest in Wait > Avoid > Replan > Navigate.
    for name, k in (("Wait", WAI), ("Avoid", AVO)):
        assert (lab[m[name]] == k).all()
    assert (lab[m["Replan"] & ~m["Avoid"] & ~m["Wait"]] == REP).all()
    assert (lab[m["Navigate"] & ~m["Replan"]] == NAV).all()
    assert (m["Replan"] & m["Navigate"]).any() and (m["Replan"] & m["Avoid"]).any()


def test_dead_robot_gets_no_label_and_forgets_history():
    # Robot dies at step 3 and comes back at step 5 moving the other way:
    # no Replan (history forgotten), fallback Navigate again.
    vel = np.concatenate([const_vel([1, 0], 3), const_vel([-1, 0], 5)])
    alive = np.array([[True]] * 3 + [[False]] * 2 + [[True]] * 3)
    traj = nav_traj(vel, [[0, 0]], [[100, 0]], alive)
    lab = label_navigation(traj)[:, 0]
    np.testing.assert_array_equal(lab, [NAV, NAV, NAV, NO_LABEL, NO_LABEL, NAV, NAV, NAV])
    np.testing.assert_array_equal(online_nav(traj)[:, 0], lab)


def test_params_validate():
    with pytest.raises(ValueError):
        NavigationParams(horizon=1)
    with pytest.raises(ValueError):
        NavigationParams(replan_angle_deg=180.0)
    # Thresholds are fields: a stricter cosine turns Navigate into the fallback.
    v = [np.cos(np.pi / 6), np.sin(np.pi / 6)]
    traj = nav_traj(const_vel(v, 3), [[0, 0]], [[100, 0]])
    assert not navigation_rule_masks(traj, NavigationParams(cos_target=0.9))["Navigate"].any()


def random_nav_traj(rng: np.random.Generator, T: int, n: int, deaths: bool = False) -> NavigationTrajectory:
    """Robots in a small area with piecewise velocities: slow spells, turns, crowding."""
    vel = np.zeros((T, n, 2))
    for i in range(n):
        t = 0
        while t < T:
            span = int(rng.integers(2, 12))
            kind = rng.random()
            if kind < 0.25:
                v = rng.normal(0, 0.03, 2)  # stationary
            else:
                ang = rng.uniform(-np.pi, np.pi)
                v = rng.uniform(0.3, 1.5) * np.array([np.cos(ang), np.sin(ang)])
            vel[t : t + span, i] = v + rng.normal(0, 0.05, (min(span, T - t), 2))
            t += span
    start = rng.uniform(-3, 3, (n, 2))
    goal = rng.uniform(-4, 4, (n, 2))
    alive = None
    if deaths:
        alive = np.ones((T, n), dtype=bool)
        for i in range(n):
            if rng.random() < 0.5:
                a = int(rng.integers(0, T - 5))
                alive[a : a + int(rng.integers(1, 6)), i] = False
    return NavigationTrajectory(integrate(start, vel), vel, goal, alive)


@pytest.mark.parametrize("deaths", [False, True])
def test_navigation_online_equals_batch(deaths):
    rng = np.random.default_rng(7)
    traj = random_nav_traj(rng, T=400, n=8, deaths=deaths)
    batch = label_navigation(traj)
    assert set(np.unique(batch)) >= {NAV, AVO, WAI, REP}
    np.testing.assert_array_equal(online_nav(traj), batch)
    # Without an alive argument (all alive) the online path agrees too.
    if not deaths:
        lab = NavigationLabeller(traj.n_agents)
        out = np.stack([lab.step(traj.pos[t], traj.vel[t], traj.goal[t]) for t in range(traj.n_steps)])
        np.testing.assert_array_equal(out, batch)


def test_online_reset_forgets_episode():
    traj = nav_traj(np.concatenate([const_vel([1, 0], 3), const_vel([0, 0], 5)]), [[0, 0]], [[100, 0]])
    lab = NavigationLabeller(1)
    for t in range(traj.n_steps):
        last = lab.step(traj.pos[t], traj.vel[t], traj.goal[t])
    assert last[0] == WAI
    lab.reset()
    # Stationary again, but only 1 step since reset: fallback Navigate.
    assert lab.step(traj.pos[-1], traj.vel[-1], traj.goal[-1])[0] == NAV


def test_online_step_does_not_alias_its_output():
    lab = NavigationLabeller(2)
    pos = np.array([[0.0, 0.0], [5.0, 0.0]])
    out = lab.step(pos, np.array([[1.0, 0], [1, 0]]), np.array([[10.0, 0], [10, 0]]))
    out[:] = 99
    again = lab.step(pos, np.array([[1.0, 0], [1, 0]]), np.array([[10.0, 0], [10, 0]]))
    assert (again == NAV).all()


# ---------------------------------------------------------------------------
# Navigation auto-check
# ---------------------------------------------------------------------------


def test_auto_check_navigation_passes_consistent_labels_and_catches_wrong_ones():
    rng = np.random.default_rng(11)
    traj = random_nav_traj(rng, T=400, n=8)
    labels = label_navigation(traj)
    good = auto_check_navigation(traj, labels)
    assert good.n_checked > 0.9 * labels.size
    # Rule labels (not the fallback) re-tested independently pass almost always.
    for name in ("Wait", "Replan"):
        assert good.per_intent[name] > 0.95, good
    assert good.pass_rate > 0.75
    # Shuffle the labels: the check must notice.
    bad = auto_check_navigation(traj, rng.permutation(labels.ravel()).reshape(labels.shape))
    assert bad.pass_rate < good.pass_rate - 0.2


def test_auto_check_navigation_hand_cases():
    # Straight to the goal: Navigate passes; calling it Wait or Replan fails.
    traj = nav_traj(const_vel([1, 0], 8), [[0, 0]], [[100, 0]])
    assert auto_check_navigation(traj, np.full((8, 1), NAV)).pass_rate == 1.0
    assert auto_check_navigation(traj, np.full((8, 1), WAI)).pass_rate == 0.0
    assert auto_check_navigation(traj, np.full((8, 1), REP)).pass_rate == 0.0
    # Moving away from the goal and labelled Navigate fails.
    away = nav_traj(const_vel([-1, 0], 8), [[0, 0]], [[100, 0]])
    assert auto_check_navigation(away, np.full((8, 1), NAV)).pass_rate == 0.0
    # Avoid: passes beside a robot, fails when alone.
    vel = np.zeros((6, 2, 2))
    vel[:, 0] = [0, 1]
    lab = np.full((6, 2), AVO)
    lab[:, 1] = NO_LABEL
    close = nav_traj(vel, [[0, 0], [1.5, 0]], [[100, 0], [0, 0]])
    far = nav_traj(vel, [[0, 0], [9, 0]], [[100, 0], [0, 0]])
    assert auto_check_navigation(close, lab).pass_rate == 1.0
    assert auto_check_navigation(far, lab).pass_rate == 0.0


# ---------------------------------------------------------------------------
# Collection rules
# ---------------------------------------------------------------------------


def one_step_collection(pos, vel, grip, res_pos, delivered=None, heading=None, alive=None):
    pos = np.asarray(pos, float)[None]
    res_pos = np.asarray(res_pos, float)
    R = len(res_pos)
    delivered = np.zeros((1, R), bool) if delivered is None else np.asarray(delivered, bool)[None]
    return CollectionTrajectory(
        pos=pos,
        vel=np.asarray(vel, float)[None],
        heading=None if heading is None else np.asarray(heading, float)[None],
        grip=np.asarray(grip)[None],
        res_pos=res_pos,
        delivered=delivered,
        depot=np.zeros(2),
        alive=None if alive is None else np.asarray(alive, bool)[None],
    )


def test_collect_when_heading_to_a_resource_explore_otherwise():
    res = [[10, 0], [0, 10]]
    t = one_step_collection([[0, 0], [0, 0], [0, 0]], [[1, 0], [-1, 0], [0.5, 0.5]], [-1, -1, -1], res)
    # Robot 0 heads to resource 0; robot 1 to nothing; robot 2 is at 45
    # degrees between both (cos 0.707): nothing.
    np.testing.assert_array_equal(label_collection(t)[0], [COL, EXP, EXP])
    np.testing.assert_array_equal(collection_targets(t)[0], [0, -1, -1])


def test_collect_picks_nearest_aligned_resource_and_ignores_delivered():
    res = [[10, 0], [5, 0.1], [20, 0]]
    t = one_step_collection([[0, 0]], [[1, 0]], [-1], res)
    assert collection_targets(t)[0, 0] == 1
    t = one_step_collection([[0, 0]], [[1, 0]], [-1], res, delivered=[False, True, False])
    assert collection_targets(t)[0, 0] == 0
    t = one_step_collection([[0, 0]], [[1, 0]], [-1], res, delivered=[True, True, True])
    assert label_collection(t)[0, 0] == EXP


def test_slow_robot_uses_body_heading_and_reach():
    res = [[0, 10], [3, 0.2]]
    # Stopped, facing +y (yaw pi/2): heads to resource 0.
    t = one_step_collection([[0, 0]], [[0, 0]], [-1], res, heading=[np.pi / 2])
    assert label_collection(t)[0, 0] == COL and collection_targets(t)[0, 0] == 0
    # Stopped with no heading given: no direction, Explore.
    t = one_step_collection([[0, 0]], [[0, 0]], [-1], res)
    assert label_collection(t)[0, 0] == EXP
    # At a resource (within reach) facing away: Collect (gripping it).
    t = one_step_collection([[3, 0]], [[0, 0]], [-1], res, heading=[np.pi])
    assert label_collection(t)[0, 0] == COL and collection_targets(t)[0, 0] == 1


def test_transport_when_carrying_an_undelivered_resource():
    res = [[1, 0], [5, 5]]
    t = one_step_collection([[1, 0]], [[-1, 0]], [0], res)
    assert label_collection(t)[0, 0] == TRA
    # Carrying moves away from the depot or turns in place: still Transport.
    t = one_step_collection([[1, 0]], [[0, 0]], [0], res, heading=[0.0])
    assert label_collection(t)[0, 0] == TRA
    # A grip on a delivered resource is not carrying.
    t = one_step_collection([[1, 0]], [[0, 1]], [0], res, delivered=[True, False])
    assert label_collection(t)[0, 0] == EXP


def test_cooperate_needs_same_target_and_d_coop():
    res = [[10, 0], [10, 10]]
    # Both head to resource 0, 2 m apart: Cooperate.
    t = one_step_collection([[0, 0], [0, 2]], [[1, 0], [1, -0.2]], [-1, -1], res)
    np.testing.assert_array_equal(label_collection(t)[0], [COO, COO])
    # Same, 4 m apart: Collect each.
    t = one_step_collection([[0, 0], [0, -4]], [[1, 0], [1, 0.4]], [-1, -1], res)
    np.testing.assert_array_equal(label_collection(t)[0], [COL, COL])
    # 1 m apart, different resources: Collect each.
    t = one_step_collection([[0, 0], [0, 1]], [[1, 0], [1, 1]], [-1, -1], res)
    np.testing.assert_array_equal(collection_targets(t)[0], [0, 1])
    np.testing.assert_array_equal(label_collection(t)[0], [COL, COL])


def test_precedence_cooperate_over_transport_over_collect():
    res = [[1, 0], [10, 10]]
    # Robot 0 carries resource 0; robot 1, 2 m away, heads to it; robot 2
    # carries resource 1 alone; robot 3 heads to resource 1, 5 m from robot 2.
    t = one_step_collection(
        [[1, 0], [3, 0], [10, 10], [10, 4.5]],
        [[0, 0], [-1, 0], [0, 0], [0, 1]],
        [0, -1, 1, -1],
        res,
        heading=[0, 0, 0, 0],
    )
    np.testing.assert_array_equal(label_collection(t)[0], [COO, COO, TRA, COL])
    # Both carrying the same resource: Cooperate (over Transport).
    t = one_step_collection([[1, 0], [1.5, 0]], [[0, 0], [0, 0]], [0, 0], res)
    np.testing.assert_array_equal(label_collection(t)[0], [COO, COO])


def test_collection_dead_robots():
    res = [[10, 0]]
    t = one_step_collection([[0, 0], [0, 1]], [[1, 0], [1, 0]], [-1, -1], res, alive=[True, False])
    # The dead robot gets no label and is no partner.
    np.testing.assert_array_equal(label_collection(t)[0], [COL, NO_LABEL])


def random_collection_traj(rng: np.random.Generator, T: int, n: int, R: int) -> CollectionTrajectory:
    """Robots that pick a resource, drive to it, carry it to the depot, or wander."""
    depot = np.zeros(2)
    res0 = rng.uniform(-6, 6, (R, 2))
    pos = np.zeros((T, n, 2))
    vel = np.zeros((T, n, 2))
    heading = np.zeros((T, n))
    grip = -np.ones((T, n), dtype=np.int64)
    res_pos = np.repeat(res0[None], T, axis=0)
    delivered = np.zeros((T, R), dtype=bool)
    p = rng.uniform(-6, 6, (n, 2))
    yaw = rng.uniform(-np.pi, np.pi, n)
    goal = rng.integers(-1, R, n)  # -1 wander
    carry = -np.ones(n, dtype=np.int64)
    cur_res = res0.copy()
    done = np.zeros(R, dtype=bool)
    wander = rng.normal(0, 1, (n, 2))
    for t in range(T):
        pos[t] = p
        v = np.zeros((n, 2))
        for i in range(n):
            if carry[i] >= 0:
                target = depot
            elif goal[i] >= 0 and not done[goal[i]]:
                target = cur_res[goal[i]]
            else:
                target = None
            if target is None:
                if rng.random() < 0.1:
                    wander[i] = rng.normal(0, 1, 2)
                v[i] = wander[i]
            else:
                d = target - p[i]
                dist = np.linalg.norm(d)
                v[i] = d / max(dist, 1e-9) * min(1.0, dist / DT)
                if carry[i] < 0 and dist < 0.3:
                    carry[i] = goal[i]
                elif carry[i] >= 0 and dist < 0.3:
                    done[carry[i]] = True
                    carry[i] = -1
                    goal[i] = rng.integers(-1, R)
        vel[t] = v
        speed = np.linalg.norm(v, axis=1)
        yaw = np.where(speed > 1e-6, np.arctan2(v[:, 1], v[:, 0]), yaw)
        heading[t] = yaw
        grip[t] = carry
        for i in range(n):
            if carry[i] >= 0:
                cur_res[carry[i]] = p[i]
        res_pos[t] = cur_res
        delivered[t] = done
        p = p + v * DT
    return CollectionTrajectory(pos, vel, heading, grip, res_pos, delivered, depot)


def test_collection_online_equals_batch_and_sees_every_intent():
    rng = np.random.default_rng(5)
    traj = random_collection_traj(rng, T=200, n=8, R=4)
    batch = label_collection(traj)
    assert set(np.unique(batch)) == {COL, TRA, COO, EXP}
    lab = CollectionLabeller(traj.n_agents)
    lab.reset()
    online = np.stack(
        [
            lab.step(traj.pos[t], traj.vel[t], traj.heading[t], traj.grip[t], traj.res_pos[t], traj.delivered[t])
            for t in range(traj.n_steps)
        ]
    )
    np.testing.assert_array_equal(online, batch)


def test_auto_check_collection():
    rng = np.random.default_rng(6)
    traj = random_collection_traj(rng, T=200, n=8, R=4)
    labels = label_collection(traj)
    good = auto_check_collection(traj, labels)
    assert good.pass_rate > 0.85, good
    assert good.per_intent["Transport"] > 0.9
    bad = auto_check_collection(traj, rng.permutation(labels.ravel()).reshape(labels.shape))
    assert bad.pass_rate < good.pass_rate - 0.3


def test_auto_check_collection_hand_cases():
    res = [[10, 0]]
    T = 5
    pos = integrate(np.array([[0.0, 0.0]]), const_vel([1, 0], T))
    traj = CollectionTrajectory(
        pos, const_vel([1, 0], T), None, -np.ones((T, 1), int), res, np.zeros((T, 1), bool)
    )
    assert auto_check_collection(traj, np.full((T, 1), COL)).pass_rate == 1.0
    assert auto_check_collection(traj, np.full((T, 1), EXP)).pass_rate == 0.0
    assert auto_check_collection(traj, np.full((T, 1), TRA)).pass_rate == 0.0
    assert auto_check_collection(traj, np.full((T, 1), COO)).pass_rate == 0.0  # alone


def test_trajectory_shape_errors():
    with pytest.raises(ValueError):
        NavigationTrajectory(np.zeros((3, 2, 2)), np.zeros((3, 2, 3)), np.zeros((2, 2)))
    with pytest.raises(ValueError):
        CollectionTrajectory(
            np.zeros((3, 2, 2)), np.zeros((3, 2, 2)), None, np.full((3, 2), 5), np.zeros((2, 2)), np.zeros((3, 2))
        )
