"""The figure of a robustness study: success against the disturbance's amplitude."""
from __future__ import annotations

import textwrap
from pathlib import Path

from walkbmi.viz.figures import save_figure

_STYLE = {"xi_star": ("xi*", "tab:blue", "o"), "xi0": ("xi0", "tab:orange", "s")}
#: the title of each kind of study
_TITLES = {"basin": "Basin of attraction", "terrain": "Uneven ground",
           "push": "Pushes on the torso"}


def robustness_figure(summary: dict, path) -> Path:
    """Success fraction against amplitude per controller, with 95 % Wilson intervals.

    The x axis is logarithmic, or symmetric-logarithmic when the ladder has a 0 rung (the
    undisturbed reference of a terrain or push study); its label is the study's amplitude and
    unit (``summary["amplitude"]``, ``summary["unit"]``; a summary without them is a basin).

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
    positive = [a for a in amplitudes if a > 0]
    if len(positive) < len(amplitudes):  # a 0 rung: linear near 0, logarithmic beyond
        ax.set_xscale("symlog", linthresh=min(positive) if positive else 1.0)
        ax.set_xlim(-min(positive or [1.0]) / 2, max(amplitudes) * 1.5)
    else:
        ax.set_xscale("log")
        ax.set_xlim(min(amplitudes) / 1.5, max(amplitudes) * 1.5)
    ax.set_xticks(amplitudes, [f"{a:g}" for a in amplitudes])
    ax.minorticks_off()
    ax.set_ylim(-0.03, 1.03)
    kind = summary.get("study", "basin")
    if "amplitude" in summary:
        ax.set_xlabel(textwrap.fill(f"{summary['amplitude']} ({summary['unit']})", 70))
    else:
        ax.set_xlabel("perturbation amplitude a (rad; rates 10 a rad/s)")
    ax.set_ylabel("success fraction")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(title=f"n = {summary['n']}, {summary['steps']} steps, 95 % Wilson",
              loc="best", fontsize=8, title_fontsize=8)
    ax.set_title(f"{_TITLES.get(kind, kind)}, xi* vs xi0\n"
                 + textwrap.fill(f"contact: {summary['contact_model']}", 90), fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)
