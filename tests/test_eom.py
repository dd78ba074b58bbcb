"""The symbolic EOM against MuJoCo (independent truth) and its own invariants.

MuJoCo's ``mj_fullM`` (armature included) and ``qfrc_bias`` are the reference; joints outside
the chain sit at the EOM's frozen values with zero velocity, and only the chain's rows/columns
are compared, which makes the comparison exact (see dynamics/eom/check.py for the argument).
Norm: the largest absolute entry over all states (max-abs), in N·m or kg·m².
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

import assets
from dynamics import EOMError, derive_eom
from dynamics.eom.derive import VX300S_ARM_JOINTS

MODELS = Path(__file__).parent / "models"
SKEW = MODELS / "skew_chain.xml"
TOL = 1e-9
N_STATES = 1000


def _states(eom, count, seed, vmax=3.0):
    rng = np.random.default_rng(seed)
    lo = np.array([lk.range[0] if lk.range else -np.pi for lk in eom.chain.links])
    hi = np.array([lk.range[1] if lk.range else np.pi for lk in eom.chain.links])
    return rng.uniform(lo, hi, (count, eom.n)), rng.uniform(-vmax, vmax, (count, eom.n))


def _mujoco(m, eom, q, qd, fixed=None):
    """MuJoCo's chain block of M and chain rows of qfrc_bias (written here, independently);
    frozen joints at ``fixed`` (default: the values the EOM reports it used)."""
    d = mujoco.MjData(m)
    qpos = m.qpos0.copy()
    for name, value in (eom.chain.fixed if fixed is None else fixed).items():
        qpos[m.jnt_qposadr[m.joint(name).id]] = value
    qa = [m.jnt_qposadr[m.joint(j).id] for j in eom.joint_names]
    va = [m.jnt_dofadr[m.joint(j).id] for j in eom.joint_names]
    M = np.zeros((m.nv, m.nv))
    Ms, bs = [], []
    for qi, vi in zip(q, qd):
        d.qpos[:] = qpos
        d.qpos[qa] = qi
        d.qvel[:] = 0
        d.qvel[va] = vi
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        Ms.append(M[np.ix_(va, va)].copy())
        bs.append(d.qfrc_bias[va].copy())
    return np.array(Ms), np.array(bs)


@pytest.fixture(scope="session")
def cache_root(tmp_path_factory):
    return tmp_path_factory.mktemp("eom-cache")


@pytest.fixture(scope="session")
def arm(cache_root):
    return derive_eom(backend="compiled", cache_root=cache_root)


@pytest.fixture(scope="session")
def arm_np(cache_root, arm):
    return derive_eom(backend="numpy", cache_root=cache_root)


@pytest.fixture(scope="session")
def skew(cache_root):
    return derive_eom(SKEW, backend="compiled", cache_root=cache_root)


@pytest.fixture(scope="session")
def arm_ref(arm):
    q, qd = _states(arm, N_STATES, seed=1)
    M, b = _mujoco(assets.load_model("arm_torque"), arm, q, qd)
    return q, qd, M, b


def test_default_is_the_vx300s_arm(arm):
    assert arm.n == 6
    assert arm.joint_names == VX300S_ARM_JOINTS
    assert arm.backend == "compiled"
    # fingers frozen mid-range (their qpos0 of 0 lies outside [0.021, 0.057]), lumped into the gripper link
    assert arm.chain.fixed == pytest.approx({"left_finger": 0.039, "right_finger": -0.039}, abs=1e-12)
    assert set(arm.chain.links[-1].bodies) >= {"gripper_link", "left_finger_link", "right_finger_link"}
    np.testing.assert_allclose(arm.chain.gravity, [0, 0, -9.81])


@pytest.mark.parametrize("which", ["arm", "arm_np"])
def test_arm_matches_mujoco(which, request, arm_ref):
    eom = request.getfixturevalue(which)
    q, qd, M, b = arm_ref
    assert len(q) >= 1000 and np.abs(qd).max() > 2.9
    D, C, G = eom.dcg(q, qd)
    assert np.abs(D - M).max() <= TOL
    assert np.abs(np.einsum("nij,nj->ni", C, qd) + G - b).max() <= TOL
    assert np.abs(eom.bias(q, qd) - b).max() <= TOL
    assert np.abs(eom.D(q) - M).max() <= TOL
    assert np.abs(eom.G(q[:50]) - _mujoco(assets.load_model("arm_torque"), eom, q[:50], 0 * qd[:50])[1]).max() <= TOL


def test_armature_is_on_the_diagonal(arm, arm_ref):
    q, _, M, _ = arm_ref
    m = assets.load_model("arm_torque")
    armature = [m.dof_armature[m.joint(j).id] for j in arm.joint_names]
    assert max(armature) > 0.05  # the elbow's 0.072
    # MuJoCo without armature differs from ours by exactly the armature
    spec = mujoco.MjSpec.from_file(str(assets.model_path("arm_torque")))
    for j in spec.joints:
        j.armature = 0.0
    m0 = spec.compile()
    M0, _ = _mujoco(m0, arm, q[:20], 0 * q[:20])
    np.testing.assert_allclose(arm.D(q[:20]) - M0, np.broadcast_to(np.diag(armature), M0.shape), atol=TOL)


def test_other_finger_opening(cache_root):
    fixed = {"left_finger": 0.04, "right_finger": -0.04}
    eom = derive_eom(fixed=fixed, cache_root=cache_root)
    q, qd = _states(eom, 200, seed=2)
    M, b = _mujoco(assets.load_model("arm_torque"), eom, q, qd, fixed)
    assert np.abs(eom.D(q) - M).max() <= TOL
    assert np.abs(eom.bias(q, qd) - b).max() <= TOL
    # ... and it is a different EOM from the mid-range default
    assert np.abs(derive_eom(cache_root=cache_root).D(q) - M).max() > 1e-6


def test_second_chain_matches_mujoco(skew):
    # oblique axes, offset anchors, a joint ref of 0.4, two hinges on one body, tilted gravity
    assert skew.joint_names == ("j0", "j1", "j2", "j3")
    assert "b_bracket" in skew.chain.links[1].bodies and "tip" in skew.chain.links[3].bodies
    q, qd = _states(skew, N_STATES, seed=3)
    M, b = _mujoco(mujoco.MjModel.from_xml_path(str(SKEW)), skew, q, qd)
    D, C, G = skew.dcg(q, qd)
    assert np.abs(D - M).max() <= TOL
    assert np.abs(np.einsum("nij,nj->ni", C, qd) + G - b).max() <= TOL


def test_joint_subset_freezes_the_rest(cache_root):
    m = mujoco.MjModel.from_xml_path(str(SKEW))
    eom = derive_eom(SKEW, joints=["j3", "j1"], cache_root=cache_root)
    assert eom.joint_names == ("j1", "j3")  # sorted base to tip
    q, qd = _states(eom, 100, seed=4)
    M, b = _mujoco(m, eom, q, qd)
    assert np.abs(eom.D(q) - M).max() <= TOL
    assert np.abs(eom.bias(q, qd) - b).max() <= TOL


def test_mass_matrix_symmetric_positive_definite(arm, arm_ref):
    D = arm.D(arm_ref[0])
    assert np.array_equal(D, np.swapaxes(D, 1, 2))
    assert np.linalg.eigvalsh(D).min() > 0


@pytest.mark.parametrize("which", ["arm", "skew"])
def test_Ddot_minus_2C_is_skew(which, request):
    eom = request.getfixturevalue(which)
    q, qd = _states(eom, 200, seed=5)
    h = 1e-6
    Ddot = (eom.D(q + h * qd) - eom.D(q - h * qd)) / (2 * h)
    N = Ddot - 2 * eom.C(q, qd)
    assert np.abs(N + np.swapaxes(N, 1, 2)).max() < 1e-7
    assert np.abs(N).max() > 1e-2  # not trivially zero


@pytest.mark.parametrize("which,model", [("arm", assets.model_path("arm_torque")), ("skew", SKEW)])
def test_G_is_gradient_of_mujoco_potential(which, model, request):
    eom = request.getfixturevalue(which)
    m = mujoco.MjModel.from_xml_path(str(model))
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    d = mujoco.MjData(m)
    qa = [m.jnt_qposadr[m.joint(j).id] for j in eom.joint_names]

    def potential(q):
        d.qpos[:] = m.qpos0
        for name, value in eom.chain.fixed.items():
            d.qpos[m.jnt_qposadr[m.joint(name).id]] = value
        d.qpos[qa] = q
        mujoco.mj_forward(m, d)
        return d.energy[0]

    q, _ = _states(eom, 20, seed=6)
    h = 1e-6
    for qi in q:
        grad = [(potential(qi + h * e) - potential(qi - h * e)) / (2 * h) for e in np.eye(eom.n)]
        np.testing.assert_allclose(eom.G(qi), grad, atol=1e-6)


def test_single_and_batch_and_backends_agree(arm, arm_np):
    q, qd = _states(arm, 50, seed=7)
    qdd = np.random.default_rng(8).normal(size=q.shape)
    for eom in (arm, arm_np):
        for fn, args in (("D", (q,)), ("G", (q,)), ("C", (q, qd)), ("bias", (q, qd)),
                         ("inverse_dynamics", (q, qd, qdd)), ("forward_dynamics", (q, qd, qdd))):
            batch = getattr(eom, fn)(*args)
            single = np.array([getattr(eom, fn)(*(a[i] for a in args)) for i in range(len(q))])
            assert batch.dtype == np.float64 and batch.shape == single.shape
            assert batch.shape[1:] == ((6, 6) if fn in ("D", "C") else (6,))
            np.testing.assert_allclose(batch, single, rtol=0, atol=1e-12, err_msg=fn)
            other = getattr(arm_np if eom is arm else arm, fn)(*args)
            np.testing.assert_allclose(batch, other, rtol=1e-12, atol=1e-12, err_msg=fn)


@pytest.mark.parametrize("which", ["arm", "arm_np"])
def test_dbias_is_D_and_bias_in_one_call(which, request, arm_ref):
    eom = request.getfixturevalue(which)
    q, qd, M, b = arm_ref
    D, h = eom.dbias(q[:100], qd[:100])
    assert np.abs(D - M[:100]).max() <= TOL and np.abs(h - b[:100]).max() <= TOL
    D1, h1 = eom.dbias(q[3], qd[3])
    assert D1.shape == (6, 6) and h1.shape == (6,)
    np.testing.assert_allclose(D1, D[3], atol=1e-14)
    np.testing.assert_allclose(h1, h[3], atol=1e-14)


def test_threaded_batches_give_the_same_numbers(arm, arm_np):
    """A large batch split over threads returns exactly what one thread returns (lane-aligned
    chunks, the same kernels), for every function; the thread knob checks its argument."""
    q, qd = _states(arm, 9001, seed=11)  # > 2 x 2048 per thread, not a multiple of 4
    qdd = np.random.default_rng(12).normal(size=q.shape)
    calls = (("D", (q,)), ("G", (q,)), ("C", (q, qd)), ("bias", (q, qd)), ("dcg", (q, qd)),
             ("dbias", (q, qd)), ("inverse_dynamics", (q, qd, qdd)), ("forward_dynamics", (q, qd, qdd)))
    default = arm.threads
    assert default == (__import__("os").cpu_count() or 1)
    try:
        arm.set_threads(1)
        assert arm.threads == 1
        one = {fn: getattr(arm, fn)(*args) for fn, args in calls}
        for t in (2, 3):
            arm.set_threads(t)
            for fn, args in calls:
                got = getattr(arm, fn)(*args)
                for x, y in zip(got if isinstance(got, tuple) else (got,),
                                one[fn] if isinstance(one[fn], tuple) else (one[fn],)):
                    np.testing.assert_array_equal(x, y, err_msg=f"{fn}, {t} threads")
        np.testing.assert_allclose(arm.bias(q, qd), arm_np.bias(q, qd), rtol=1e-12, atol=1e-12)
        for bad in (0, -2, 1.5, "2"):
            with pytest.raises((ValueError, TypeError), match="threads"):
                arm.set_threads(bad)
        arm_np.set_threads(4)  # accepted; NumPy code runs on one thread
        assert arm_np.threads == 1
    finally:
        arm.set_threads(default)


def test_vector_sincos_far_from_zero(arm, arm_np):
    """The kernels' polynomial sin/cos (range reduction by k·π/2) against NumPy's libm-based
    backend at large angles, and the libm fallback lanes (|angle| > 1e5) mixed with normal ones."""
    rng = np.random.default_rng(5)
    base = rng.uniform(-1, 1, (16, 6))
    for scale in (1e2, 1e4, 9e4, 1e6, 1e9):
        q = base * scale
        q[::3] = base[::3]  # normal lanes next to far ones in the same vector
        for fn in ("D", "G"):
            np.testing.assert_allclose(getattr(arm, fn)(q), getattr(arm_np, fn)(q), rtol=1e-12,
                                       atol=1e-12, err_msg=f"{fn} at scale {scale}")
    assert np.isnan(arm.D(np.full(6, np.nan))).all()


def test_inputs_other_than_float_arrays(arm):
    q = [0.1, -0.5, 0.7, 0.0, 0.2, 0.0]
    np.testing.assert_array_equal(arm.D(q), arm.D(np.array(q)))
    qf = np.asfortranarray(np.tile(np.array(q), (4, 1)))[:, :]  # non-contiguous batch
    np.testing.assert_array_equal(arm.D(qf[::2]), arm.D(np.tile(q, (2, 1))))
    assert arm.D(np.zeros((0, 6))).shape == (0, 6, 6)


def test_forward_dynamics_matches_mujoco_welded_model(arm):
    # MuJoCo model with the finger joints removed (bodies welded at the same opening), no
    # passive forces or constraints: qacc = M⁻¹ (τ − qfrc_bias).
    from dynamics.identification.trials import trial_model

    m = trial_model(slide_positions=arm.chain.fixed)  # fingers welded where the EOM freezes them
    m.opt.disableflags |= (mujoco.mjtDisableBit.mjDSBL_CONSTRAINT | mujoco.mjtDisableBit.mjDSBL_DAMPER
                           | mujoco.mjtDisableBit.mjDSBL_SPRING)
    assert m.nv == 6
    d = mujoco.MjData(m)
    q, qd = _states(arm, 100, seed=9)
    tau = np.random.default_rng(10).uniform(-10, 10, q.shape)
    qacc = []
    for qi, vi, ti in zip(q, qd, tau):
        d.qpos[:], d.qvel[:], d.qfrc_applied[:] = qi, vi, ti
        mujoco.mj_forward(m, d)
        qacc.append(d.qacc.copy())
    qacc = np.array(qacc)
    np.testing.assert_allclose(arm.forward_dynamics(q, qd, tau), qacc, rtol=1e-9, atol=1e-7)
    np.testing.assert_allclose(arm.inverse_dynamics(q, qd, qacc), tau, atol=1e-8)


# ---------------------------------------------------------------- bad input: clear errors
@pytest.mark.parametrize(
    "model,joints,match",
    [
        (MODELS / "bad_ball.xml", None, r"ball joint 'ball' lies inside the chain"),
        (MODELS / "bad_branch.xml", None, r"different branches"),
        (MODELS / "bad_slide.xml", None, r"slide joint 'rail' lies inside the hinge chain"),
        (SKEW, ["j0", "nope"], r"no joint named 'nope'; joints: floater_free, j0"),
        (SKEW, ["slider"], r"joint 'slider' is a slide joint"),
        (SKEW, "j0", r"list of joint names"),
        (SKEW, [], r"joints is empty"),
        (MODELS / "missing.xml", None, r"MJCF file not found: .*missing.xml"),
    ],
)
def test_unsupported_models_are_refused(model, joints, match, cache_root):
    with pytest.raises(EOMError, match=match):
        derive_eom(model, joints, cache_root=cache_root)


def test_slide_in_chain_can_be_frozen_explicitly(cache_root):
    eom = derive_eom(MODELS / "bad_slide.xml", joints=["h0", "h1"], cache_root=cache_root)
    q, qd = _states(eom, 50, seed=11)
    M, b = _mujoco(mujoco.MjModel.from_xml_path(str(MODELS / "bad_slide.xml")), eom, q, qd)
    assert np.abs(eom.D(q) - M).max() <= TOL and np.abs(eom.bias(q, qd) - b).max() <= TOL


def test_bad_options(cache_root):
    with pytest.raises(EOMError, match="backend must be one of auto, compiled, numpy; got 'gpu'"):
        derive_eom(backend="gpu", cache_root=cache_root)
    with pytest.raises(EOMError, match=r"fixed: no joint named 'thumb'"):
        derive_eom(fixed={"thumb": 0.0}, cache_root=cache_root)
    with pytest.raises(EOMError, match=r"qpos_ref must have shape \(8,\)"):
        derive_eom(qpos_ref=[0.0] * 3, cache_root=cache_root)


@pytest.mark.parametrize("which", ["arm", "arm_np"])
def test_bad_shapes_are_named(which, request):
    eom = request.getfixturevalue(which)
    with pytest.raises(ValueError, match=r"q must have shape \(6,\) or \(N, 6\), got \(5,\)"):
        eom.D(np.zeros(5))
    with pytest.raises(ValueError, match=r"qd must have shape \(6,\) or \(N, 6\), got \(2, 3\)"):
        eom.C(np.zeros(6), np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"q and qd must have the same shape"):
        eom.bias(np.zeros((3, 6)), np.zeros((4, 6)))
    with pytest.raises(ValueError, match=r"(q|qd) and tau must have the same shape"):
        eom.forward_dynamics(np.zeros(6), np.zeros(6), np.zeros((2, 6)))
    with pytest.raises(TypeError, match=r"q must be an array of numbers"):
        eom.G("not a state")


# ---------------------------------------------------------------- cache
def test_cache_hit_and_model_change(tmp_path):
    first = derive_eom(SKEW, cache_root=tmp_path)
    assert not first.from_cache
    again = derive_eom(SKEW, cache_root=tmp_path)
    assert again.from_cache and again.key == first.key
    spec = mujoco.MjSpec.from_file(str(SKEW))
    spec.body("c").mass = 0.9  # a changed model must re-derive
    changed = derive_eom(spec.compile(), cache_root=tmp_path)
    assert not changed.from_cache and changed.key != first.key
    q = np.full(4, 0.3)
    assert abs(changed.D(q) - first.D(q)).max() > 1e-3


@pytest.mark.parametrize("victim", ["kernels.c", "kernels_numpy.py", "meta.json", "library"])
def test_corrupt_cache_is_detected_and_rederived(tmp_path, victim):
    good = derive_eom(MODELS / "bad_slide.xml", joints=["h0", "h1"], cache_root=tmp_path, background=False)
    entries = sorted((tmp_path / "eom").iterdir())
    if victim == "library":
        path = next(p for e in entries for p in e.iterdir() if p.suffix == ".so")
    else:
        path = next(e for e in entries if "build" not in e.name) / victim
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # truncated
    with pytest.warns(UserWarning, match=r"corrupt"):
        again = derive_eom(MODELS / "bad_slide.xml", joints=["h0", "h1"], cache_root=tmp_path,
                           backend="numpy" if victim == "kernels_numpy.py" else "compiled")
    q = np.array([0.3, -0.2])
    np.testing.assert_allclose(again.D(q), good.D(q), atol=1e-14)


def test_no_compiler_falls_back_to_numpy(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.warns(RuntimeWarning, match=r"compiled EOM backend unavailable .*using the NumPy backend"):
        eom = derive_eom(SKEW, cache_root=tmp_path)
    assert eom.backend == "numpy"
    with pytest.raises(EOMError, match=r"compiled backend unavailable: \$CC='/nonexistent/cc'"):
        derive_eom(SKEW, backend="compiled", cache_root=tmp_path)


def test_ctypes_path_without_python_headers(tmp_path, monkeypatch, skew):
    from dynamics.eom import backends

    monkeypatch.setattr(backends, "python_headers", lambda: None)
    eom = derive_eom(SKEW, cache_root=tmp_path, background=False)
    assert isinstance(eom._impl, backends.CtypesBackend)
    q, qd = _states(eom, 20, seed=12)
    for fn, args in (("D", (q,)), ("C", (q, qd)), ("bias", (q, qd)), ("forward_dynamics", (q, qd, qd))):
        np.testing.assert_allclose(getattr(eom, fn)(*args), getattr(skew, fn)(*args), atol=1e-13)
    for x, y in zip(eom.dbias(q, qd), skew.dbias(q, qd)):
        np.testing.assert_allclose(x, y, atol=1e-13)
        np.testing.assert_allclose(getattr(eom, fn)(*(a[0] for a in args)), getattr(skew, fn)(*(a[0] for a in args)), atol=1e-13)
    from dynamics.eom.c_main import FUNCTIONS

    states = {"q": q, "qd": qd, "qdd": qd[::-1], "tau": q[::-1]}
    for fn, (_, _, inputs, _) in FUNCTIONS.items():  # every function, batch and single state
        for pick in (lambda a: a, lambda a: a[3]):
            got, want = (getattr(e, fn)(*(pick(states[i]) for i in inputs)) for e in (eom, skew))
            for x, y in zip(*((g,) if isinstance(g, np.ndarray) else g for g in (got, want))):
                np.testing.assert_allclose(x, y, atol=1e-12)


# ---------------------------------------------------------------- CLI
def test_cli_check_and_derive(capsys, cache_root, tmp_path):
    from dynamics.cli import main

    assert main(["check", "--model", str(SKEW), "--states", "100", "--cache-dir", str(cache_root)]) == 0
    out = capsys.readouterr().out
    assert "D vs mj_fullM" in out and "PASS" in out
    js = tmp_path / "t.json"
    assert main(["derive", "--model", str(SKEW), "--no-cache", "--backend", "numpy", "--json", str(js)]) == 0
    out = capsys.readouterr().out
    assert "derive.dD" in out and js.is_file()
    assert main(["derive", "--model", str(MODELS / "bad_ball.xml"), "--cache-dir", str(cache_root)]) == 2
    assert "error: " in capsys.readouterr().err


# ---------------------------------------------------------------- the symbolic result itself
def test_C_is_the_christoffel_sum_and_options_agree():
    """The regrouped C equals Σ_i c_ijk q̇_i built literally from the ∂D/∂q array, and the
    derivation switches measured by the benchmark do not change the result (a 3-joint chain,
    evaluated by plain substitution, independent of the generated code)."""
    from dynamics.eom.chain import extract_chain
    from bench.naive_derive import DeriveOptions, derive_variant
    from dynamics.eom.symbolic import derive_symbolic

    chain = extract_chain(SKEW, ["j0", "j1", "j2"])
    q, qd = np.array([0.3, -0.7, 1.1]), np.array([1.5, -2.0, 0.8])
    sym = derive_symbolic(chain)
    c = sym.christoffel()
    C_lit = [[sum(c[i][j][k] * sym.tape.qd[i] for i in range(3)) for j in range(3)] for k in range(3)]
    C = sym.evaluate(sym.C, q, qd)
    np.testing.assert_allclose(sym.evaluate(C_lit, q, qd), C, atol=1e-12)
    assert np.abs(C).max() > 0.01  # not trivially zero
    # C q̇ as V q̇ − ½ Vᵀ q̇ (what bias uses) is the same vector as the matrix C times q̇
    np.testing.assert_allclose(sym.evaluate(sym.Cqd, q, qd), C @ qd, atol=1e-12)
    # ... and so is the Euler–Lagrange momentum form that the bias kernels print (no ∂D/∂q)
    np.testing.assert_allclose(sym.evaluate(sym.bias, q, qd), C @ qd + sym.evaluate(sym.G, q), atol=1e-12)
    assert not derive_variant(chain, DeriveOptions(momentum_bias=False)).bias
    # with the default switches the benchmark's variant is the production derivation, step by step
    assert derive_variant(chain).tape.defs == sym.tape.defs
    # ∂D/∂q through the stored joint derivatives ([z_i]× R, z_i × (x − P_i)) equals the plain
    # chain rule through the rotation-matrix products, entry by entry, on all three joints
    plain = derive_variant(chain, DeriveOptions(lie_derivatives=False))
    n3 = range(3)
    for a, b in ((sym.dD, plain.dD), (sym.G, plain.G), (sym.C, plain.C), (sym.Cqd, plain.Cqd)):
        np.testing.assert_allclose(sym.evaluate(a, q, qd), plain.evaluate(b, q, qd), atol=1e-12)
    assert np.abs(sym.evaluate([[[sym.dD[i][j][k] for k in n3] for j in n3] for i in n3], q)).max() > 0.01
    # the switches, on two joints (the explicit-tree variants are slow to evaluate by substitution)
    chain = extract_chain(SKEW, ["j1", "j2"])
    q, qd = q[1:], qd[1:]
    sym = derive_symbolic(chain)
    D, C, G = sym.evaluate(sym.D, q), sym.evaluate(sym.C, q, qd), sym.evaluate(sym.G, q)
    for opts in (DeriveOptions(sincos_symbols=False), DeriveOptions(reuse_dD=False),
                 DeriveOptions(lie_derivatives=False),
                 DeriveOptions(tape=False), DeriveOptions(tape=False, sincos_symbols=False)):
        other = derive_variant(chain, opts)
        np.testing.assert_allclose(other.evaluate(other.D, q), D, atol=1e-12, err_msg=str(opts))
        np.testing.assert_allclose(other.evaluate(other.C, q, qd), C, atol=1e-12, err_msg=str(opts))
        np.testing.assert_allclose(other.evaluate(other.G, q), G, atol=1e-12, err_msg=str(opts))


def test_kernel_C_is_the_christoffel_matrix(skew):
    """The kernels take C as ½ ∂(C q̇ + G)/∂q̇ (velocity Jacobian of the momentum-form bias, no
    ∂D/∂q): it must be the Christoffel matrix Σ_i c_ijk q̇_i itself, not just any C with the
    right C q̇. Reference: the literal Christoffel sum from the symbolic ∂D/∂q array, evaluated
    by plain substitution (independent of the generated code), on the 4-joint skew chain."""
    from dynamics.eom.symbolic import derive_symbolic

    sym = derive_symbolic(skew.chain)  # with the Christoffel symbols (the default options)
    c = sym.christoffel()
    n = sym.n
    C_lit = [[sum(c[i][j][k] * sym.tape.qd[i] for i in range(n)) for j in range(n)] for k in range(n)]
    rng = np.random.default_rng(21)
    for _ in range(3):
        q, qd = rng.uniform(-2, 2, n), rng.uniform(-3, 3, n)
        want = sym.evaluate(C_lit, q, qd)
        assert np.abs(want - want.T).max() > 0.01  # C is not symmetric: a transposed C would fail
        np.testing.assert_allclose(skew.C(q, qd), want, atol=1e-12)
        np.testing.assert_allclose(skew.dcg(q, qd)[1], want, atol=1e-12)
