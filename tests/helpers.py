"""Shared test helpers."""

from __future__ import annotations

import dataclasses

from ccl_opt.study import registry


def patch_runner(monkeypatch, kind: str, runner) -> None:
    """Replace the runner of study ``kind`` for one test (undone by ``monkeypatch``)."""
    monkeypatch.setitem(registry._KINDS, kind, dataclasses.replace(registry.lookup(kind), runner=runner))
