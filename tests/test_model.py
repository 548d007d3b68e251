"""The biped model against independent references: Pinocchio, finite differences, energy."""
import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from walkbmi.coordinates import N_Q, POINT_NAMES
from walkbmi.model import BipedModel, ModelDataError, StaleModelError, load_parameters
from walkbmi.model.anthropometry import default_data_path, parameters_from_data
from walkbmi.model.codegen import DEFAULT_MODULE, generate_source


def test_matches_pinocchio(model):
    from walkbmi.model.crosscheck import crosscheck

    errs = crosscheck(model, n_states=25, seed=7)
    for key in ("D_max_err", "bias_max_err", "points_max_err", "jacobian_max_err",
                "rotation_max_err"):
        assert errs[key] <= 1e-9, (key, errs[key])


def test_mass_matrix_symmetric_positive_definite(model, rng):
    for _ in range(20):
        q, _ = model.random_state(rng)
        D = model.mass_matrix(q)
        assert np.allclose(D, D.T, atol=0, rtol=0)
        assert np.linalg.eigvalsh(D).min() > 1e-4


def test_total_mass_equals_data_and_translational_block(model, rng):
    q, _ = model.random_state(rng)
    D = model.mass_matrix(q)
    M = model.params.mass_kg
    assert model.total_mass() == pytest.approx(M, rel=1e-12)
    # the translational block of D is the total mass times the identity, whatever q is
    np.testing.assert_allclose(D[:3, :3], M * np.eye(3), atol=1e-12 * M)


def test_gravity_is_mass_times_g_on_z(model, rng):
    q, _ = model.random_state(rng)
    G = model.gravity(q)
    assert G[2] == pytest.approx(model.params.mass_kg * model.params["g"], rel=1e-12)
    assert abs(G[0]) < 1e-12 and abs(G[1]) < 1e-12


def test_dJdq_matches_finite_difference_of_J(model, rng):
    h = 1e-6
    for _ in range(5):
        q, qd = model.random_state(rng)
        for name in POINT_NAMES:
            fd = (model.point_jacobian(name, q + h * qd)
                  - model.point_jacobian(name, q - h * qd)) / (2 * h) @ qd
            np.testing.assert_allclose(model.point_dJdq(name, q, qd), fd, atol=1e-6)


def test_jacobian_matches_finite_difference_of_points(model, rng):
    q, _ = model.random_state(rng)
    h = 1e-6
    for name in POINT_NAMES:
        fd = np.column_stack([(model.point(name, q + h * e) - model.point(name, q - h * e))
                              / (2 * h) for e in np.eye(N_Q)])
        np.testing.assert_allclose(model.point_jacobian(name, q), fd, atol=1e-8)


def test_flight_conserves_energy(model, rng):
    """Unforced flight (no contact, u = 0): total energy is a constant of motion."""
    q0, qd0 = model.random_state(rng, scale=0.5)
    q0[2] = 1.0

    def rhs(_, x):
        D, bias = model.dynamics(x[:N_Q], x[N_Q:])
        return np.concatenate([x[N_Q:], np.linalg.solve(D, -bias)])

    sol = solve_ivp(rhs, (0.0, 1.0), np.concatenate([q0, qd0]), method="DOP853",
                    rtol=1e-12, atol=1e-12, dense_output=False, t_eval=np.linspace(0, 1, 21))
    assert sol.success
    E = np.array([sum(model.energy(x[:N_Q], x[N_Q:])) for x in sol.y.T])
    ke0, pe0 = model.energy(q0, qd0)
    scale = ke0 + abs(pe0)
    assert ke0 > 1.0  # a real motion, not a trivial rest state
    assert np.max(np.abs(E - E[0])) / scale <= 1e-8


def test_numpy_path_matches_compiled(model, rng):
    qs = np.array([model.random_state(rng)[0] for _ in range(4)])
    qds = rng.normal(size=qs.shape)
    out = model.evaluate_numpy(qs, qds)
    for k in range(4):
        D, bias = model.dynamics(qs[k], qds[k])
        np.testing.assert_allclose(out["D"][k], D, atol=1e-12)
        np.testing.assert_allclose(out["bias"][k][:, 0], bias, atol=1e-10)


def test_committed_generated_module_is_current():
    """The committed module is exactly what the derivation produces now."""
    source, info = generate_source(load_parameters())
    assert source == DEFAULT_MODULE.read_text(), \
        "generated code is out of date: run `walkbmi model --regenerate` and commit it"
    assert info["n_subexpressions"] > 1000


def _data():
    return json.loads(default_data_path().read_text())


def test_stale_module_is_refused_with_the_fix(tmp_path, monkeypatch):
    data = _data()
    data["segments"]["torso"]["mass_fraction"] = 0.677
    data["segments"]["thigh"]["mass_fraction"] = 0.1005
    path = tmp_path / "human.json"
    path.write_text(json.dumps(data))
    # pretend this edited file is the packaged default: the committed module no longer matches
    import walkbmi.model.anthropometry as anth
    import walkbmi.model.numeric as numeric

    monkeypatch.setattr(anth, "default_data_path", lambda: path)
    monkeypatch.setattr(numeric, "default_data_path", lambda: path)
    with pytest.raises(StaleModelError, match="walkbmi model --regenerate"):
        BipedModel()


def test_other_data_file_derives_into_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("WALKBMI_CACHE", str(tmp_path / "cache"))
    data = _data()
    data["height_m"], data["mass_kg"] = 1.60, 55.0
    path = tmp_path / "small.json"
    path.write_text(json.dumps(data))
    small = BipedModel(path)
    assert small.total_mass() == pytest.approx(55.0)
    from walkbmi.model.crosscheck import crosscheck

    assert crosscheck(small, n_states=3, seed=1)["D_max_err"] < 1e-9


@pytest.mark.parametrize("edit, field", [
    (lambda d: d["segments"]["thigh"].update(mass_fraction=-0.1), "segments.thigh.mass_fraction"),
    (lambda d: d["segments"]["shank"].pop("mass_fraction"), "segments.shank.mass_fraction"),
    (lambda d: d["segments"]["foot"].update(length_m=0.0), "segments.foot.length_m"),
    (lambda d: d.update(height_m=-1.75), "data.height_m"),
    (lambda d: d["segments"]["torso"].update(inertia_kgm2=[1.0, 1.0, 2.5]),
     "segments.torso.inertia_kgm2"),
    (lambda d: d["geometry"].pop("ankle_height_fraction"), "geometry.ankle_height_fraction"),
])
def test_bad_data_names_the_field(edit, field):
    data = _data()
    edit(data)
    with pytest.raises(ModelDataError) as exc:
        parameters_from_data(data)
    assert field in str(exc.value)


def test_triangle_inequality_message():
    data = _data()
    data["segments"]["torso"]["inertia_kgm2"] = [1.0, 1.0, 2.5]
    with pytest.raises(ModelDataError, match="triangle inequality"):
        parameters_from_data(data)


def test_urdf_is_valid_xml_with_all_joints(tmp_path, model):
    import xml.etree.ElementTree as ET

    from walkbmi.coordinates import Q_NAMES
    from walkbmi.model.urdf import write_urdf

    root = ET.parse(write_urdf(model.params, tmp_path / "b.urdf")).getroot()
    moving = [j.get("name") for j in root.iter("joint") if j.get("type") != "fixed"]
    assert sorted(moving) == sorted(Q_NAMES)
    mass = sum(float(m.get("value")) for m in root.iter("mass"))
    assert mass == pytest.approx(model.params.mass_kg)


def test_cli_model_json(tmp_path, capsys):
    from walkbmi.cli import main

    assert main(["model", "--json", "--out", str(tmp_path), "--states", "20"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["n_q"] == 14 and summary["m"] == 8
    assert summary["mass_kg"] == 75.0 and summary["height_m"] == 1.75
    assert summary["crosscheck"]["D_max_err"] < 1e-9
    assert summary["crosscheck"]["bias_max_err"] < 1e-9
    assert summary["crosscheck"]["jacobian_max_err"] < 1e-9
    assert (tmp_path / "walkbmi_biped.urdf").exists()
    assert (tmp_path / "figures" / "model.png").stat().st_size > 1000


def test_cli_reports_bad_data(tmp_path, capsys):
    from walkbmi.cli import main

    bad = _data()
    bad["segments"]["thigh"]["mass_fraction"] = -1
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    assert main(["model", "--out", str(tmp_path), "--data", str(path)]) == 2
    assert "segments.thigh.mass_fraction" in capsys.readouterr().err


def test_cli_regenerate_writes_identical_module(tmp_path, monkeypatch):
    """`walkbmi model --regenerate` on the default data reproduces the committed file."""
    import walkbmi.model.codegen as codegen
    import walkbmi.model.numeric as numeric

    before = DEFAULT_MODULE.read_text()
    target = tmp_path / "biped_default.py"
    monkeypatch.setattr(numeric, "generated_module_path", lambda params, data=None: target)
    from walkbmi import stages

    summary = stages.model_stage(tmp_path / "out", regenerate=True, n_states=2)
    assert target.read_text() == before
    assert summary["derive_seconds"] < 60
    assert codegen.DEFAULT_MODULE.read_text() == before


def test_rnea_matches_generated_lagrangian_dynamics(model, rng):
    """Two independent derivations: recursive Newton-Euler vs the Lagrangian code."""
    from walkbmi.model.rnea import inverse_dynamics_function

    f = inverse_dynamics_function(model.params)
    for _ in range(10):
        q, qd = model.random_state(rng)
        qdd = rng.normal(size=N_Q) * 3
        D, bias = model.dynamics(q, qd)
        tau = np.asarray(f(q, qd, qdd)).ravel()
        np.testing.assert_allclose(tau, D @ qdd + bias, atol=1e-10 * max(1, np.abs(tau).max()))
