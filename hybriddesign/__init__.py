"""hybriddesign: design and energy management of hybrid-electric multirotor UAVs.

A gasoline engine drives a generator; a diode rectifier feeds a DC bus shared with
a LiPo battery (optionally behind buck converters), which supplies the propeller
drives. The physics follows Krznar's PhD thesis (2020); equation numbers in the
docstrings are the thesis'. The rooms (see ``docs/architecture.md``):

- :mod:`hybriddesign.models`: one component's physics each (engine, generator,
  rectifier, battery, converters, bus, propulsor, airframe), on floats, numpy
  arrays and CasADi symbols alike; :mod:`hybriddesign.presets` loads sourced parameter sets.
- :mod:`hybriddesign.powertrain`: battery-only, passive and semi-active power-trains
  assembled into one ODE each, with steady states and linearisation.
- :mod:`hybriddesign.control` and :mod:`hybriddesign.sim`: damping-optimum
  controller design, a discrete PID, closed-loop simulation.
- :mod:`hybriddesign.sizing`: the component catalogue, design evaluation, sizing
  search and Pareto fronts; :mod:`hybriddesign.mission` (mission segments and
  trajectories) is still empty.
- :mod:`hybriddesign.studies` and :mod:`hybriddesign.report`: study configs (TOML),
  the runner, sweeps, result folders and reports; :mod:`hybriddesign.cli` is the
  ``hybriddesign`` command.

Example::

    import hybriddesign
    run = hybriddesign.run_study("studies/quickstart.toml", out="results")
    print(run.path)                      # results/quickstart/<stamp>-<hash>/
    for name, value in run.metrics.items():
        print(name, value)
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

if TYPE_CHECKING:
    from rich.console import Console

    from hybriddesign.studies.runner import Run

__version__ = "0.1.0"


def run_study(
    source: str | Path | Mapping[str, Any],
    out: str | Path | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    quiet: bool = True,
    *,
    executor: str | None = None,
    console: Console | None = None,
) -> Run:
    """Validate and run a study config (TOML path or mapping), write its run folder, return the ``Run``.

    The options are those of :func:`hybriddesign.studies.runner.run_study` (documented
    there): results root, sweep processes or Dask scheduler, quiet, executor, console.
    """
    from hybriddesign.studies.runner import run_study as run

    return run(source, out=out, jobs=jobs, scheduler=scheduler, quiet=quiet, executor=executor, console=console)
