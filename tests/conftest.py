"""Objects many tests share, built once per test run (session scope).

Loading the default orbit compiles (or loads from ~/.cache/walkbmi) its closed-loop functions,
and a Poincare Jacobian sets up its variational scheme once per orbit: building them once for
the whole run, not once per test file, is most of what keeps the fast lane fast. Tests must not
mutate these objects (copy arrays such as ``orbit.x_star`` before editing them).
"""
import os

#: One BLAS thread per process, set before numpy loads (and inherited by the notebooks' kernels
#: and the CLI's subprocesses): ``-n auto`` runs one worker per core, and OpenBLAS's threads on
#: top of them, one per core in every process, oversubscribed the cores. Measured on 2 cores
#: from an empty cache: 520 s for the suite with them, 359 s without (the design test 261 s ->
#: 185 s). `walkbmi` itself keeps the default: alone, a two-iteration BMI ran 0.87x as long with
#: two threads as with one (alternating runs).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402 (after the thread settings)
import pytest  # noqa: E402

os.environ.setdefault("MPLBACKEND", "Agg")

#: Test files started before all others under ``--dist loadfile``: xdist otherwise starts the
#: files with the most tests first, and this one (README's first command end to end, 4-6
#: minutes, two tests) last, running alone while the other worker idles.
LONGEST_FIRST = ("tests/test_design.py",)


def pytest_xdist_make_scheduler(config, log):
    """xdist's file scheduler with :data:`LONGEST_FIRST` at the head of its queue."""
    if config.getvalue("dist") != "loadfile":
        return None
    from xdist.scheduler import LoadFileScheduling

    class LongestFirst(LoadFileScheduling):
        def _assign_work_unit(self, node):
            for scope in reversed(LONGEST_FIRST):
                if scope in self.workqueue:
                    self.workqueue.move_to_end(scope, last=False)
            super()._assign_work_unit(node)

    return LongestFirst(config, log)


@pytest.fixture(scope="session")
def model():
    """The packaged biped (committed generated code, compiled functions from the cache)."""
    from walkbmi.model import BipedModel

    return BipedModel()


@pytest.fixture(scope="session")
def hybrid(model):
    """A hybrid model (domains 1 -> 2 -> 3, guards, impacts) of the default model, with the
    default heel-lift threshold (the orbit's own hybrid model is ``closed_loop.hybrid``)."""
    from walkbmi.hybrid import HybridModel

    return HybridModel(model)


@pytest.fixture(scope="session")
def gait(model):
    """The packaged default gait."""
    from walkbmi.gait.gaitfile import default_gait_path, load_gait

    return load_gait(default_gait_path(), model)


@pytest.fixture(scope="session")
def orbit(model):
    """The packaged default closed-loop orbit (fixed point ``x_star``, desired evolution)."""
    from walkbmi.poincare.orbit import default_orbit_path, load_orbit
    from walkbmi.hybrid import HybridModel

    # its own hybrid model: loading sets the heel-lift guard to the orbit's threshold
    return load_orbit(default_orbit_path(), HybridModel(model))


@pytest.fixture(scope="session")
def closed_loop(orbit):
    """The default orbit's closed loop (controllers Gamma_i(x, xi) on the hybrid model)."""
    return orbit.closed_loop


@pytest.fixture(scope="session")
def poincare_jacobian(orbit):
    """A(xi) by variational equations about the default orbit (set up once)."""
    from walkbmi.poincare.variational import PoincareJacobian

    return PoincareJacobian.from_orbit(orbit)


@pytest.fixture(scope="session")
def rollout(closed_loop):
    """The compiled fast rollout (8th-order Runge-Kutta, exact event location) of the default
    closed loop."""
    from walkbmi.control.rollout import Rollout

    return Rollout(closed_loop)


@pytest.fixture
def xi_0():
    """The shape-only controller parameters xi0 (a fresh array: tests may edit it)."""
    from walkbmi.control.params import xi0

    return xi0()


@pytest.fixture
def xi_star(orbit):
    """The packaged BMI design xi* (a fresh array: tests may edit it)."""
    from walkbmi.control.xifile import default_xi_path, load_xi

    return load_xi(default_xi_path(), orbit)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
