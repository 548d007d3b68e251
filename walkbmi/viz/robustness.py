"""The basin figure of a robustness study: success against perturbation amplitude."""
from __future__ import annotations

import textwrap
from pathlib import Path

from walkbmi.viz.figures import save_figure

_STYLE = {"xi_star": ("xi*", "tab:blue", "o"), "xi0": ("xi0", "tab:orange", "s")}


def robustness_figure(summary: dict, path) -> Path:
    """Success fraction against amplitude (log x) per controller, with 95 % Wilson intervals.

    The title carries the study's contact model (``summary["contact_model"]``): with unilateral
    contacts (the default) a walk ends at its first violated condition; with bilateral contacts
    a success means every contact condition held, checked but not enforced, and the dashed
    lines (a bilateral summary's ``converged_bilateral_<c>``) show the walks that completed and
    converged with their violations ignored.

    Parameters
    ----------
    summary : dict
        :func:`walkbmi.robustness.summarize`'s figures (``amplitudes``, ``success_<c>``,
        ``wilson95_<c>``, ``n``, ``steps``, ``contact_model`` and, from a bilateral study,
        ``converged_bilateral_<c>``).
    path : str or Path
        The PNG to write (folders are created).

    Returns
    -------
    Path
        The file written.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.viz.robustness import robustness_figure
    >>> summary = {"amplitudes": [0.01, 0.02], "success_xi_star": [1.0, 0.5],
    ...            "wilson95_xi_star": [[0.34, 1.0], [0.09, 0.91]], "success_xi0": [0.5, None],
    ...            "wilson95_xi0": [[0.09, 0.91], None], "n": 2, "steps": 5,
    ...            "contact_model": "unilateral: the first violation ends the walk"}
    >>> robustness_figure(summary, Path(tempfile.mkdtemp()) / "basin.png").suffix
    '.png'
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.2))
    ax = fig.add_subplot()
    amplitudes = summary["amplitudes"]
    for shift, (tag, (label, colour, marker)) in zip((0.97, 1.03), _STYLE.items()):
        points = [(a * shift, f, iv) for a, f, iv in zip(amplitudes, summary[f"success_{tag}"],
                                                         summary[f"wilson95_{tag}"])
                  if f is not None]
        if not points:
            continue
        x, y, iv = zip(*points)
        err = [[f - lo for f, (lo, _) in zip(y, iv)], [hi - f for f, (_, hi) in zip(y, iv)]]
        ax.errorbar(x, y, yerr=err, color=colour, marker=marker, capsize=3,
                    label=f"{label}: success")
        loose = summary.get(f"converged_bilateral_{tag}")
        if loose is not None:  # what a bilateral simulator alone would call converged
            pts = [(a * shift, f) for a, f in zip(amplitudes, loose) if f is not None]
            ax.plot(*zip(*pts), color=colour, ls="--", lw=1, marker=marker, mfc="none",
                    label=f"{label}: converged, violations ignored")
    ax.set_xscale("log")
    ax.set_xlim(min(amplitudes) / 1.5, max(amplitudes) * 1.5)
    ax.set_xticks(amplitudes, [f"{a:g}" for a in amplitudes])
    ax.minorticks_off()
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("perturbation amplitude a (rad; rates 10 a rad/s)")
    ax.set_ylabel("success fraction")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(title=f"n = {summary['n']}, {summary['steps']} steps, 95 % Wilson",
              loc="best", fontsize=8, title_fontsize=8)
    ax.set_title("Basin of attraction, xi* vs xi0\n"
                 + textwrap.fill(f"contact: {summary['contact_model']}", 90), fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)
