"""The desired evolution one Chebyshev piece at a time: the compiled closed loop's input.

A phase's desired evolution is piecewise Chebyshev in ``theta``. Written as one expression over
all pieces (:meth:`walkbmi.control.DesiredEvolution.symbolic`), the piece is chosen by ``if_else``
on ``theta``: about 1 700 selections per phase, which the C compiler must also get through.
Here the closed loop is built on *one* piece with symbolic coefficients instead; the caller
passes the coefficients of the piece that holds ``theta`` (:meth:`PhasePieces.values_at`, the
same piece ``if_else`` picks), so

* the generated C is the same for every piece, every fit and every gait of the structure (it
  depends on the Chebyshev degree and the dimensions only), and
* a fixed-step integrator can hold one piece across a step (:class:`walkbmi.control.Rollout`:
  no stage of a step evaluates the next piece).
"""
from __future__ import annotations

from bisect import bisect_right

import casadi as ca
import numpy as np

from walkbmi.control.desired import DesiredEvolution
from walkbmi.control.phasing import THETA_INDEX


class SymbolicPiece:
    """One Chebyshev piece of a :class:`walkbmi.control.PiecewiseChebyshev` with symbolic
    breakpoints and coefficients, called like it (``piece(th, order)``), so that
    :class:`walkbmi.control.ClosedLoop` builds its controllers on it.

    Parameters
    ----------
    name : str
        Prefix of the symbols.
    degree : int
        The Chebyshev degree.
    dim : int
        The number of components.
    orders : tuple of int
        The derivative orders that get their own (pre-differentiated) coefficients.

    Examples
    --------
    >>> import numpy as np
    >>> from walkbmi.control.desired import PiecewiseChebyshev
    >>> from walkbmi.control.pieces import SymbolicPiece
    >>> pw = PiecewiseChebyshev(np.array([0.0, 1.0, 2.0]), np.arange(12.0).reshape(2, 3, 2))
    >>> piece = SymbolicPiece("q", 2, 2, (0, 1))
    >>> f = ca.Function("f", [ca.vertcat(*piece.symbols())], [piece(ca.DM(1.5), 1)])
    >>> bool(np.allclose(np.ravel(f(SymbolicPiece.values(pw, 1, (0, 1)))), pw(1.5, 1)))
    True
    """

    def __init__(self, name, degree, dim, orders):
        self.lo, self.hi = ca.SX.sym(f"{name}_lo"), ca.SX.sym(f"{name}_hi")
        self.c = {o: ca.SX.sym(f"{name}_c{o}", degree + 1, dim) for o in orders}
        self.dim = dim

    def symbols(self):
        """The symbols, in the order of :meth:`values`.

        Returns
        -------
        list of casadi.SX
        """
        return [self.lo, self.hi, *(ca.vec(self.c[o]) for o in sorted(self.c))]

    def __call__(self, th, order=0):
        c = self.c[order]
        s = (2 * th - (self.lo + self.hi)) / (self.hi - self.lo)
        b1 = b2 = ca.SX.zeros(self.dim, 1)
        for k in range(c.shape[0] - 1, 0, -1):  # Clenshaw, as PiecewiseChebyshev
            b1, b2 = 2 * s * b1 - b2 + c[k, :].T, b1
        return s * b1 - b2 + c[0, :].T

    @staticmethod
    def values(pw, k, orders):
        """The numbers for the symbols of piece ``k`` of ``pw`` (derivative series scaled).

        Parameters
        ----------
        pw : walkbmi.control.PiecewiseChebyshev
        k : int
            The piece.
        orders : tuple of int
            As the piece's.

        Returns
        -------
        numpy.ndarray
            Breakpoints, then each order's coefficients (column-major, zero-padded).
        """
        a, b = pw.breaks[k], pw.breaks[k + 1]
        out = [np.array([a, b])]
        for o in sorted(orders):
            c = pw.coefs[k]
            if o:
                c = np.polynomial.chebyshev.chebder(c, o, axis=0) * (2 / (b - a)) ** o
            padded = np.zeros_like(pw.coefs[k])
            padded[:c.shape[0]] = c
            out.append(padded.ravel(order="F"))
        return np.concatenate(out)


class PhasePieces:
    """Phase ``i``'s desired evolution as one symbolic piece, and every piece's values.

    Parameters
    ----------
    desired : walkbmi.control.DesiredEvolution
        The fit.
    i : int
        The phase.

    Attributes
    ----------
    one : walkbmi.control.DesiredEvolution
        The desired evolution of one symbolic piece (``q_d`` in every phase, and the rate and
        ``u_A*`` in phase 2, the only phase that uses them).
    symbol : casadi.SX
        Its symbols, one column.
    values : list of numpy.ndarray
        The numbers for :attr:`symbol` of each piece.
    breaks : numpy.ndarray
        The phase's breakpoints in ``theta``.

    Examples
    --------
    The piece at a state is the one ``if_else`` picks: ``theta`` on a breakpoint belongs to the
    piece that starts there.

    >>> from walkbmi.control import PhasePieces
    >>> from walkbmi.control.phasing import THETA_INDEX
    >>> pieces = PhasePieces(orbit.desired, 2)
    >>> x = orbit.x_star.copy()
    >>> x[THETA_INDEX] = pieces.breaks[3]
    >>> pieces.index(x), len(pieces.values) == len(pieces.breaks) - 1
    (3, True)
    """

    def __init__(self, desired: DesiredEvolution, i: int):
        degree = desired.q_d[i].coefs.shape[1] - 1
        q_d = SymbolicPiece("q_d", degree, desired.q_d[i].dim, (0, 1, 2))
        rate = SymbolicPiece("rate", degree, 1, (0,))
        u_ankle = SymbolicPiece("u_ankle", degree, 1, (0,))
        self.one = DesiredEvolution({j: q_d for j in (1, 2, 3)}, {j: rate for j in (1, 2, 3)},
                                    u_ankle)
        syms = q_d.symbols() + (rate.symbols() + u_ankle.symbols() if i == 2 else [])
        self.symbol = ca.vertcat(*syms)
        self.breaks = np.asarray(desired.q_d[i].breaks, dtype=float)
        self.values = []
        for k in range(len(self.breaks) - 1):
            parts = [SymbolicPiece.values(desired.q_d[i], k, (0, 1, 2))]
            if i == 2:
                parts += [SymbolicPiece.values(desired.theta_rate[i], k, (0,)),
                          SymbolicPiece.values(desired.u_ankle, k, (0,))]
            self.values.append(np.concatenate(parts))
        self._interior = [float(b) for b in self.breaks[1:-1]]  # bisect: a call per rhs

    def index(self, x) -> int:
        """The piece holding the state's ``theta`` (the end pieces extrapolate).

        Parameters
        ----------
        x : array_like (28,)
            A state.

        Returns
        -------
        int

        Examples
        --------
        >>> from walkbmi.control import PhasePieces
        >>> from walkbmi.control.phasing import THETA_INDEX
        >>> pieces = PhasePieces(orbit.desired, 1)
        >>> x = orbit.x_star.copy()
        >>> x[THETA_INDEX] = pieces.breaks[0] - 1.0     # before the first piece: it extrapolates
        >>> pieces.index(x)
        0
        """
        return bisect_right(self._interior, x[THETA_INDEX])

    def values_at(self, x) -> np.ndarray:
        """The values of the piece holding the state's ``theta``.

        Parameters
        ----------
        x : array_like (28,)
            A state.

        Returns
        -------
        numpy.ndarray

        Examples
        --------
        >>> from walkbmi.control import PhasePieces
        >>> from walkbmi.control.phasing import THETA_INDEX
        >>> pieces = PhasePieces(orbit.desired, 3)
        >>> x = orbit.x_star.copy()
        >>> x[THETA_INDEX] = pieces.breaks[2:4].mean()
        >>> lo, hi = pieces.values_at(x)[:2]                # the piece's own breakpoints
        >>> bool(lo == pieces.breaks[2] and hi == pieces.breaks[3])
        True
        """
        return self.values[self.index(x)]
