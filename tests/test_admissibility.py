"""The one admissibility rule: its smooth NLP form and its physical quantities say the same
thing, the CoP margins agree with independent geometry, and bad limits are refused."""
import casadi as ca
import numpy as np
import pytest

from walkbmi.hybrid.admissibility import Limits, conditions, quantities, wrench_terms

FOOT = {"h": (0.0, 0.0), "rt": (0.05, 0.2), "lt": (-0.045, 0.19)}


def random_wrench(rng, support):
    k = {"point": 3, "foot": 6, "toe line": 5}[support]
    lam = rng.normal(size=k) * 50
    lam[2] = abs(lam[2]) * 10 + 1  # mostly pushing
    if support == "toe line":
        lam[4] = rng.normal() * 300
    return lam


def barycentric_margin(p, a, b, c):
    """Signed distance inside triangle abc from the barycentric coordinates (independent of
    the edge-normal formula of wrench_terms): min_i lambda_i * (height of vertex i)."""
    T = np.array([[a[0] - c[0], b[0] - c[0]], [a[1] - c[1], b[1] - c[1]]])
    l1, l2 = np.linalg.solve(T, np.asarray(p) - np.asarray(c))
    lams = (l1, l2, 1 - l1 - l2)
    verts = (np.asarray(a), np.asarray(b), np.asarray(c))
    out = []
    for i, li in enumerate(lams):
        u, v = verts[(i + 1) % 3], verts[(i + 2) % 3]
        e = v - u
        height = abs(e[0] * (verts[i] - u)[1] - e[1] * (verts[i] - u)[0]) / np.hypot(*e)
        out.append(li * height)
    return min(out)


@pytest.mark.parametrize("seed", range(5))
def test_foot_cop_margin_is_the_barycentric_distance(seed):
    rng = np.random.default_rng(seed)
    lam = random_wrench(rng, "foot")
    cop = np.array(FOOT["h"]) + np.array([-lam[4], lam[3]]) / lam[2]
    got = quantities("foot", lam, FOOT)["cop_margin"]
    assert got == pytest.approx(barycentric_margin(cop, FOOT["h"], FOOT["rt"], FOOT["lt"]),
                                abs=1e-12)
    # the triangle's orientation does not matter
    swapped = {"h": FOOT["h"], "rt": FOOT["lt"], "lt": FOOT["rt"]}
    assert quantities("foot", lam, swapped)["cop_margin"] == pytest.approx(got, abs=1e-12)


def test_toe_line_cop_is_where_the_toe_normals_put_it():
    pts = {"rt": (0.05, 0.2), "lt": (-0.05, 0.2)}
    lam = [0.0, 0.0, 100.0, 0.0, 300.0]  # 3/4 of the load on the left toe
    assert quantities("toe line", lam, pts)["cop_margin"] == pytest.approx(0.025)
    lam = [0.0, 0.0, -10.0, 0.0, 300.0]  # the right toe pulls: the CoP is off the segment
    assert quantities("toe line", lam, pts)["cop_margin"] < 0


@pytest.mark.parametrize("support", ["point", "foot", "toe line"])
def test_smooth_conditions_agree_with_the_quantities(support):
    """g >= 0 of each condition holds exactly when the physical quantity keeps its limit."""
    rng = np.random.default_rng(3)
    lim = Limits(normal_force_N=200.0, friction_ratio=0.5, cop_margin_m=0.015)
    for _ in range(300):
        lam = random_wrench(rng, support)
        pts = FOOT if support != "toe line" else {"rt": (0.05, 0.2), "lt": (-0.05, 0.2)}
        qty = quantities(support, lam, pts)
        g = dict()
        for name, value in conditions(support, lam, pts, lim.normal_force_N,
                                      lim.friction_ratio, lim.cop_margin_m):
            g.setdefault(name, []).append(float(value))
        assert (min(g["normal"]) >= 0) == (qty["normal"] >= lim.normal_force_N)
        if qty["normal"] > 0:
            assert (min(g["friction"]) >= 0) == (qty["friction_ratio"] <= lim.friction_ratio)
            if "cop" in g:
                assert (min(g["cop"]) >= 0) == (qty["cop_margin"] >= lim.cop_margin_m)


def test_the_same_function_builds_the_nlp_constraints():
    """wrench_terms on CasADi symbols evaluates to the numbers it gives on floats."""
    lam_s, pts_s = ca.SX.sym("lam", 6), {k: ca.SX.sym(k, 2) for k in FOOT}
    fz, ft, fz_d = wrench_terms("foot", lam_s, pts_s)
    fn = ca.Function("w", [lam_s, *pts_s.values()], [fz, *ft, *fz_d])
    lam = random_wrench(np.random.default_rng(7), "foot")
    sym = [float(v) for v in fn(lam, *[np.array(FOOT[k]) for k in pts_s])]
    fz_n, ft_n, fz_d_n = wrench_terms("foot", list(lam), FOOT)
    assert sym == pytest.approx([fz_n, *ft_n, *fz_d_n], rel=1e-12)


@pytest.mark.parametrize("kwargs, match", [
    ({"normal_force_N": -1.0}, "normal_force_N must be finite and >= 0"),
    ({"cop_margin_m": float("nan")}, "cop_margin_m must be finite"),
    ({"friction_ratio": 0.0}, "friction_ratio must be > 0"),
])
def test_bad_limits_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Limits(**kwargs)


def test_unknown_support_is_refused():
    with pytest.raises(ValueError, match="unknown support 'heel'"):
        wrench_terms("heel", [0.0] * 3, {})
