"""The stage registry: what each pipeline stage reads, writes and accepts, declared once.

:mod:`walkbmi.stages` declares its stages here (:data:`walkbmi.stages.STAGES`); the command
line builds one subcommand per stage from the declaration, and ``walkbmi design`` runs the
stages marked ``in_design`` in their order, reusing those already finished in the output
folder (:meth:`Stage.finished`).

An option's default is read from the stage function's signature, so the function is the one
place where it is written.
"""
from __future__ import annotations

import inspect
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

#: ``Option.default`` when the default comes from the stage function's signature
FROM_SIGNATURE = object()


@dataclass(frozen=True)
class Option:
    """One command-line option of a stage.

    Parameters
    ----------
    flag : str
        The option, e.g. ``"--rho-target"``.
    dest : str
        The stage function's keyword that receives the value (or a key that the stage's
        ``adapt`` consumes).
    help : str
        Help text; argparse expands ``%(default)s``.
    type : callable or None
        Converts the command-line string; None for flags (``action``).
    action : str or None
        ``"store_true"`` or ``"store_false"`` for flags.
    default : object
        :data:`FROM_SIGNATURE` (the stage function's default for ``dest``) or a value.

    Examples
    --------
    >>> from walkbmi.registry import FROM_SIGNATURE, Option
    >>> option = Option("--rho-target", "rho_target", "stop at this rho (default %(default)s)",
    ...                 type=float)
    >>> option.default is FROM_SIGNATURE
    True
    """

    flag: str
    dest: str
    help: str
    type: Callable | None = None
    action: str | None = None
    default: Any = FROM_SIGNATURE

    def default_for(self, run: Callable) -> Any:
        """The option's default: its own, or that of ``run``'s parameter ``dest``.

        Parameters
        ----------
        run : callable
            The stage function.

        Returns
        -------
        object
            ``default`` unless it is :data:`FROM_SIGNATURE`, else ``run``'s default for ``dest``.

        Raises
        ------
        TypeError
            If the default comes from the signature and ``run`` has no such parameter.

        Examples
        --------
        >>> from walkbmi.registry import Option
        >>> def count(out, data=None, n=3):
        ...     return {"n": n}
        >>> Option("--n", "n", "how far").default_for(count)
        3
        >>> Option("--n", "n", "how far", default=5).default_for(count)
        5
        """
        if self.default is not FROM_SIGNATURE:
            return self.default
        params = inspect.signature(run).parameters
        if self.dest not in params or params[self.dest].default is inspect.Parameter.empty:
            raise TypeError(f"{run.__name__} has no keyword {self.dest!r} with a default")
        return params[self.dest].default


@dataclass(frozen=True)
class Stage:
    """A pipeline stage.

    Parameters
    ----------
    name : str
        Its subcommand (``walkbmi <name>``) and the stem of its JSON summary ``<name>.json``.
    help : str
        One line for ``walkbmi --help``.
    run : callable
        ``run(out, [data=...,] [<log>=...,] **options) -> dict`` (the summary).
    inputs : tuple of str
        Files it reads from the output folder (most fall back to the packaged artifacts).
    outputs : tuple of str
        Files it writes there, the summary first when it writes one.
    options : tuple of Option
        Its command-line options beyond ``--out``, ``--json`` and ``--data``.
    done : str or None
        The output whose presence, with the summary, marks the stage finished; None: the stage
        runs every time (a check that does not force later stages to rerun).
    check : callable or None
        ``check(out, data)`` raises if the finished stage's artifacts in ``out`` are unusable
        (e.g. made for another model); then :meth:`finished` says it must be recomputed.
    log : str or None
        Keyword of ``run`` that receives a one-line message callback.
    uses_data : bool
        Whether it takes ``--data`` (the model data file).
    default_out : Path
        Default of ``--out``.
    in_design : bool
        Whether ``walkbmi design`` runs it.
    adapt : callable or None
        Turns the parsed option values (a dict by ``dest``) into ``run``'s keywords.

    Examples
    --------
    >>> import tempfile
    >>> from walkbmi.registry import Option, Stage
    >>> stage = Stage("count", "count to n", lambda out, data=None, n=3: {"n": n},
    ...               options=(Option("--n", "n", "how far", type=int),))
    >>> stage(tempfile.mkdtemp(), n=5)
    {'n': 5}
    """

    name: str
    help: str
    run: Callable[..., dict]
    inputs: tuple = ()
    outputs: tuple = ()
    options: tuple = ()
    done: str | None = None
    check: Callable | None = None
    log: str | None = None
    uses_data: bool = True
    default_out: Path = Path("out")
    in_design: bool = True
    adapt: Callable[[dict], dict] | None = field(default=None, compare=False)

    def __call__(self, out: Path, data=None, log=None, **options) -> dict:
        """Run the stage with ``options`` (its keywords after ``adapt``)."""
        kwargs = dict(options)
        if self.uses_data:
            kwargs["data"] = data
        if self.log is not None and log is not None:
            kwargs[self.log] = log
        return self.run(Path(out), **kwargs)

    def finished(self, out: Path, data=None) -> dict | None:
        """The saved summary of this stage in ``out`` if it is finished and usable, else None.

        Finished means that the ``done`` output and the summary exist in ``out`` and that ``check``
        accepts the artifacts for the model of ``data``.

        Parameters
        ----------
        out : Path
            The output folder.
        data : str or Path, optional
            The model data file (None: the packaged one), passed to ``check``.

        Returns
        -------
        dict or None
            The summary read from ``<out>/<name>.json``, or None when the stage must run.

        Examples
        --------
        >>> import json, tempfile
        >>> from pathlib import Path
        >>> from walkbmi.registry import Stage
        >>> stage = Stage("count", "count to n", lambda out, data=None, n=3: {"n": n},
        ...               outputs=("count.json",), done="count.json")
        >>> out = Path(tempfile.mkdtemp())
        >>> print(stage.finished(out))
        None
        >>> _ = (out / "count.json").write_text(json.dumps(stage(out, n=4)))
        >>> stage.finished(out)
        {'n': 4}
        """
        out = Path(out)
        summary = out / summary_file(self.name)
        if self.done is None or not (out / self.done).exists() or not summary.exists():
            return None
        if self.check is not None:
            try:
                self.check(out, data)
            except Exception:  # noqa: BLE001 - anything unusable is simply recomputed
                return None
        return json.loads(summary.read_text())

    def keywords(self, values: dict) -> dict:
        """``run``'s keywords from the parsed option values (by ``Option.dest``).

        Parameters
        ----------
        values : dict
            Parsed values by ``dest`` (entries for other options are ignored).

        Returns
        -------
        dict
            The keywords, after ``adapt`` when the stage has one.

        Examples
        --------
        >>> from walkbmi.registry import Option, Stage
        >>> stage = Stage("count", "count to n", lambda out, data=None, n=3: {"n": n},
        ...               options=(Option("--n", "n", "how far", type=int),),
        ...               adapt=lambda v: {"n": 2 * v["n"]})
        >>> stage.keywords({"n": 4, "out": "elsewhere"})
        {'n': 8}
        """
        values = {o.dest: values[o.dest] for o in self.options}
        return self.adapt(values) if self.adapt is not None else values


def summary_file(name: str) -> str:
    """The file name of stage ``name``'s JSON summary in the output folder.

    Parameters
    ----------
    name : str
        The stage's name.

    Returns
    -------
    str
        ``"<name>.json"``.

    Examples
    --------
    >>> from walkbmi.registry import summary_file
    >>> summary_file("bmi")
    'bmi.json'
    """
    return f"{name}.json"


def design_order(stages: dict) -> tuple:
    """The names of the stages ``walkbmi design`` runs, in registry order.

    Parameters
    ----------
    stages : dict
        Name -> :class:`Stage` (:data:`walkbmi.stages.STAGES`).

    Returns
    -------
    tuple of str
        The names of the stages with ``in_design``.

    Examples
    --------
    >>> from walkbmi.stages import STAGES
    >>> from walkbmi.registry import design_order
    >>> design_order(STAGES)
    ('model', 'gait', 'orbit', 'poincare', 'bmi', 'simulate', 'replay')
    """
    return tuple(name for name, s in stages.items() if s.in_design)
