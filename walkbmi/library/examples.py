"""Gaits of the committed libraries, packaged with their orbits and BMI designs.

The committed libraries' rows are in ``figures/library/`` (the default, plain-NLP library) and
``figures/library/human_like/`` (``--human-like``); the gait, orbit, xi* and row of a few speeds
are packaged here (``walkbmi/library/data/speed_<v>/`` and ``human_like_<v>/``): the 0.8 m/s
gait of each (the speed of the paper and of ``walkbmi design``) and each library's least stable
one (its largest rho(A(xi0))). Notebook 09 reads them.
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path


def _data() -> Path:
    return Path(str(resources.files("walkbmi.library") / "data"))


def _prefix(human_like: bool) -> str:
    return "human_like_" if human_like else "speed_"


def example_speeds(human_like: bool = False) -> tuple:
    """Speeds whose gait, orbit and xi* are packaged.

    Parameters
    ----------
    human_like : bool
        Those of the human-like library instead of the default one.

    Returns
    -------
    tuple of float

    Examples
    --------
    >>> from walkbmi.library.examples import example_speeds
    >>> 0.8 in example_speeds(), example_speeds(human_like=True)
    (True, (0.7, 0.8))
    """
    prefix = _prefix(human_like)
    return tuple(sorted(float(p.name[len(prefix):]) for p in _data().glob(f"{prefix}*")
                        if p.is_dir()))


def example_paths(speed: float, human_like: bool = False) -> dict:
    """The packaged files of one speed of a committed library.

    Parameters
    ----------
    speed : float
        One of :func:`example_speeds` (m/s).
    human_like : bool
        Of the human-like library instead of the default one.

    Returns
    -------
    dict
        ``gait``, ``orbit``, ``xi`` (the BMI's xi*; its metadata holds ``rho_history``) and
        ``row`` (the library's row of that speed, JSON).

    Raises
    ------
    ValueError
        If no example of that speed is packaged.

    Examples
    --------
    >>> from walkbmi.library.examples import example_paths
    >>> sorted(p.name for p in example_paths(0.8).values())
    ['gait.npz', 'orbit.npz', 'row.json', 'xi_star.npz']
    """
    folder = _data() / f"{_prefix(human_like)}{speed:.2f}"
    if not folder.is_dir():
        raise ValueError(f"no packaged example at {speed} m/s; packaged: "
                         f"{example_speeds(human_like)}")
    return {"gait": folder / "gait.npz", "orbit": folder / "orbit.npz",
            "xi": folder / "xi_star.npz", "row": folder / "row.json"}
