"""Shared fixtures: the default designs several sizing test files read (each computed once
per test run). The paper's study kinds are registered up front, as the command line and
the first use of a name of the :mod:`ccl_opt` facade do: a test file run alone then sees
the same kinds as the whole suite."""

import pytest

import ccl_opt
import ccl_opt.paper  # noqa: F401  (registers the paper's study kinds)
from ccl_opt.sizing import size_ccl


@pytest.fixture(scope="session")
def paper2_design():
    """``size_ccl(paper_array(2), 2.5)`` with the default options (the global search)."""
    return size_ccl(ccl_opt.paper_array(2), 2.5)


@pytest.fixture(scope="session")
def paper3_run():
    """``size_ccl(paper_array(3), 2.5)`` with the default options, and the progress events
    it handed to its ``progress`` callable (which does not change the design)."""
    seen = []
    d = size_ccl(ccl_opt.paper_array(3), 2.5, progress=seen.append)
    return d, seen


@pytest.fixture(scope="session")
def paper3_design(paper3_run):
    return paper3_run[0]
