"""The documents stay true: the generated study-file reference is current, the README is
short, starts with its two commands, links only to files that exist, and `.ci/run` runs
the README's test command verbatim."""

from __future__ import annotations

import re
from pathlib import Path

from ccl_opt.study.schema.reference import schema_markdown

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def test_study_file_reference_is_current():
    committed = (ROOT / "docs" / "study-files.md").read_text(encoding="utf-8")
    assert committed == schema_markdown() + "\n", (
        "docs/study-files.md is stale: regenerate it with `ccl-opt schema --markdown > docs/study-files.md`")


def test_readme_is_short_and_starts_with_the_two_commands():
    assert len(README.splitlines()) <= 250
    first = README.split("\n## ", 1)[0]
    block = re.search(r"```bash\n(.*?)```", first, re.S).group(1).strip().splitlines()
    assert block == ['python3 -m pip install . && ccl-opt run studies/robust_sizing_n4.yaml',
                     'python3 -m pip install ".[test]" && python3 -m pytest -q']
    assert (ROOT / "studies" / "robust_sizing_n4.yaml").is_file()


def test_ci_runs_the_readme_test_command_verbatim():
    block = re.search(r"```bash\n(.*?)```", README, re.S).group(1).strip().splitlines()
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert block[1] in ci


def test_readme_links_and_paths_exist():
    for target in re.findall(r"\]\(([^)#]+)\)", README):
        assert (ROOT / target).exists(), target
    for path in re.findall(r"`((?:studies|results|docs|benchmarks|tests)/[\w./-]+)`", README):
        if "<" in path or "*" in path:
            continue
        assert (ROOT / path).exists(), path
