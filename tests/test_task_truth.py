"""The task tells the truth: situations built in the simulator, scored against what happened.

Each situation places bodies (the cup with its liquid, loose particles, the glass) and
steps MuJoCo, then compares the env's fractions, success, termination and reward with an
independent count made here from the particle positions. ``bench/mutants.py`` breaks the
task's logic on purpose and checks that these tests turn red.
"""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs  # noqa: F401  (registers the envs)
from envs import scene as sc
from envs.expert import PourExpert

ZERO = np.zeros(7, dtype=np.float32)


def make(env_id: str = "ViperXPour-v0", **kw):
    env = gym.make(env_id, **kw)
    return env, env.unwrapped


def quat_tilt(angle: float, axis=(1.0, 0.0, 0.0)) -> np.ndarray:
    ax = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.array([np.cos(angle / 2), *(np.sin(angle / 2) * ax)])


def rot(quat: np.ndarray) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, quat)
    return out.reshape(3, 3)


def place_cup(u, pos, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
    """Put the cup at ``pos``/``quat`` with its settled liquid inside it, all at rest."""
    d = u.data
    quat = np.asarray(quat, float)
    d.qpos[u.cup_qpos : u.cup_qpos + 7] = [*pos, *quat]
    d.qvel[:] = 0.0
    pts = u.liquid.points @ rot(quat).T + np.asarray(pos)
    for adr, p in zip(u.particle_qpos, pts):
        d.qpos[adr : adr + 3] = p
    mujoco.mj_forward(u.model, d)


def place_particles(u, points) -> None:
    d = u.data
    for adr, p in zip(u.particle_qpos, points):
        d.qpos[adr : adr + 3] = p
    mujoco.mj_forward(u.model, d)


def count(u) -> dict[str, float]:
    """Fractions counted here, independently of envs.liquid: the cup's volume first."""
    d = u.data
    n = u.n_particles
    cup_p, cup_r = d.xpos[u.cup_id], d.xmat[u.cup_id].reshape(3, 3)
    gl_p, gl_r = d.xpos[u.glass_id], d.xmat[u.glass_id].reshape(3, 3)
    rim_z = gl_p[2] + gl_r[2, 2] * sc.GLASS_HEIGHT
    in_cup = in_glass = spilled = 0
    for b in u.particle_ids:
        p = d.xpos[b]
        lc = cup_r.T @ (p - cup_p)
        lg = gl_r.T @ (p - gl_p)
        if np.hypot(lc[0], lc[1]) < sc.CUP_INNER_RADIUS and 0 < lc[2] < sc.CUP_HEIGHT + u.particle_radius:
            in_cup += 1
        elif np.hypot(lg[0], lg[1]) < sc.GLASS_INNER_RADIUS and 0 < lg[2] < sc.GLASS_HEIGHT:
            in_glass += 1
        elif p[2] < rim_z:
            spilled += 1
    return {"cup": in_cup / n, "glass": in_glass / n, "outside": (n - in_cup - in_glass) / n,
            "spilled": spilled / n}


def glass_fill(u, n: int) -> list[np.ndarray]:
    """``n`` non-overlapping particle centres inside the glass (a square grid, in layers)."""
    g = u.data.xpos[u.glass_id].copy()
    r = u.particle_radius
    h = 2 * r + 0.001
    reach = sc.GLASS_INNER_RADIUS - r - 0.001
    xy = [(x, y) for x in np.arange(-reach, reach + 1e-9, h) for y in np.arange(-reach, reach + 1e-9, h)
          if np.hypot(x, y) <= reach]
    out, z = [], sc.GLASS_BOTTOM + r + 0.001
    while len(out) < n:
        assert z + r < sc.GLASS_HEIGHT, "the glass cannot hold that many"
        out += [g + [x, y, z] for x, y in xy]
        z += h
    return out[:n]


def step_n(env, n: int, action=ZERO):
    out = []
    for _ in range(n):
        out.append(env.step(action))
    return out


def deepest_penetration(u) -> float:
    """The most negative distance of a cup-glass contact, m (0 when they do not overlap)."""
    d, m = u.data, u.model
    cup, glass = u.cup_id, u.glass_id
    out = [0.0]
    for i in range(d.ncon):
        b = {int(m.geom_bodyid[d.contact.geom[i][0]]), int(m.geom_bodyid[d.contact.geom[i][1]])}
        if b == {cup, glass}:
            out.append(float(d.contact.dist[i]))
    return min(out)


# ------------------------------------------------------------- the loophole
@pytest.mark.parametrize("tilt", [0.0, 0.25])
def test_full_cup_set_in_the_glass_has_poured_nothing(tilt):
    env, u = make()
    env.reset(seed=3)
    g = u.data.xpos[u.glass_id].copy()
    # Upright on the glass floor, or leaning against its wall: the bottom against the +y side
    # of the glass, the top tipped towards -y (a rotation about +x) onto the rim.
    lift = sc.CUP_RADIUS * np.sin(tilt)  # the low edge of the tipped bottom stays above the floor
    pos = g + np.array([0.0, 0.016 if tilt else 0.0, sc.GLASS_BOTTOM + lift + 0.0015])
    place_cup(u, pos, quat_tilt(tilt))
    assert deepest_penetration(u) > -1e-3  # placed, not jammed into the glass
    info = None
    successes, in_glass_terms = [], []
    for obs, r, term, trunc, info in step_n(env, 30):
        successes.append(info["is_success"])
        in_glass_terms.append(info["reward_terms"]["in_glass"] + info["reward_terms"]["pour"])
        assert info["cup_in_glass"]
        assert info["reward_terms"]["cup_in_glass"] == pytest.approx(-0.5)
    c = count(u)
    assert not any(successes)
    if tilt == 0.0:
        # Upright, the liquid stays in the cup: nothing is in the glass, no pour reward.
        assert c["cup"] == 1.0 and info["fraction_in_glass"] == 0.0
        assert max(in_glass_terms) == 0.0
    assert info["fraction_in_glass"] == pytest.approx(c["glass"])
    assert info["fraction_in_container"] == pytest.approx(c["cup"])
    env.close()


def test_cup_emptied_with_its_mouth_in_the_glass_is_no_success():
    """The 54 mm cup fits mouth-first into the 90 mm glass: liquid poured from inside it is in
    the glass, but the cup is in the glass, so there is no success at any step."""
    env, u = make()
    env.reset(seed=3)
    g = u.data.xpos[u.glass_id].copy()
    q = quat_tilt(2.4)  # nearly upside down, mouth towards -y and down
    axis = rot(q)[:, 2]
    mouth = g + np.array([0.0, 0.0, sc.GLASS_BOTTOM + 0.035])
    place_cup(u, mouth - axis * sc.CUP_HEIGHT, q)
    assert u.cup_in_glass()
    infos = [s[4] for s in step_n(env, 40)]
    assert max(i["fraction_in_glass"] for i in infos) > 0.3  # the liquid really went into the glass
    assert not any(i["is_success"] for i in infos)
    assert all(i["cup_in_glass"] for i in infos)
    env.close()


def test_unstable_step_is_no_success(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warning to ./MUJOCO_LOG.TXT
    env, u = make(n_particles=50)
    env.reset(seed=5)
    place_cup(u, np.array([0.15, -0.45, 0.0]))
    place_particles(u, glass_fill(u, 50))
    _, _, _, _, info = env.step(ZERO)
    assert info["is_success"]  # everything in the glass, the cup away
    u.data.qvel[:] = 1e12  # blows up the next step
    _, _, term, trunc, info = env.step(ZERO)
    assert trunc and info["unstable"] and not info["is_success"]
    env.close()


def test_cup_dropped_over_the_glass_is_no_pour():
    env, u = make()
    env.reset(seed=4)
    g = u.data.xpos[u.glass_id].copy()
    place_cup(u, g + np.array([0.0, 0.0, sc.GLASS_HEIGHT + 0.05]))
    infos = [s[4] for s in step_n(env, 40)]
    c = count(u)
    # The cup fell into the glass (it fits: 54 mm in 90 mm) and holds its liquid.
    assert infos[-1]["cup_in_glass"]
    assert not any(i["is_success"] for i in infos)
    assert infos[-1]["fraction_in_glass"] == pytest.approx(c["glass"])
    assert c["glass"] <= 0.1  # at most a few drops jumped out of the cup into the glass
    env.close()


def test_moving_the_full_cup_over_the_glass_pays_no_pour_terms():
    env, u = make(start_grasped_prob=1.0)
    obs, info = env.reset(seed=6)
    expert = PourExpert()
    state, start = None, True
    # Run the expert until the cup is over the glass, before it tilts.
    for _ in range(300):
        action, state = expert.predict(obs, state, episode_start=start)
        start = False
        obs, r, term, trunc, info = env.step(action)
        t = info["reward_terms"]
        if state[0].phase in ("approach", "grasp", "lift", "carry"):
            assert t["in_glass"] == 0.0 and t["pour"] == 0.0 and info["fraction_in_glass"] == 0.0
        if state[0].phase == "tilt":
            break
    assert info["reward_terms"]["over"] > 0.1  # it did get over the glass
    env.close()


# ----------------------------------------------------- particles outside
def test_particles_on_the_rim_on_the_table_and_in_flight_are_outside():
    env, u = make(n_particles=50)
    env.reset(seed=2)
    d = u.data
    g = d.xpos[u.glass_id].copy()
    r = u.particle_radius
    mid = sc.GLASS_RADIUS - sc.GLASS_WALL / 2
    rim = [g + [mid * np.cos(a), mid * np.sin(a), sc.GLASS_HEIGHT + r] for a in (0.0, 2.0, 4.0)]
    table = [np.array([0.05 + 0.03 * k, -0.45, r + 0.0005]) for k in range(3)]
    flight = [g + [0.0, 0.0, sc.GLASS_HEIGHT + 0.15 + 0.02 * k] for k in range(4)]
    inside = glass_fill(u, 40)
    pts = rim + table + flight + inside
    assert len(pts) == 50
    place_particles(u, pts)
    fr = u._fractions()
    assert fr.in_glass == pytest.approx(40 / 50)
    assert fr.outside == pytest.approx(10 / 50)
    # Rim and flight particles are above the rim: outside but not (yet) spilled.
    assert fr.spilled == pytest.approx(3 / 50)
    obs, r_, term, trunc, info = env.step(ZERO)
    # 80 % in the glass but 20 % outside: no success at this step.
    assert not info["is_success"]
    assert info["spilled_ml"] == pytest.approx(info["fraction_outside"] * 100.0)
    env.close()


def test_success_needs_both_amounts_and_holds_at_any_step():
    env, u = make(n_particles=50)
    env.reset(seed=5)
    d = u.data
    g = d.xpos[u.glass_id].copy()
    r = u.particle_radius
    # Move the (empty) cup well away from the glass, then fill the glass by hand.
    place_cup(u, np.array([0.15, -0.45, 0.0]))
    inside = glass_fill(u, 50)

    def situation(n_glass: int, n_table: int):
        table = [np.array([0.0 + 0.02 * k, -0.5, r + 0.0005]) for k in range(n_table)]
        far = list(u.liquid.points[: 50 - n_glass - n_table] + [0.15, -0.45, 0.0])  # in the cup
        place_particles(u, inside[:n_glass] + table + far)
        u._fr = u._fractions()
        return env.step(ZERO)

    _, _, term, _, info = situation(42, 8)  # 84 % in the glass, 16 % on the table
    assert info["fraction_in_glass"] >= 0.8 and info["fraction_outside"] > 0.1
    assert not info["is_success"]
    assert term and info["termination"] == "spill"
    _, _, term, _, info = situation(45, 5)  # 90 % in, 10 % out: success
    assert info["fraction_in_glass"] == pytest.approx(0.9) and info["fraction_outside"] == pytest.approx(0.1)
    assert info["is_success"] and not term
    _, _, term, _, info = situation(39, 0)  # 78 % in the glass, the rest in the cup
    assert not info["is_success"] and not term
    env.close()


# ------------------------------------------------------------ termination
def test_each_termination_rule():
    env, u = make()
    env.reset(seed=1)
    r = u.particle_radius
    # Spill: six particles (12 %) on the table.
    pts = list(u.liquid.points @ np.eye(3) + u.data.xpos[u.cup_id])
    for k in range(6):
        pts[k] = np.array([0.0 + 0.03 * k, -0.5, r + 0.0005])
    place_particles(u, pts)
    _, _, term, trunc, info = env.step(ZERO)
    assert term and not trunc and info["termination"] == "spill"

    env.reset(seed=1)
    d = u.data
    g = d.qpos[u.glass_qpos : u.glass_qpos + 3].copy()
    d.qpos[u.glass_qpos : u.glass_qpos + 7] = [*(g + [0, 0, 0.06]), *quat_tilt(1.2, (0, 1, 0))]
    mujoco.mj_forward(u.model, d)
    _, _, term, _, info = env.step(ZERO)
    assert term and info["termination"] == "glass_tipped"

    env.reset(seed=1)
    place_cup(u, np.array([0.2, -0.9, -0.3]))  # off the table's edge, below it
    _, _, term, _, info = env.step(ZERO)
    assert term and info["termination"] == "cup_fell"

    env.reset(seed=1)
    for _ in range(5):
        _, _, term, trunc, info = env.step(ZERO)
        assert not term and info["termination"] is None
    env.close()


def test_time_limit_truncates():
    env, u = make()
    env.reset(seed=0)
    n, trunc = 0, False
    while not trunc:
        _, _, term, trunc, _ = env.step(ZERO)
        assert not term
        n += 1
    assert n == envs.MAX_EPISODE_STEPS
    env.close()


# ----------------------------------------------------------------- reward
def _rim_low_z(u) -> float:
    """The lowest point of the cup's bottom rim (radius CUP_RADIUS about its origin), m."""
    d = u.data
    a = np.linspace(0, 2 * np.pi, 3600, endpoint=False)
    rim = np.stack([sc.CUP_RADIUS * np.cos(a), sc.CUP_RADIUS * np.sin(a), 0 * a], axis=1)
    return float((d.xpos[u.cup_id] + rim @ d.xmat[u.cup_id].reshape(3, 3).T)[:, 2].min())


def test_cup_clearance_is_zero_on_its_edge_and_the_lift_when_upright():
    # A cup tipped 30 deg onto its bottom edge raises its centre of mass but is not off the
    # table; the same cup upright 3 cm up is 3 cm clear.
    env, u = make(reward_shaping="lift_first")
    env.reset(seed=2)
    floor = float(u.data.xpos[u.cup_id][2])
    x, y = u.data.xpos[u.cup_id][:2].copy()
    com0 = float(u.data.xipos[u.cup_id][2])
    th = np.radians(30)
    place_cup(u, [x, y, floor + sc.CUP_RADIUS * np.sin(th)], quat_tilt(th))
    assert _rim_low_z(u) == pytest.approx(floor, abs=2e-4)
    assert u.cup_clearance() == pytest.approx(0.0, abs=2e-4)
    assert u.data.xipos[u.cup_id][2] - com0 > 0.005  # what a centre-of-mass rise would have paid
    place_cup(u, [x, y, floor + 0.03])
    assert u.cup_clearance() == pytest.approx(0.03, abs=1e-9)
    env.close()


def _terms_by_hand(u, prev: dict[str, float], grasped: bool, shaping: str = "linear",
                   floor: float = 0.0) -> dict[str, float]:
    """The docstring's reward formula, evaluated here from MuJoCo's data."""
    d = u.data
    cup_p, cup_r = d.xpos[u.cup_id], d.xmat[u.cup_id].reshape(3, 3)
    grasp = cup_p + cup_r[:, 2] * 0.05
    reach = 1 - np.tanh(10 * np.linalg.norm(grasp - d.site_xpos[u.pinch_id]))
    g = float(grasped)
    rise = d.xipos[u.cup_id][2] - u._cup_rest_z
    lift = g * np.clip(rise / 0.12, 0, 1)
    if shaping == "lift_first":  # the clearance: the lowest of 3600 points on the bottom rim
        rise = _rim_low_z(u) - floor  # floor: where the test found the cup's bottom at rest
        lift = g * np.sqrt(np.clip(rise / 0.12, 0, 1))
    mouth = cup_p + cup_r[:, 2] * sc.CUP_HEIGHT
    gmouth = d.xpos[u.glass_id] + d.xmat[u.glass_id].reshape(3, 3)[:, 2] * sc.GLASS_HEIGHT
    dxy = np.linalg.norm(mouth[:2] - gmouth[:2])
    over = lift * (1 - np.tanh(10 * dxy))
    tilt = g * float(dxy < sc.GLASS_INNER_RADIUS) * min(np.arccos(np.clip(cup_r[2, 2], -1, 1)) / 2.0, 1.0)
    c = count(u)
    spilled = c["spilled"]
    grasped_term = g if shaping == "linear" else g * (0.5 + 0.5 * np.clip(rise / 0.02, 0, 1))
    return {
        "reach": 0.1 * reach, "grasped": 0.2 * grasped_term, "lift": 0.3 * lift, "over": 0.3 * over,
        "tilt": 0.3 * tilt, "in_glass": 1.0 * c["glass"], "pour": 10 * (c["glass"] - prev["glass"]),
        "spill": -10 * (spilled - prev["spilled"]), "cup_in_glass": -0.5 * float(u.cup_in_glass()),
        "_glass": c["glass"], "_spilled": spilled,
    }


@pytest.mark.parametrize("shaping, start_grasped", [("linear", 1.0), ("lift_first", 0.0), ("lift_first", 1.0)])
def test_reward_terms_follow_the_documented_formula_during_a_pour(shaping, start_grasped):
    # "lift_first" from the table: the expert's grasp on the table, its lift through the
    # 2 cm where the grasp term reaches full pay, the carry and the pour are all checked.
    env, u = make(start_grasped_prob=start_grasped, reward_shaping=shaping)
    # The cup bottom's rest height, read from the same layout started on the table.
    table, tu = make()
    table.reset(seed=6)
    floor = float(tu.data.xpos[tu.cup_id][2])
    table.close()
    obs, info = env.reset(seed=6)
    expert = PourExpert()
    state, start = None, True
    prev = {"glass": 0.0, "spilled": 0.0}
    checked, poured, grasp_pay = 0, False, set()
    for _ in range(400):
        action, state = expert.predict(obs, state, episode_start=start)
        start = False
        obs, r, term, trunc, info = env.step(action)
        want = _terms_by_hand(u, prev, info["grasped"], shaping, floor)
        # The sampled rim is within 1e-8 m of the circle; a grasped start's floor is the table
        # top (z = 0), 0.1 mm above where a cup settles on it (lift changes 1.5e-4 per 0.1 mm).
        tol = 1e-9 if shaping == "linear" else 1e-6 if not start_grasped else 5e-4
        for k, v in info["reward_terms"].items():
            assert v == pytest.approx(want[k], abs=tol), (k, state[0].phase)
        assert r == pytest.approx(sum(v for k, v in want.items() if not k.startswith("_")), abs=3 * tol)
        assert r == pytest.approx(sum(info["reward_terms"].values()), abs=1e-12)
        poured |= info["reward_terms"]["pour"] > 0
        if info["grasped"]:
            grasp_pay.add(round(info["reward_terms"]["grasped"], 3))
        prev = {"glass": want["_glass"], "spilled": want["_spilled"]}
        checked += 1
        if term or trunc:
            break
    assert poured and checked > 200
    if shaping == "lift_first" and not start_grasped:  # both branches met: on the table (half), lifted (full)
        assert 0.1 in grasp_pay and 0.2 in grasp_pay and len(grasp_pay) > 2
    env.close()


def test_lift_first_pays_the_first_centimetre_more_than_a_hold_on_the_table():
    # The same physical states (the expert's grasp on the table, then about 1 cm and 12 cm of lift)
    # scored under both shapings: "lift_first" must make the first centimetre worth more than
    # it was, and make holding on the table worth less, while the full lift pays the same.
    rows = {}
    for shaping in ("linear", "lift_first"):
        env, u = make(reward_shaping=shaping)
        obs, _ = env.reset(seed=6)
        expert = PourExpert()
        state, start, seen = None, True, {}
        for _ in range(400):
            action, state = expert.predict(obs, state, episode_start=start)
            start = False
            obs, r, term, trunc, info = env.step(action)
            rise = u.data.xipos[u.cup_id][2] - u._cup_rest_z
            t = info["reward_terms"]
            paid = t["grasped"] + t["lift"]
            if info["grasped"] and abs(rise) < 0.002:
                seen.setdefault("table", paid)
            if info["grasped"] and 0.006 < rise < 0.018:  # the first step in it (the expert lifts fast)
                seen.setdefault("1cm", paid)
            if info["grasped"] and rise > 0.12:
                seen.setdefault("12cm", paid)
            if term or trunc or len(seen) == 3:
                break
        env.close()
        assert set(seen) == {"table", "1cm", "12cm"}, (shaping, seen)
        rows[shaping] = seen
    lin, new = rows["linear"], rows["lift_first"]
    assert new["table"] < 0.6 * lin["table"]
    assert new["1cm"] - new["table"] > 3 * (lin["1cm"] - lin["table"])
    assert new["12cm"] == pytest.approx(lin["12cm"], abs=1e-6) == pytest.approx(0.5, abs=1e-6)


def test_unknown_reward_shaping_is_refused():
    with pytest.raises(ValueError, match="reward_shaping"):
        make(reward_shaping="cubic")


def test_cup_in_glass_detects_touching_from_outside():
    env, u = make()
    env.reset(seed=3)
    g = u.data.xpos[u.glass_id].copy()
    # Standing beside the glass, touching its outside wall: in contact, not inside.
    place_cup(u, g + np.array([sc.GLASS_RADIUS + sc.CUP_RADIUS - 0.0005, 0.0, 0.0]))
    assert u.cup_in_glass()
    place_cup(u, g + np.array([sc.GLASS_RADIUS + sc.CUP_RADIUS + 0.02, 0.0, 0.0]))
    assert not u.cup_in_glass()
    env.close()


# ------------------------------------------------------------- millilitres
@pytest.mark.parametrize("n, ml", [(50, 100.0), (30, 60.0), (100, 80.0)])
def test_liquid_is_water_by_mass_and_settled_volume(n, ml):
    env, u = make(n_particles=n, liquid_ml=ml)
    obs, info = env.reset(seed=0)
    m = u.model
    mass = sum(m.body_mass[b] for b in u.particle_ids)
    assert mass == pytest.approx(ml * 1e-3, rel=1e-9)  # 1 g per ml
    assert info["liquid_ml"] == ml and info["cup_ml"] == pytest.approx(ml)
    # Settled in the cup (after the reset), the pile stands at the water's level +-15 %.
    d = u.data
    local = (d.xpos[u.particle_ids] - d.xpos[u.cup_id]) @ d.xmat[u.cup_id].reshape(3, 3)
    level = np.sort(local[:, 2] + u.particle_radius)
    per_layer = int(round(np.pi * sc.CUP_INNER_RADIUS**2 / (2 * u.particle_radius) ** 2))
    filled = np.pi * sc.CUP_INNER_RADIUS**2 * (level[-per_layer:].mean() - sc.CUP_BOTTOM) * 1e6
    assert filled == pytest.approx(ml, rel=0.15)
    env.close()


def test_default_resolution_and_capacity():
    env, u = make()
    assert u.n_particles >= 50 and u.liquid_ml == 100.0  # one particle is at most 2 %
    assert u.liquid_ml <= 0.8 * sc.CUP_INNER_VOLUME_ML
    env.close()
    with pytest.raises(ValueError, match="liquid_ml must be a number in 5..105"):
        envs.ViperXPourEnv(liquid_ml=120.0)
    with pytest.raises(ValueError, match="too big for the cup"):
        envs.ViperXPourEnv(n_particles=2, liquid_ml=100.0)


def test_particles_collide_with_each_other():
    env, u = make()
    m = u.model
    g = [m.geom(f"liquid_{i}").id for i in range(2)]
    # Two spheres of the liquid placed overlapping make a contact and push apart.
    assert (m.geom_contype[g[0]] & m.geom_conaffinity[g[1]]) or (m.geom_contype[g[1]] & m.geom_conaffinity[g[0]])
    env.reset(seed=0)
    pts = np.array([[0.0, -0.5, 0.3], [0.0, -0.5 + u.particle_radius, 0.3]])
    d = u.data
    for adr, p in zip(u.particle_qpos[:2], pts):
        d.qpos[adr : adr + 3] = p
    mujoco.mj_forward(m, d)
    mujoco.mj_step(m, d, nstep=5)
    a, b = d.xpos[u.particle_ids[0]], d.xpos[u.particle_ids[1]]
    assert np.linalg.norm(a - b) > 1.5 * u.particle_radius
    env.close()


def test_a_sleeping_cup_of_liquid_is_lifted_with_all_of_it():
    env, u = make()
    obs, info = env.reset(seed=4)
    for _ in range(20):
        env.step(ZERO)
    d = u.data
    assert d.ntree_awake < 3  # the cup, the glass and the liquid have gone to sleep
    expert = PourExpert()
    state, start = None, True
    for _ in range(300):
        action, state = expert.predict(obs, state, episode_start=start)
        start = False
        obs, r, term, trunc, info = env.step(action)
        if state[0].phase == "carry":
            break
    assert info["grasped"] and d.xpos[u.cup_id][2] > 0.1
    assert info["fraction_in_container"] == 1.0
    env.close()


def test_held_full_cup_does_not_creep_out_of_the_grasp():
    env, u = make(start_grasped_prob=1.0)
    env.reset(seed=3)
    d = u.data
    hold = np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float32)

    def in_hand():  # cup origin in the pinch frame, m
        return d.site_xmat[u.pinch_id].reshape(3, 3).T @ (d.xpos[u.cup_id] - d.site_xpos[u.pinch_id])

    step_n(env, 25, hold)
    start = in_hand()
    step_n(env, 250, hold)  # 10 s holding 100 ml of water still
    assert np.linalg.norm(in_hand() - start) < 1.2e-3
    assert u._fractions().in_container == 1.0
    env.close()
