"""Benchmark of the BMI step's SDP: the Lyapunov condition (20) in W's coordinates (before) against
its congruence by W's Cholesky factor (now), each on one and on two faer threads, side by side.

Run with ``python bench/bench_bmi_sdp.py`` (about 3 minutes on 2 cores, warm compile cache). On
the first dxi-block of the packaged default orbit and of the human-like library's least stable
orbit (the hard case), as :func:`walkbmi.bmi.run_bmi` poses it at xi0 (conditioning cones, gain
penalty), it solves the SDP four ways and reports the seconds, the solver status, the certified
gamma and the ratios to the committed form on one thread; the spread of gamma across the
settings says whether the answer depends on them. The last line of stdout is one JSON object
with every number.
"""
from __future__ import annotations

import json
import platform
import time
from pathlib import Path

import numpy as np


def w_coordinates_lmi(A, Abar, W, dxi, scale, margin):
    """(20) as it was posed before: ``[[W, Ahat W], [*, scale W]] >= margin I``."""
    import cvxpy as cp

    n, _, p = Abar.shape
    AhatW = A @ W + cp.reshape(np.einsum("ijk,jl->ilk", Abar, W).reshape(n * n, p) @ dxi,
                               (n, n), order="C")
    M = cp.bmat([[W, AhatW], [AhatW.T, scale * W]])
    return (M + M.T) / 2 >> margin * np.eye(2 * n)


def first_block(orbit_path):
    """The inputs of the first dxi-block at xi0 (balanced A, Abar, W, cones, penalty)."""
    from walkbmi.bmi.conditioning import gain_deviation, relative_gains
    from walkbmi.bmi.settings import BMI_DEFAULTS as D
    from walkbmi.bmi.step import balance, compress_least_squares, lyapunov_W
    from walkbmi.control import xi0
    from walkbmi.hybrid import HybridModel
    from walkbmi.model import BipedModel
    from walkbmi.poincare import PoincareJacobian, Sensitivity
    from walkbmi.poincare.orbit import load_orbit

    pj = PoincareJacobian.from_orbit(load_orbit(orbit_path, HybridModel(BipedModel())))
    xi = xi0()
    A, Abar = Sensitivity(pj).compute(xi)
    kw = {"decoupling": relative_gains(pj, xi, every=D.decoupling_every), "kappa": D.kappa,
          "gains": compress_least_squares(*gain_deviation(pj, xi, xi)), "mu": D.mu}
    A, Abar = balance(A, Abar)
    W, _ = lyapunov_W(A)
    return A, Abar, W, kw


def solve_all(A, Abar, W, kw):
    import walkbmi.bmi.step as st
    from walkbmi.bmi.settings import BMI_DEFAULTS as D

    committed, out = st.lyapunov_lmi, {}
    for form, lmi in (("congruence", committed), ("w_coordinates", w_coordinates_lmi)):
        for threads in (1, 2):
            st.lyapunov_lmi = lmi
            saved = st.SDP_ATTEMPTS
            st.SDP_ATTEMPTS = [("CLARABEL", {"direct_solve_method": "faer",
                                             "max_threads": threads})]
            try:
                _, gamma, _, seconds, status = st.dxi_block(A, Abar, W, D.w, D.eta_max, **kw)
            finally:
                st.lyapunov_lmi, st.SDP_ATTEMPTS = committed, saved
            out[f"{form}_{threads}"] = {"seconds": seconds, "status": status, "gamma": gamma}
    base = out["congruence_1"]["seconds"]
    for r in out.values():
        r["ratio_to_congruence_1"] = r["seconds"] / base
    for form in ("congruence", "w_coordinates"):
        g = [out[f"{form}_{t}"]["gamma"] for t in (1, 2)]
        out[f"{form}_gamma_spread"] = float(np.ptp(g))
    out["w_condition_number"] = float(np.linalg.cond(W))
    return out


def main() -> dict:
    from walkbmi.library import example_paths
    from walkbmi.poincare.orbit import default_orbit_path

    library = Path(__file__).resolve().parents[1] / "figures" / "library" / "human_like"
    hard = json.loads((library / "library.json").read_text())["least_stable_speed_mps"]
    cases = {"default_0.8": default_orbit_path(),
             f"human_like_{hard}": example_paths(hard, human_like=True)["orbit"]}
    result = {"machine": platform.processor() or platform.machine()}
    for name, path in cases.items():
        t = time.perf_counter()
        block = first_block(path)
        result[name] = solve_all(*block)
        result[name]["setup_seconds"] = time.perf_counter() - t
        r = result[name]
        print(f"{name}: cond(W) {r['w_condition_number']:.2g}; "
              + "; ".join(f"{k} {v['seconds']:.2f} s ({v['status']}, x{v['ratio_to_congruence_1']:.2f})"
                          for k, v in r.items() if isinstance(v, dict))
              + f"; gamma spread congruence {r['congruence_gamma_spread']:.1e}, "
                f"W coordinates {r['w_coordinates_gamma_spread']:.1e}")
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
