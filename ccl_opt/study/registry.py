"""The registry of study kinds: for each ``kind`` of a study file, its schema model, its
runner and its plotter.

A leaf of the study layer (it imports nothing of ccl_opt), so that the schema, the
execution and the output modules can all look a kind up without importing each other.
Kinds register themselves where they are defined: the design studies in
:mod:`ccl_opt.study.execution.runners`, the paper's reproductions in :mod:`ccl_opt.paper`.
Nothing here imports a runner: the first use of a name of the :mod:`ccl_opt` facade, or the
command line, loads both.

A runner ``runner(study, results_folder) -> list[str]`` writes its files into the
temporary results folder and returns the criteria the study failed (empty: passed).
A plotter ``plotter(folder, study) -> list[str]`` draws the PNGs of a finished folder
from its CSVs and returns their names. A reporter ``reporter(folder, study, meta) ->
list[tuple[str, str]]`` gives the kind's sections of report.html as (title, HTML body)
pairs (:mod:`ccl_opt.study.output.report`; None: the generic report only).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

Runner = Callable[[Any, Any], list[str]]
Plotter = Callable[[Any, Any], list[str]]
Reporter = Callable[[Any, Any, dict], list[tuple[str, str]]]


@dataclass(frozen=True)
class Kind:
    """One study kind: ``name`` (the ``kind:`` of a study file), its pydantic ``model``,
    its ``runner``, its ``plotter`` (None: no PNGs) and its ``reporter`` (None: the
    generic report)."""

    name: str
    model: type
    runner: Runner
    plotter: Plotter | None = None
    reporter: Reporter | None = None


_KINDS: dict[str, Kind] = {}


def kind_name(model: type) -> str:
    """The ``kind`` literal of a study model (``kind: Literal["size"]``)."""
    return model.model_fields["kind"].annotation.__args__[0]


def register(model: type, plotter: Plotter | None = None, reporter: Reporter | None = None) -> Callable[[Runner], Runner]:
    """Decorator of a runner: register it, with its study ``model``, ``plotter`` and
    ``reporter``."""

    def deco(fn: Runner) -> Runner:
        name = kind_name(model)
        _KINDS[name] = Kind(name, model, fn, plotter, reporter)
        return fn

    return deco


def kinds() -> dict[str, Kind]:
    """Every registered kind, in registration order."""
    return dict(_KINDS)


def models() -> dict[str, type]:
    """kind -> study model, in registration order."""
    return {k: v.model for k, v in _KINDS.items()}


def lookup(name: str) -> Kind | None:
    return _KINDS.get(name)
