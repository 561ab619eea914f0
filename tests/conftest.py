"""Shared fixtures: the default designs several sizing test files read (each computed once
per test run)."""

import pytest

import ccl_opt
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
