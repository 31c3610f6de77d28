"""training.strip_history: old binaries leave the history, the tip and the sources stay."""

import subprocess
from pathlib import Path

import pytest

from training.strip_history import main


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), "-c", "user.name=t", "-c",
                           "user.email=t@example.com", *args],
                          check=True, capture_output=True, text=True).stdout


def _commit(repo: Path, files: dict[str, bytes | None], message: str) -> None:
    for name, data in files.items():
        path = repo / name
        if data is None:
            _git(repo, "rm", "-q", name)
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        _git(repo, "add", name)
    _git(repo, "commit", "-q", "-m", message)


@pytest.fixture
def repo(tmp_path: Path) -> Path:
    """Source edited in every commit, weights retrained, a figure regenerated, a big file
    added then removed, and a commit that only touched the weights."""
    repo = tmp_path / "proj"
    repo.mkdir()
    _git(repo, "init", "-q", "-b", "main")
    _commit(repo, {"src/a.py": b"x = 1\n", "pkg/weights/m.pt": b"w1" * 600,
                   "docs/fig.png": b"f1" * 100}, "Add the model")
    _commit(repo, {"src/a.py": b"x = 2\n", "pkg/weights/m.pt": b"w2" * 600}, "Train more")
    _commit(repo, {"docs/fig.png": b"fm" * 100}, "Redraw the figure")
    _commit(repo, {"pkg/weights/m.pt": b"w3" * 600}, "Ship v3")
    _commit(repo, {"data/big.bin": b"b" * 3000, "docs/fig.png": b"f2" * 100,
                   "src/a.py": b"x = 3\n"}, "Add data")
    _commit(repo, {"data/big.bin": None, "src/b.py": b"y = 1\n"}, "Drop data")
    return repo


def _blob_exists(repo: Path, oid: str) -> bool:
    return subprocess.run(["git", "-C", str(repo), "cat-file", "-e", oid]).returncode == 0


def test_dry_run_lists_and_changes_nothing(repo, capsys):
    head = _git(repo, "rev-parse", "HEAD")
    main(["--repo", str(repo), "--max-size", "2K"])
    out = capsys.readouterr().out
    assert "2 version(s)  pkg/weights/m.pt" in out
    assert "1 version(s)  data/big.bin" in out and "2 version(s)  docs/fig.png" in out
    assert "dry run" in out
    assert _git(repo, "rev-parse", "HEAD") == head


def test_apply_strips_past_binaries_and_keeps_tip_and_sources(repo, tmp_path, capsys):
    tree = _git(repo, "rev-parse", "HEAD^{tree}")
    old_weights = [_git(repo, "rev-parse", f"HEAD~{n}:pkg/weights/m.pt").strip()
                   for n in (4, 5)]
    old_big = _git(repo, "rev-parse", "HEAD~1:data/big.bin").strip()
    sources = _git(repo, "log", "--format=%s", "--", "src/a.py")
    backup = tmp_path / "old.bundle"
    main(["--repo", str(repo), "--max-size", "2K", "--apply", "--backup", str(backup)])
    assert "history rewritten" in capsys.readouterr().out
    assert _git(repo, "rev-parse", "HEAD^{tree}") == tree  # the tip is untouched
    assert not any(_blob_exists(repo, oid) for oid in [*old_weights, old_big])
    assert _git(repo, "log", "--format=%s", "--", "src/a.py") == sources
    # "Ship v3" only changed the weights, to the tip's version: it stays; "Redraw the
    # figure" only made a figure that is gone now: dropped
    assert _git(repo, "log", "--format=%s").split("\n")[:5] == [
        "Drop data", "Add data", "Ship v3", "Train more", "Add the model"]
    assert _git(repo, "show", "HEAD~4:src/a.py") == "x = 1\n"
    assert "m.pt" not in _git(repo, "ls-tree", "-r", "--name-only", "HEAD~4")
    # the backup holds the old history whole
    restored = tmp_path / "restored"
    subprocess.run(["git", "clone", "-q", str(backup), str(restored)], check=True)
    assert _git(restored, "rev-parse", "HEAD~1:data/big.bin").strip() == old_big


def test_apply_refuses_uncommitted_changes_and_an_existing_backup(repo, tmp_path):
    (repo / "src/a.py").write_text("x = 4\n")
    with pytest.raises(SystemExit, match="uncommitted changes"):
        main(["--repo", str(repo), "--apply", "--no-backup"])
    _git(repo, "checkout", "-q", "src/a.py")
    backup = tmp_path / "taken.bundle"
    backup.write_text("mine")
    with pytest.raises(SystemExit, match="exists"):
        main(["--repo", str(repo), "--apply", "--backup", str(backup)])
    assert backup.read_text() == "mine"
