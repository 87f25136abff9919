"""make bench credits its figures to a commit only where the code is that commit's."""
import subprocess

import benchmarks.__main__ as bench


def _git(repo, *args):
    subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=repo, check=True,
                   capture_output=True)


def test_commit_marks_uncommitted_code_but_not_reports(tmp_path, monkeypatch):
    (tmp_path / "benchmarks").mkdir()
    (tmp_path / "reports").mkdir()
    (tmp_path / "code.py").write_text("a = 1\n")
    (tmp_path / "reports" / "performance.md").write_text("old\n")
    _git(tmp_path, "init", "-q")
    _git(tmp_path, "add", ".")
    _git(tmp_path, "commit", "-qm", "c")
    monkeypatch.setattr(bench, "HERE", tmp_path / "benchmarks")
    head = bench._commit()
    assert len(head) >= 7 and "uncommitted" not in head
    (tmp_path / "reports" / "performance.md").write_text("new\n")
    assert bench._commit() == head
    (tmp_path / "code.py").write_text("a = 2\n")
    assert bench._commit() == head + " + uncommitted changes"
