"""Results paths that cannot be written: an unwritable ``out`` (/proc), a
parent that cannot be created, a file in the way, an ``out`` that is a file, and a full
disk (the writer raising ENOSPC) each end in exit 2 with one line naming the path and
the cause, no temporary folder left and the previous results intact. A missing parent
that can be created is created."""

import errno
import subprocess
import sys

import pytest
import yaml

from ccl_opt.cli import main
from ccl_opt.study.output import folders
from tests.survive_helpers import ROOT, env, folder_digest


def ideal_study(tmp_path, out, name="ideal_p"):
    d = {"name": name, "kind": "ideal", "array": {"paper": {"n": 3}}, "out": str(out)}
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False), encoding="utf-8")
    return p


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize("out, cause", [("/proc/ccl_opt_x", "No such file or directory"),
                                        ("/proc/ccl_opt_missing/x", "No such file or directory")])
def test_unwritable_out_is_bad_input(tmp_path, capsys, out, cause):
    assert main(["run", str(ideal_study(tmp_path, out))]) == 2
    line = _one_line(capsys)
    assert out in line and cause in line and "Traceback" not in line


def test_a_file_in_the_way(tmp_path, capsys):
    (tmp_path / "blocker").write_text("x")
    out = tmp_path / "blocker" / "sub"
    assert main(["run", str(ideal_study(tmp_path, out))]) == 2
    line = _one_line(capsys)
    assert str(out) in line and ("Not a directory" in line or "File exists" in line)
    assert main(["run", str(ideal_study(tmp_path, tmp_path / "blocker"))]) == 2
    assert "exists and is not a folder" in _one_line(capsys)


def test_a_missing_parent_is_created(tmp_path, capsys):
    out = tmp_path / "a" / "b" / "c"
    assert main(["run", str(ideal_study(tmp_path, out))]) == 0
    assert (out / "summary.csv").is_file()


def test_full_disk_is_bad_input_and_keeps_the_old_results(tmp_path, capsys, monkeypatch):
    out = tmp_path / "results" / "ideal_p"
    p = ideal_study(tmp_path, out)
    assert main(["run", str(p)]) == 0
    before = folder_digest(out)
    capsys.readouterr()

    def full(self, name, df):
        raise OSError(errno.ENOSPC, "No space left on device", str(self.tmp / name))

    monkeypatch.setattr(folders.ResultsFolder, "write_csv", full)
    assert main(["run", str(p)]) == 2
    line = _one_line(capsys)
    assert "No space left on device" in line and "summary.csv" in line and str(out) in line
    assert folder_digest(out) == before
    assert [f.name for f in out.parent.iterdir()] == ["ideal_p"]


def test_proc_out_from_the_command_line(tmp_path):
    """The case measured on main (exit 3, FileNotFoundError): now exit 2, one line."""
    p = ideal_study(tmp_path, "/proc/x")
    r = subprocess.run([sys.executable, "-m", "ccl_opt", "run", str(p)], cwd=ROOT, env=env(), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "/proc/x" in r.stderr and "FileNotFoundError" not in r.stderr
