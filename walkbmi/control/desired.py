"""Desired evolution q_d,i(theta), the nominal ankle torque u_A*(theta_2) and x_d,2(theta_2).

Built from samples of the exact orbit: each phase is cut at the collocation's interval
boundaries (where the nominal inputs have kinks; inside an interval the orbit is smooth) and on
every piece each coordinate is fitted by a Chebyshev series in theta by least squares on
oversampled Chebyshev points: on the samples the fit error is about 1e-12, and along the whole
closed-loop orbit max |q - q_d(theta)| is about 2e-9 (largest in phase 1); the theta-derivatives
are accurate too. Evaluation works on numpy scalars and on CasADi
symbols (piece selection by ``if_else``), so the controllers are exact SX expressions.

The fit can also be symbolic (:meth:`DesiredEvolution.symbolic`): breakpoints and coefficients
are entries of one parameter vector ``p`` (:meth:`DesiredEvolution.parameters`) whose layout
depends only on the fit's :class:`DesiredStructure`, so compiled closed-loop code takes the fit
as an input and serves every fit of the same structure.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from walkbmi.coordinates import N_Q

DEGREE = 11


@dataclass
class PiecewiseChebyshev:
    """Piecewise Chebyshev series f(theta) (vector-valued) on breakpoints ``breaks``.

    Piece ``k`` covers ``[breaks[k], breaks[k + 1]]``, mapped to ``[-1, 1]``; outside the
    breakpoints the end pieces extrapolate. Call it with a number (numpy result) or a CasADi
    scalar (an exact SX/MX expression, pieces chosen by ``if_else``).

    Parameters
    ----------
    breaks : ndarray, shape (P + 1,)
        Increasing breakpoints.
    coefs : ndarray, shape (P, degree + 1, dim)
        Chebyshev coefficients of each piece and component.

    Examples
    --------
    >>> from walkbmi.control import fit_piecewise
    >>> th = np.linspace(0.0, 2.0, 101)
    >>> f = fit_piecewise(th, np.sin(th)[:, None], [0.0, 1.0, 2.0])
    >>> f.dim, f.coefs.shape
    (1, (2, 12, 1))
    >>> f(0.5), f(0.5, 1)  # sin and its derivative cos
    (array([0.479426]), array([0.877583]))
    """

    breaks: np.ndarray  # (P + 1,)
    coefs: np.ndarray  # (P, degree + 1, dim)

    @property
    def dim(self):
        """Number of components of f."""
        return self.coefs.shape[2]

    def _piece_eval(self, k, th, order):
        a, b = self.breaks[k], self.breaks[k + 1]
        s = (2 * th - (a + b)) / (b - a)
        c = self.coefs[k]
        scale = (2 / (b - a)) ** order
        out = []
        for j in range(self.dim):
            cj = np.polynomial.chebyshev.chebder(c[:, j], order) if order else c[:, j]
            out.append(_clenshaw(cj, s) * scale)
        return out

    def __call__(self, th, order: int = 0):
        """Value (or theta-derivative of ``order``) at ``th``.

        Parameters
        ----------
        th : float or casadi.SX or casadi.MX
            Where to evaluate.
        order : int
            Order of the theta-derivative (0: the value).

        Returns
        -------
        ndarray, shape (dim,), or casadi column (dim x 1)
            ``d^order f / dtheta^order`` at ``th``.
        """
        if self.coefs.dtype == object:  # a symbolic fit (DesiredEvolution.symbolic)
            a, b, c = self._select_piece(th)
            s = (2 * th - (a + b)) / (b - a)
            scale = (2 / (b - a)) ** order
            return ca.vertcat(*[_clenshaw(np.polynomial.chebyshev.chebder(c[:, j], order)
                                          if order else c[:, j], s) * scale
                                for j in range(self.dim)])
        symbolic = isinstance(th, (ca.SX, ca.MX))
        if not symbolic:
            k = int(np.clip(np.searchsorted(self.breaks, th) - 1, 0, len(self.breaks) - 2))
            a, b = self.breaks[k], self.breaks[k + 1]
            c = self.coefs[k]
            if order:
                c = np.polynomial.chebyshev.chebder(c, order, axis=0)
            s = (2 * th - (a + b)) / (b - a)
            return np.polynomial.chebyshev.chebval(s, c) * (2 / (b - a)) ** order
        # outside the breakpoints the end pieces extrapolate smoothly
        result = ca.vertcat(*self._piece_eval(len(self.breaks) - 2, th, order))
        for k in range(len(self.breaks) - 3, -1, -1):
            result = ca.if_else(th < self.breaks[k + 1],
                                ca.vertcat(*self._piece_eval(k, th, order)), result)
        return result


    def _select_piece(self, th):
        """Breakpoints and coefficients of the piece holding ``th``, chosen by ``if_else``
        (for symbolic coefficients: choosing the piece's few coefficients, then evaluating
        once, costs less than evaluating every piece). Remembered for the last ``th``, so the
        value and the derivatives share one choice."""
        last = self.__dict__.get("_selected")
        if last is not None and last[0] is th:
            return last[1]
        P = len(self.breaks) - 1
        a, b, c = self.breaks[P - 1], self.breaks[P], self.coefs[P - 1]
        for k in range(P - 2, -1, -1):
            cond = th < self.breaks[k + 1]
            a, b = ca.if_else(cond, self.breaks[k], a), ca.if_else(cond, self.breaks[k + 1], b)
            chosen = np.empty(c.shape, dtype=object)
            for idx in np.ndindex(c.shape):
                chosen[idx] = ca.if_else(cond, self.coefs[k][idx], c[idx])
            c = chosen
        self.__dict__["_selected"] = (th, (a, b, c))
        return a, b, c


def _clenshaw(c, s):
    b1 = b2 = 0 * s
    for ck in c[:0:-1]:
        b1, b2 = 2 * s * b1 - b2 + ck, b1
    return s * b1 - b2 + c[0]


def fit_piecewise(theta_samples, values, breaks, degree: int = DEGREE) -> PiecewiseChebyshev:
    """Least-squares Chebyshev fit of sampled values, piece by piece.

    Parameters
    ----------
    theta_samples : array_like, shape (N,)
        Sample locations; each piece uses those inside it (at least ``degree + 1`` each).
    values : array_like, shape (N, dim)
        Samples.
    breaks : sequence of float
        Increasing breakpoints of the pieces.
    degree : int
        Degree of the series on each piece.

    Returns
    -------
    PiecewiseChebyshev
        The fit.

    Examples
    --------
    >>> from walkbmi.control import fit_piecewise
    >>> th = np.linspace(0.0, 2.0, 101)
    >>> f = fit_piecewise(th, np.sin(th)[:, None], [0.0, 1.0, 2.0])
    >>> bool(abs(f(1.5)[0] - np.sin(1.5)) < 1e-12)
    True
    """
    theta_samples = np.asarray(theta_samples)
    values = np.asarray(values)
    coefs = []
    for k in range(len(breaks) - 1):
        a, b = breaks[k], breaks[k + 1]
        sel = (theta_samples >= a - 1e-15) & (theta_samples <= b + 1e-15)
        s = (2 * theta_samples[sel] - (a + b)) / (b - a)
        V = np.polynomial.chebyshev.chebvander(s, degree)
        c, *_ = np.linalg.lstsq(V, values[sel], rcond=None)
        coefs.append(c)
    return PiecewiseChebyshev(np.asarray(breaks, dtype=float), np.array(coefs))


@dataclass(frozen=True)
class DesiredStructure:
    """The shape of a desired evolution: what fixes the layout of its parameter vector.

    Two fits with the same structure differ only in the values of their breakpoints and
    coefficients, so compiled code that takes :meth:`DesiredEvolution.parameters` as an input
    serves both.

    Parameters
    ----------
    pieces : tuple of int
        Number of pieces of phases 1, 2, 3 (``q_d`` and ``theta_rate`` of a phase share its
        breakpoints; ``u_ankle`` uses phase 2's).
    degree : int
        Degree of the Chebyshev series on every piece.
    n_q : int
        Dimension of ``q_d``.

    Examples
    --------
    >>> from walkbmi.control.desired import DesiredStructure
    >>> s = DesiredStructure((2, 10, 3), 11, 14)
    >>> s.n_parameters == (3 + 11 + 4) + 15 * 12 * (14 + 1) + 10 * 12  # breaks, q_d + rate, u_A
    True
    >>> s.key
    'p2-10-3_d11_q14'
    """

    pieces: tuple
    degree: int
    n_q: int

    @property
    def key(self) -> str:
        """A short readable identifier (for names of compiled functions)."""
        return f"p{'-'.join(str(k) for k in self.pieces)}_d{self.degree}_q{self.n_q}"

    def _blocks(self):
        """(name, shape) of the parameter blocks, in the order of the parameter vector."""
        n = self.degree + 1
        out = []
        for i, P in zip((1, 2, 3), self.pieces):
            out += [(f"qd_breaks_{i}", (P + 1,)), (f"qd_coefs_{i}", (P, n, self.n_q)),
                    (f"rate_coefs_{i}", (P, n, 1))]
        return out + [("uA_coefs", (self.pieces[1], n, 1))]

    @property
    def n_parameters(self) -> int:
        """Length of the parameter vector."""
        return int(sum(np.prod(shape) for _, shape in self._blocks()))


@dataclass
class DesiredEvolution:
    """The desired evolution of the virtual constraints, fitted to the closed-loop orbit.

    Parameters
    ----------
    q_d : dict
        Phase (1, 2, 3) -> :class:`PiecewiseChebyshev` of dim 14: ``q_d,i(theta)``.
    theta_rate : dict
        Phase -> :class:`PiecewiseChebyshev` of dim 1: theta-dot on the orbit as a function of
        theta.
    u_ankle : PiecewiseChebyshev
        Dim 1, the nominal stance ankle torque ``u_A*(theta_2)`` of phase 2.

    Examples
    --------
    >>> from importlib import resources
    >>> from walkbmi.control import DesiredEvolution
    >>> arrays = np.load(resources.files("walkbmi.control") / "data" / "orbit_default.npz")
    >>> desired = DesiredEvolution.from_arrays(arrays)  # the packaged orbit's fit
    >>> desired.q_d[1].dim, len(desired.q_d[2].breaks) - 1  # 14 coordinates, 10 pieces
    (14, 10)
    >>> [round(desired.q_d[2](th)[1], 12) for th in (0.0, 0.1)]  # theta = q_y: q_d,y = theta
    [0.0, 0.1]
    """

    q_d: dict  # phase -> PiecewiseChebyshev (dim 14)
    theta_rate: dict  # phase -> PiecewiseChebyshev (dim 1)
    u_ankle: PiecewiseChebyshev  # phase 2 stance ankle torque (dim 1)

    @property
    def structure(self) -> DesiredStructure:
        """Pieces per phase, degree and dimension: the layout of :meth:`parameters`.

        Returns
        -------
        DesiredStructure

        Examples
        --------
        >>> from importlib import resources
        >>> from walkbmi.control import DesiredEvolution
        >>> arrays = np.load(resources.files("walkbmi.control") / "data" / "orbit_default.npz")
        >>> DesiredEvolution.from_arrays(arrays).structure.key  # pieces per phase, degree, dim
        'p8-10-6_d11_q14'
        """
        P = tuple(len(self.q_d[i].breaks) - 1 for i in (1, 2, 3))
        return DesiredStructure(P, self.q_d[1].coefs.shape[1] - 1, self.q_d[1].dim)

    def parameters(self) -> np.ndarray:
        """All breakpoints and coefficients as one flat vector (layout: :attr:`structure`).

        Returns
        -------
        ndarray, shape (structure.n_parameters,)
            For phases 1, 2, 3: the breakpoints, the ``q_d`` coefficients, the rate
            coefficients (each C-order flattened); then the ``u_A`` coefficients.

        Raises
        ------
        ValueError
            If a phase's rate (or phase 2's ``u_ankle``) has other breakpoints than its ``q_d``,
            or a piece has another degree: the layout could not hold the fit.

        Examples
        --------
        The symbolic twin evaluated at these parameters is the fit:

        >>> import casadi as ca
        >>> from importlib import resources
        >>> from walkbmi.control import DesiredEvolution
        >>> arrays = np.load(resources.files("walkbmi.control") / "data" / "orbit_default.npz")
        >>> desired = DesiredEvolution.from_arrays(arrays)
        >>> p = ca.SX.sym("p", desired.structure.n_parameters)
        >>> th = ca.SX.sym("th")
        >>> twin = DesiredEvolution.symbolic(desired.structure, p)
        >>> f = ca.Function("qd2", [th, p], [twin.q_d[2](th, 1)])
        >>> err = np.abs(f(0.1, desired.parameters()).full().ravel() - desired.q_d[2](0.1, 1))
        >>> bool(err.max() < 1e-12)
        True
        """
        s = self.structure
        arrays = self.to_arrays()
        for i in (1, 2, 3):
            if not np.array_equal(self.theta_rate[i].breaks, self.q_d[i].breaks):
                raise ValueError(f"phase {i}: theta_rate has other breakpoints than q_d")
        if not np.array_equal(self.u_ankle.breaks, self.q_d[2].breaks):
            raise ValueError("u_ankle has other breakpoints than phase 2's q_d")
        parts = []
        for name, shape in s._blocks():
            a = np.asarray(arrays[name], dtype=float)
            if a.shape != shape:
                raise ValueError(f"{name} has shape {a.shape}, the structure says {shape}")
            parts.append(a.ravel())
        return np.concatenate(parts)

    @classmethod
    def symbolic(cls, structure: DesiredStructure, p) -> "DesiredEvolution":
        """The desired evolution with breakpoints and coefficients taken from a symbol ``p``.

        Evaluated by the same code as a numeric fit (its pieces hold SX entries), so an
        expression built on it, at ``p = fit.parameters()``, equals one built on ``fit``.

        Parameters
        ----------
        structure : DesiredStructure
            The layout of ``p``.
        p : casadi.SX, shape (structure.n_parameters, 1)
            The parameter vector.

        Returns
        -------
        DesiredEvolution
            With object arrays of SX entries as breakpoints and coefficients.

        Raises
        ------
        ValueError
            If ``p`` has the wrong length.

        Examples
        --------
        >>> import casadi as ca
        >>> from walkbmi.control.desired import DesiredEvolution, DesiredStructure
        >>> s = DesiredStructure((1, 1, 1), 2, 14)
        >>> twin = DesiredEvolution.symbolic(s, ca.SX.sym("p", s.n_parameters))
        >>> twin.q_d[1].coefs.shape, twin.q_d[1](ca.SX.sym("th")).shape
        ((1, 3, 14), (14, 1))
        """
        if p.numel() != structure.n_parameters:
            raise ValueError(f"p has {p.numel()} entries, the structure needs "
                             f"{structure.n_parameters}")
        arrays, k = {}, 0
        for name, shape in structure._blocks():
            n = int(np.prod(shape))
            arrays[name] = np.array([p[j] for j in range(k, k + n)], dtype=object).reshape(shape)
            k += n
        return cls.from_arrays(arrays)

    def x_d(self, phase, th):
        """Desired state ``(q_d(theta), q_d'(theta) theta_dot*(theta))`` on the orbit.

        Parameters
        ----------
        phase : {1, 2, 3}
            The phase.
        th : float or casadi.SX or casadi.MX
            Value of the phasing variable.

        Returns
        -------
        ndarray, shape (28,), or casadi column
            ``x_d,i(theta)``.

        Examples
        --------
        >>> from importlib import resources
        >>> from walkbmi.control import DesiredEvolution
        >>> arrays = np.load(resources.files("walkbmi.control") / "data" / "orbit_default.npz")
        >>> desired = DesiredEvolution.from_arrays(arrays)  # the packaged orbit's fit
        >>> x = desired.x_d(2, 0.0)
        >>> x.shape, bool(np.isclose(x[15], desired.theta_rate[2](0.0)[0]))  # qd_y = theta-dot
        ((28,), True)
        """
        qd = self.q_d[phase](th, 1)
        rate = self.theta_rate[phase](th)
        if isinstance(th, (ca.SX, ca.MX)):
            return ca.vertcat(self.q_d[phase](th), qd * rate[0])
        return np.concatenate([self.q_d[phase](th), qd * rate[0]])

    def to_arrays(self) -> dict:
        """The coefficients as named arrays, for an ``.npz`` file (see :meth:`from_arrays`).

        Returns
        -------
        dict
            ``qd_breaks_i``, ``qd_coefs_i``, ``rate_coefs_i`` for i = 1, 2, 3 and ``uA_coefs``
            (phase 2's breakpoints serve ``u_ankle``).

        Examples
        --------
        >>> from importlib import resources
        >>> from walkbmi.control import DesiredEvolution
        >>> arrays = np.load(resources.files("walkbmi.control") / "data" / "orbit_default.npz")
        >>> desired = DesiredEvolution.from_arrays(arrays)  # the packaged orbit's fit
        >>> again = DesiredEvolution.from_arrays(desired.to_arrays())
        >>> bool(np.array_equal(again.q_d[3].coefs, desired.q_d[3].coefs))
        True
        """
        out = {}
        for i in (1, 2, 3):
            out[f"qd_breaks_{i}"], out[f"qd_coefs_{i}"] = self.q_d[i].breaks, self.q_d[i].coefs
            out[f"rate_coefs_{i}"] = self.theta_rate[i].coefs
        out["uA_coefs"] = self.u_ankle.coefs
        return out

    @classmethod
    def from_arrays(cls, arr) -> "DesiredEvolution":
        """Rebuild from the arrays of :meth:`to_arrays` (a dict or an opened ``.npz``).

        Parameters
        ----------
        arr : mapping
            Name -> array, with the keys :meth:`to_arrays` writes.

        Returns
        -------
        DesiredEvolution
            The fit.

        Examples
        --------
        >>> from importlib import resources
        >>> from walkbmi.control import DesiredEvolution
        >>> arrays = np.load(resources.files("walkbmi.control") / "data" / "orbit_default.npz")
        >>> desired = DesiredEvolution.from_arrays(arrays)  # the packaged orbit's fit
        >>> [desired.q_d[i].breaks[0].round(4) for i in (1, 2, 3)]  # theta at each phase start
        [-0.1428, -0.0345, 0.1556]
        """
        q_d, rate = {}, {}
        for i in (1, 2, 3):
            b = np.asarray(arr[f"qd_breaks_{i}"])
            q_d[i] = PiecewiseChebyshev(b, np.asarray(arr[f"qd_coefs_{i}"]))
            rate[i] = PiecewiseChebyshev(b, np.asarray(arr[f"rate_coefs_{i}"]))
        return cls(q_d, rate, PiecewiseChebyshev(np.asarray(arr["qd_breaks_2"]),
                                                 np.asarray(arr["uA_coefs"])))


def fit_desired(samples: dict, breaks: dict, ankle_index: int) -> DesiredEvolution:
    """Fit the desired evolution to samples of the closed-loop orbit.

    Parameters
    ----------
    samples : dict
        Phase -> dict of ``theta`` (N,), ``q`` (N, 14), ``theta_rate`` (N,) and ``u`` (N, 8),
        samples along the orbit.
    breaks : dict
        Phase -> breakpoints of the pieces (the collocation's interval boundaries in theta,
        where the nominal inputs have kinks).
    ankle_index : int
        Row of ``u`` that is the stance ankle torque (:data:`walkbmi.control.params.ANKLE_INPUT`).

    Returns
    -------
    DesiredEvolution
        ``q_d`` and ``theta_rate`` of each phase, ``u_ankle`` of phase 2.

    Examples
    --------
    Refit the packaged orbit's fit from its own values:

    >>> from importlib import resources
    >>> from walkbmi.control import DesiredEvolution
    >>> arrays = np.load(resources.files("walkbmi.control") / "data" / "orbit_default.npz")
    >>> desired = DesiredEvolution.from_arrays(arrays)  # the packaged orbit's fit
    >>> from walkbmi.control import fit_desired
    >>> th = {i: np.linspace(desired.q_d[i].breaks[0], desired.q_d[i].breaks[-1], 300)
    ...       for i in (1, 2, 3)}
    >>> samples = {i: {"theta": th[i], "q": np.array([desired.q_d[i](t) for t in th[i]]),
    ...                "theta_rate": np.array([desired.theta_rate[i](t)[0] for t in th[i]]),
    ...                "u": np.zeros((300, 8))} for i in (1, 2, 3)}
    >>> samples[2]["u"][:, 3] = [desired.u_ankle(t)[0] for t in th[2]]
    >>> again = fit_desired(samples, {i: desired.q_d[i].breaks for i in (1, 2, 3)}, 3)
    >>> bool(max(np.abs(again.q_d[i](t) - desired.q_d[i](t)).max()
    ...          for i in (1, 2, 3) for t in th[i]) < 1e-12)
    True
    """
    q_d, rate = {}, {}
    for i in (1, 2, 3):
        s = samples[i]
        q_d[i] = fit_piecewise(s["theta"], s["q"], breaks[i])
        rate[i] = fit_piecewise(s["theta"], s["theta_rate"][:, None], breaks[i])
    s = samples[2]
    uA = fit_piecewise(s["theta"], s["u"][:, ankle_index:ankle_index + 1], breaks[2])
    assert q_d[1].dim == N_Q
    return DesiredEvolution(q_d, rate, uA)
