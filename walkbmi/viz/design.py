"""Figures of a design for the ground: the BMI's admissibility screen per iterate, and the
first-order admissibility rows that bind over a set of section errors.

The rows are :class:`walkbmi.poincare.ContactRows` (``g(z) ~ value + gradient @ z``); a row
*binds* for a section error ``z`` when ``|gradient @ z|`` is a large fraction of its slack
``value`` (at 1 the first-order model puts the condition on its limit).
"""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np


def binding_rows(rows, errors, k: int = 8, keep=None):
    """The ``k`` rows with the largest first-order use of their slack over ``errors``.

    Parameters
    ----------
    rows : walkbmi.poincare.ContactRows
        The rows (``value`` (m,), ``gradient`` (m, 21)).
    errors : array_like, shape (21, s)
        Section errors (columns), e.g.
        :meth:`walkbmi.robustness.AdmissibilityScreen.section_errors`.
    k : int
        How many rows to return.
    keep : callable, optional
        ``keep(j) -> bool``: rows to consider (default: every row with positive slack).

    Returns
    -------
    index : ndarray of int, shape (k,)
        Row indices, most binding first.
    use : ndarray, shape (k,)
        ``max_s |gradient_j @ z_s| / value_j`` of those rows.

    Examples
    --------
    >>> import numpy as np
    >>> from types import SimpleNamespace
    >>> from walkbmi.viz import binding_rows
    >>> rows = SimpleNamespace(value=np.array([1.0, 0.1, 0.0]),
    ...                        gradient=np.array([[1.0] + [0] * 20, [0, 1.0] + [0] * 19,
    ...                                           [1.0] * 21]))
    >>> Z = np.zeros((21, 2)); Z[0, 0], Z[1, 1] = 0.5, -0.05
    >>> index, use = binding_rows(rows, Z, k=2)
    >>> index.tolist(), np.round(use, 3).tolist()
    ([0, 1], [0.5, 0.5])
    """
    value = np.asarray(rows.value, dtype=float)
    spread = np.abs(np.asarray(rows.gradient, dtype=float) @ np.asarray(errors, dtype=float))
    use = np.full(value.shape, -np.inf)
    ok = value > 0
    use[ok] = spread[ok].max(axis=1) / value[ok]
    if keep is not None:
        use[[j for j in range(len(value)) if not keep(j)]] = -np.inf
    index = np.argsort(-use, kind="stable")[:k]
    index = index[np.isfinite(use[index])]
    return index, use[index]


def binding_rows_figure(cases: dict, k: int = 8, keep=None):
    """Horizontal bars of the most binding rows of the first case, for every case.

    Parameters
    ----------
    cases : dict
        Label -> ``(rows, errors)`` (see :func:`binding_rows`); the rows of every case must
        be the same conditions (the same orbit), e.g. one :class:`ContactLinearization`'s rows
        at two ``xi``.
    k : int
        Rows shown (the first case's most binding).
    keep : callable, optional
        As in :func:`binding_rows`.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import numpy as np
    >>> from types import SimpleNamespace
    >>> from walkbmi.viz import binding_rows_figure
    >>> rows = SimpleNamespace(value=np.array([1.0, 0.1]),
    ...                        gradient=np.eye(2, 21), label=lambda j: f"row {j}")
    >>> fig = binding_rows_figure({"a": (rows, np.full((21, 1), 0.01))}, k=2)
    >>> [t.get_text() for t in fig.axes[0].get_yticklabels()]
    ['row 1', 'row 0']
    """
    (first_rows, first_errors), *_ = cases.values()
    index, _ = binding_rows(first_rows, first_errors, k, keep)
    fig, ax = plt.subplots(figsize=(9, 0.45 * len(index) + 1.5))
    height = 0.8 / len(cases)
    y = np.arange(len(index))
    for c, (label, (rows, errors)) in enumerate(cases.items()):
        value = np.asarray(rows.value, dtype=float)[index]
        spread = np.abs(np.asarray(rows.gradient, dtype=float)[index]
                        @ np.asarray(errors, dtype=float)).max(axis=1)
        ax.barh(y + (c - (len(cases) - 1) / 2) * height, spread / value, height, label=label)
    ax.axvline(1.0, color="r", ls="--", lw=0.8, label="first order at the limit")
    ax.set_yticks(y, [first_rows.label(j) for j in index], fontsize=8)
    ax.invert_yaxis()
    ax.set(xlabel=r"$\max_s |\nabla g_j \cdot z_s|$ / slack $g_j$",
           title="most binding first-order admissibility rows")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def screen_history_figure(hist):
    """Spectral radius and the screen's admissible success per BMI iterate, rejected steps marked.

    Parameters
    ----------
    hist : walkbmi.bmi.BMIHistory
        A run's history (``rho``, ``admissible_rate``, ``rejected`` as
        ``(iteration, eta_max, rho_true, ...)`` entries, a fourth entry, where recorded,
        being the rejected iterate's admissible success).

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from walkbmi.viz import screen_history_figure
    >>> hist = SimpleNamespace(rho=[0.97, 0.92], admissible_rate=[0.6, 0.7],
    ...                        rejected=[(2, 16.0, 0.8, 0.5)])
    >>> fig = screen_history_figure(hist)
    >>> len(fig.axes)
    2
    """
    fig, (ax_rho, ax_rate) = plt.subplots(1, 2, figsize=(11, 3.8))
    it = np.arange(len(hist.rho))
    ax_rho.plot(it, hist.rho, "o-", label="accepted iterates")
    rate = list(getattr(hist, "admissible_rate", []) or [])
    if rate:
        ax_rate.plot(np.arange(len(rate)), rate, "o-", label="accepted iterates")
    rejected = list(getattr(hist, "rejected", []) or [])
    if rejected:
        ax_rho.plot([r[0] for r in rejected], [r[2] for r in rejected], "x", color="r",
                    ms=8, label="refused steps")
        with_rate = [r for r in rejected if len(r) > 3 and r[3] is not None]
        if with_rate:
            ax_rate.plot([r[0] for r in with_rate], [r[3] for r in with_rate], "x",
                         color="r", ms=8, label="refused steps")
    ax_rho.set(xlabel=r"iteration $\ell$", ylabel=r"$\rho(A(\xi))$", title="spectral radius")
    ax_rate.set(xlabel=r"iteration $\ell$", ylabel="admissible success",
                title="admissibility screen", ylim=(-0.05, 1.05))
    for ax in (ax_rho, ax_rate):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
