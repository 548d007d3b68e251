"""The worker side of a distributed study: a Dask worker plugin that holds the study's context.

:class:`StudyPlugin` carries a :class:`walkbmi.robustness.distributed.ContextSpec` (paths,
hashes and the :class:`~walkbmi.robustness.study.Study`: a few hundred bytes) to every worker,
including those that join or are restarted later (the scheduler keeps the plugin), and builds
the :class:`~walkbmi.robustness.runner.StudyContext` there once, off the worker's event loop.
:func:`run_task` is the task: it receives only the sample and the plugin's name.

This module imports ``distributed`` at the top (a plugin must subclass ``WorkerPlugin``); the
rest of :mod:`walkbmi.robustness` imports it only when a Dask map is opened.
"""
from __future__ import annotations

import asyncio
import uuid

from distributed import WorkerPlugin, get_worker

from walkbmi.robustness.distributed import context_for
from walkbmi.robustness.runner import run_sample


class StudyPlugin(WorkerPlugin):
    """Builds the study's context on each worker when the worker starts (or joins).

    Parameters
    ----------
    spec : walkbmi.robustness.distributed.ContextSpec
        What the context is made of.

    Examples
    --------
    >>> from walkbmi.robustness import ContextSpec, Study
    >>> from walkbmi.robustness.worker import StudyPlugin
    >>> plugin = StudyPlugin(ContextSpec.describe(Study(n=1, steps=1)))
    >>> plugin.name.startswith("walkbmi-study-")
    True
    """

    def __init__(self, spec):
        self.spec = spec
        # one name per map: two clients running the same study on one cluster do not
        # unregister each other's plugin (the context cache is shared by spec, in each process)
        self.name = f"walkbmi-study-{spec.digest}-{uuid.uuid4().hex[:8]}"

    async def setup(self, worker) -> None:
        """Build the context in a thread, so the worker keeps answering the scheduler.

        Parameters
        ----------
        worker : distributed.Worker
            The worker (unused: the context is cached per process).

        Examples
        --------
        Dask calls it on each worker (``Client.register_plugin``):

        >>> client.register_plugin(StudyPlugin(spec))                     # doctest: +SKIP
        """
        await asyncio.get_running_loop().run_in_executor(None, context_for, self.spec)


def run_task(sample, plugin_name: str) -> dict:
    """One Dask task: the row of ``sample``, with the context of the worker's plugin.

    Parameters
    ----------
    sample : walkbmi.robustness.Sample
        The sample (controller, amplitude, index, seed).
    plugin_name : str
        The :attr:`StudyPlugin.name` registered on the worker.

    Returns
    -------
    dict
        :func:`walkbmi.robustness.run_sample`'s row.

    Examples
    --------
    Runs on a worker only (it reads the worker's plugin):

    >>> from walkbmi.robustness.worker import run_task
    >>> run_task(sample, "walkbmi-study-0123456789abcdef")    # doctest: +SKIP
    """
    spec = get_worker().plugins[plugin_name].spec
    return run_sample(context_for(spec), sample)
