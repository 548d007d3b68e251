"""The closed loop compiles once per model: the fit is an input, not constants.

Two fits of one structure share one compiled function, and so do fits with other numbers of
pieces (the compiled functions take one piece); each one's values still come out right
(against the constant-folded SX expression of that fit, evaluated by CasADi's VM without
compiling); the fit still has its own fingerprint (xi files and checkpoints record it).
"""
import casadi as ca
import numpy as np
import pytest

from walkbmi.control import DesiredEvolution, xi0
from walkbmi.control.phasing import THETA_INDEX
from walkbmi.control.virtual import ClosedLoop
from walkbmi.coordinates import N_Q


def _reference_rhs(cl, i, x, xi):
    """f_cl,i with the fit's values folded in as constants (the expression before p was an
    input), evaluated by CasADi's VM."""
    f = ca.vertcat(cl.model.qd_sx, cl._control_sx(i, cl.desired)[4])
    fn = ca.Function(f"reference_fcl{i}", [cl.x_sx, cl.xi_sx], [f])
    return fn(x, xi).full().ravel()


def _mid_theta(desired, i, piece):
    b = desired.q_d[i].breaks
    return 0.5 * (b[piece] + b[piece + 1])


@pytest.fixture(scope="module")
def changed_fit(orbit):
    """A fit of the orbit's structure with other values: a q_d piece of each phase scaled (not
    q_d,theta, which stays theta), an interior breakpoint of phase 2 moved, the ankle torque
    and a rate changed."""
    arrays = {k: np.array(v, dtype=float) for k, v in orbit.desired.to_arrays().items()}
    others = [j for j in range(N_Q) if j != THETA_INDEX]
    for i in (1, 2, 3):
        arrays[f"qd_coefs_{i}"][1][:, others] *= 1.0 + 2e-3
    arrays["rate_coefs_1"][1] *= 1.0 - 1e-3
    b = arrays["qd_breaks_2"]
    b[3] += 0.1 * (b[4] - b[3])
    arrays["uA_coefs"][3] *= 1.0 + 1e-2
    return DesiredEvolution.from_arrays(arrays)


@pytest.fixture(scope="module")
def two_loops(orbit, changed_fit):
    cl = orbit.closed_loop
    return cl, ClosedLoop(cl.hybrid, changed_fit, cl.gains)


def test_the_changed_fit_has_the_same_structure_and_other_parameters(two_loops):
    a, b = two_loops
    assert a.structure == b.structure
    assert a.structure_hash == b.structure_hash
    assert a.p_value.shape == b.p_value.shape == (a.structure.n_parameters,)
    assert not np.array_equal(a.p_value, b.p_value)


def test_fits_of_one_structure_share_the_compiled_functions(two_loops):
    a, b = two_loops
    for i in (1, 2, 3):
        for kind in ("rhs", "control_and_outputs"):
            fa, fb = getattr(a, kind)(i), getattr(b, kind)(i)
            assert fa.function is fb.function
            assert fa.name == fb.name
            assert a.piece_hash in fa.name and a.model.hash in fa.name
            assert a._fingerprint not in fa.name
    assert a.rhs(1).name.startswith("fcl1_")


def test_a_fit_with_other_pieces_shares_the_compiled_functions(model, orbit):
    """The human-like 0.8 m/s orbit's fit has other piece counts (a finer mesh, a longer step):
    another structure, the same compiled piece functions, and its own values through them."""
    from walkbmi.hybrid import HybridModel
    from walkbmi.library import example_paths
    from walkbmi.poincare.orbit import load_orbit

    a = orbit.closed_loop
    b = load_orbit(example_paths(0.8, human_like=True)["orbit"], HybridModel(model)).closed_loop
    assert a.structure.pieces != b.structure.pieces and a.structure_hash != b.structure_hash
    assert a.piece_hash == b.piece_hash
    rng = np.random.default_rng(7)
    xi = xi0() + 0.05 * rng.normal(size=xi0().shape)
    for i in (1, 2, 3):
        assert b.rhs(i).function is a.rhs(i).function
        assert b.control_and_forces(i).function is a.control_and_forces(i).function
        for piece in (0, len(b.desired.q_d[i].breaks) - 2):
            x = b.desired.x_d(i, _mid_theta(b.desired, i, piece)) + 1e-3 * rng.normal(size=28)
            (f,) = b.rhs(i)(x, xi)
            ref = _reference_rhs(b, i, x, xi)
            assert np.max(np.abs(f - ref)) <= 1e-12 * max(1.0, np.max(np.abs(ref)))


def test_a_changed_fit_changes_the_fingerprint_not_the_generated_code(orbit, two_loops):
    a, b = two_loops
    assert a._fingerprint != b._fingerprint

    def source(cl):  # C of f_cl,2 built from this closed loop's own symbols
        fn = ca.Function("fcl2_probe", [cl.x_sx, cl.xi_sx, cl.p_sx], [cl.sx_closed_loop(2)])
        cg = ca.CodeGenerator("probe.c", {"with_header": False})
        cg.add(fn)
        return cg.dump()

    assert source(a) == source(b)
    # whereas the constant-folded expressions of the two fits differ
    folded = [ca.Function("f", [cl.x_sx, cl.xi_sx], [cl._control_sx(2, cl.desired)[4]])
              for cl in (a, b)]
    cg = [ca.CodeGenerator("f.c", {"with_header": False}) for _ in folded]
    for g, f in zip(cg, folded):
        g.add(f)
    assert cg[0].dump() != cg[1].dump()


@pytest.mark.parametrize("i", [1, 2, 3])
def test_each_fit_gets_its_own_values(two_loops, i):
    """rhs(i)(x, xi) through the shared function equals the fit's constant-folded expression,
    at states on the fit's pieces that the change touches; the two fits differ there."""
    a, b = two_loops
    rng = np.random.default_rng(i)
    xi = xi0() + 0.05 * rng.normal(size=xi0().shape)
    piece = 3 if i == 2 else 1  # phase 2: next to the moved breakpoint
    for th in (_mid_theta(b.desired, i, piece), _mid_theta(b.desired, i, 0)):
        x = a.desired.x_d(i, th) + 1e-3 * rng.normal(size=28)
        values = []
        for cl in (a, b):
            (f,) = cl.rhs(i)(x, xi)
            ref = _reference_rhs(cl, i, x, xi)
            assert np.max(np.abs(f - ref)) <= 1e-12 * max(1.0, np.max(np.abs(ref)))
            values.append(f)
        if th == _mid_theta(b.desired, i, piece):
            assert np.max(np.abs(values[0] - values[1])) > 1e-6


def test_control_and_outputs_bind_each_fit(two_loops):
    """On its own fit's desired state (phase 1, on the scaled piece) the outputs vanish and
    on the other fit's they do not: each closed loop evaluates its own q_d through the shared
    function."""
    a, b = two_loops
    for cl, other in ((a, b), (b, a)):
        th = _mid_theta(cl.desired, 1, 1)
        x = cl.desired.x_d(1, th)
        _, _, y, yd = cl.control_and_outputs(1)(x, xi0())
        assert np.max(np.abs(y)) < 1e-12 and np.max(np.abs(yd)) < 1e-12
        _, _, y_other, _ = other.control_and_outputs(1)(x, xi0())
        assert np.max(np.abs(y_other)) > 1e-6


def test_the_packaged_orbit_keeps_its_fingerprint(orbit):
    """The committed xi* and BMI history were recorded for the packaged orbit's fingerprint."""
    from walkbmi.bmi import BMIHistory
    from walkbmi.control import (default_bmi_history_path, default_xi_path, load_xi,
                                 orbit_fingerprint, xi_metadata)

    fp = orbit_fingerprint(orbit)
    assert xi_metadata(default_xi_path())["orbit"] == fp
    assert BMIHistory.load(default_bmi_history_path()).orbit == fp
    load_xi(default_xi_path(), orbit)  # refuses another orbit's xi


def test_symbolic_twin_at_the_parameters_is_the_fit(orbit):
    """DesiredEvolution.symbolic at p = parameters() evaluates like the numeric fit, values
    and theta-derivatives, in every phase, the ankle torque and the rates included."""
    d = orbit.desired
    p = ca.SX.sym("p", d.structure.n_parameters)
    th = ca.SX.sym("th")
    twin = DesiredEvolution.symbolic(d.structure, p)
    for i in (1, 2, 3):
        outs = [twin.q_d[i](th, k) for k in (0, 1, 2)] + [twin.theta_rate[i](th), twin.x_d(i, th)]
        fn = ca.Function("twin", [th, p], outs)
        b = d.q_d[i].breaks
        for t in np.linspace(b[0] - 0.01, b[-1] + 0.01, 23):  # end pieces extrapolate
            got = [o.full().ravel() for o in fn(t, d.parameters())]
            want = [d.q_d[i](t, k) for k in (0, 1, 2)] + [d.theta_rate[i](t), d.x_d(i, t)]
            for g, w in zip(got, want):
                assert np.max(np.abs(g - w)) <= 1e-12 * max(1.0, np.max(np.abs(w)))
    fn = ca.Function("uA", [th, p], [twin.u_ankle(th)])
    assert abs(float(fn(0.05, d.parameters())) - d.u_ankle(0.05)[0]) < 1e-10


def test_parameters_refuse_a_fit_their_layout_cannot_hold(orbit):
    d = orbit.desired
    bad = DesiredEvolution(d.q_d, d.theta_rate, type(d.u_ankle)(d.q_d[1].breaks, d.u_ankle.coefs))
    with pytest.raises(ValueError, match="u_ankle has other breakpoints"):
        bad.parameters()
    with pytest.raises(ValueError, match="entries"):
        DesiredEvolution.symbolic(d.structure, ca.SX.sym("p", 3))


def test_compile_all_builds_in_parallel_once_and_agrees_with_one_by_one(tmp_path, monkeypatch):
    """A batch compiles each missing library once (in parallel), and a second batch or a single
    CompiledFunction finds them in the cache."""
    import casadi as ca

    from walkbmi.compiled import CompiledFunction, compile_all, compile_stats

    monkeypatch.setenv("WALKBMI_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 3)
    fns = [ca.Function(f"batch_{k}", [x], [ca.sin(x) * k + ca.sumsqr(x)]) for k in range(3)]
    before = compile_stats()["functions"]
    batch = compile_all(fns)
    assert compile_stats()["functions"] - before == 3 and all(f.compiled for f in batch)
    assert len(list(tmp_path.glob("batch_*.so"))) == 3
    again = compile_all(fns) + [CompiledFunction(fns[1])]
    assert compile_stats()["functions"] - before == 3            # all from the cache
    v = np.array([0.1, -0.2, 0.3])
    for f, ref in zip(batch + again, [*fns, *fns, fns[1]]):
        np.testing.assert_allclose(f(v)[0], np.asarray(ref(v)).ravel(), rtol=0, atol=1e-15)


def test_processes_that_start_together_compile_a_library_once(tmp_path):
    """Two processes needing the same missing library (xdist or Dask workers starting at once):
    the compiler runs once, and both load the library it made."""
    import os
    import shutil
    import subprocess
    import sys

    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    log = tmp_path / "compiles.log"
    wrapper = tmp_path / "cc.sh"  # a compiler that logs each run and is slow enough to overlap
    wrapper.write_text(f"#!/bin/sh\necho run >> {log}\nsleep 1\nexec {cc} \"$@\"\n")
    wrapper.chmod(0o755)
    script = ("import casadi as ca, numpy as np\n"
              "from walkbmi.compiled import CompiledFunction\n"
              "x = ca.SX.sym('x', 2)\n"
              "f = CompiledFunction(ca.Function('together', [x], [ca.sumsqr(x) + 1]))\n"
              "print(f.compiled, float(f(np.array([1.0, 2.0]))[0][0]))\n")
    env = {**os.environ, "WALKBMI_CACHE": str(tmp_path / "cache"), "CC": str(wrapper)}
    procs = [subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE,
                              text=True) for _ in range(2)]
    outs = [p.communicate(timeout=120)[0].split() for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert outs == [["True", "6.0"], ["True", "6.0"]]
    assert log.read_text().split() == ["run"]
    assert len(list((tmp_path / "cache").glob("together_*.so"))) == 1


def test_flow_and_control_compile_in_one_batch(orbit, monkeypatch):
    """The first flow (or control) a closed loop needs compiles the three phases' functions in
    one parallel batch of three; each serves its phase's flow, controller and contact forces
    (one library), bound to its own phase; the AD Jacobian stays a batch of its own. On a model
    evaluated by CasADi's VM (its own cache keys, nothing compiled), against the packaged
    orbit's compiled functions."""
    import walkbmi.control.virtual as virtual
    from walkbmi.hybrid import HybridModel
    from walkbmi.model import BipedModel

    batches = []
    real = virtual.compile_all

    def recording(fns, **kw):
        batches.append(sorted(fn.name().split("_")[0] for fn in fns))
        return real(fns, **kw)

    ref = orbit.closed_loop
    ref.rhs(1)  # the reference's own batch, before the recording starts
    monkeypatch.setattr(virtual, "compile_all", recording)
    vm = ClosedLoop(HybridModel(BipedModel(compile=False),
                                heel_lift_theta=ref.hybrid.guards[2].threshold),
                    orbit.desired, ref.gains)
    rng = np.random.default_rng(3)
    xi = xi0() + 0.05 * rng.normal(size=xi0().shape)
    (f,) = vm.rhs(2)(orbit.x_star, xi)
    assert batches == [["fcl1", "fcl2", "fcl3"]]
    for i in (1, 2, 3):
        assert (ref.rhs(i).function is ref.control_and_outputs(i).function
                is ref.control_and_forces(i).function)
        x = orbit.desired.x_d(i, _mid_theta(orbit.desired, i, 1)) + 1e-3 * rng.normal(size=28)
        (f,), (f_ref,) = vm.rhs(i)(x, xi), ref.rhs(i)(x, xi)
        assert not vm.rhs(i).compiled and ref.rhs(i).compiled
        np.testing.assert_allclose(f, f_ref, rtol=1e-10, atol=1e-10)
        for got, want in zip(vm.control_and_outputs(i)(x, xi), ref.control_and_outputs(i)(x, xi)):
            np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)
        for got, want in zip(vm.control_and_forces(i)(x, xi), ref.control_and_forces(i)(x, xi)):
            np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-8)
    assert len(batches) == 1
    vm.rhs_jacobian(1)
    assert batches[1:] == [["fclJ1", "fclJ2", "fclJ3"]]
