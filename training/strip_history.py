"""Strip old versions of the repository's binaries from its git history.

    python -m training.strip_history            # what would go, and nothing else
    python -m training.strip_history --apply    # rewrite the history (after a backup bundle)

Run when a new bundled model is shipped (docs/training.md, "Shipping a new bundled model"):
every past version of the weights, the training snapshot, the regenerated figures and the
device kit's reference flows, and every other blob over `--max-size`, leaves the history;
the files at the tip (HEAD's tree) and every source file's history stay, so a clone stays
small. Commits left empty (they only changed stripped files) are dropped. The rewrite itself
is done by `git filter-repo` (a dev dependency); the old history is kept in a `git bundle`
outside the repository unless `--no-backup` is given.
"""

from __future__ import annotations

import argparse
import fnmatch
import subprocess
import sys
import tempfile
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

# Paths whose past versions are binaries regenerated or retrained, never edited by hand.
REGENERATED = ("*.pt", "docs/*.png", "snapshots/*", "training/long_run/*",
               "training/recipe_ablation/*", "training/pilot_gen2/*",
               "benchmarks/device_kit/reference/*")
DEFAULT_MAX_SIZE = 1_000_000


@dataclass(frozen=True)
class Blob:
    """One blob of the history: its id, size in bytes and the path it was first seen at."""

    oid: str
    size: int
    path: str


def _git(repo: Path, *args: str, stdin: str | None = None) -> str:
    done = subprocess.run(["git", "-C", str(repo), *args], input=stdin, text=True,
                          capture_output=True)
    if done.returncode:
        raise SystemExit(f"error: git {' '.join(args[:2])} failed in {repo}: "
                         f"{done.stderr.strip() or done.stdout.strip()}")
    return done.stdout


def history_blobs(repo: Path) -> list[Blob]:
    """Every blob reachable from any ref, with the path `git rev-list --objects` names."""
    listing = _git(repo, "rev-list", "--objects", "--all")
    paths = {}
    for line in listing.splitlines():
        oid, _, path = line.partition(" ")
        paths.setdefault(oid, path)
    info = _git(repo, "cat-file", "--batch-check=%(objecttype) %(objectname) %(objectsize)",
                stdin="\n".join(paths) + "\n")
    blobs = []
    for line in info.splitlines():
        kind, oid, size = line.split()
        if kind == "blob":
            blobs.append(Blob(oid, int(size), paths[oid]))
    return blobs


def tip_blob_ids(repo: Path) -> set[str]:
    """The blobs of HEAD's tree: these are kept in every commit that has them."""
    return {line.split()[2] for line in _git(repo, "ls-tree", "-r", "HEAD").splitlines()}


def blobs_to_strip(blobs: list[Blob], tip: set[str], max_size: int) -> list[Blob]:
    """Blobs not at the tip that are regenerated binaries or larger than `max_size`."""
    return [b for b in blobs if b.oid not in tip and
            (b.size > max_size or any(fnmatch.fnmatch(b.path, p) for p in REGENERATED))]


def parse_size(text: str) -> int:
    """'1M', '500K' or a plain byte count."""
    units = {"K": 1_000, "M": 1_000_000, "G": 1_000_000_000}
    try:
        if text[-1:].upper() in units:
            return int(float(text[:-1]) * units[text[-1].upper()])
        return int(text)
    except ValueError:
        raise SystemExit(f"error: --max-size {text!r} is not a size "
                         "(e.g. 1M, 500K, 2000)") from None


def summary(strip: list[Blob]) -> str:
    """A line per path: how many versions go and their size."""
    by_path: dict[str, list[int]] = defaultdict(list)
    for blob in strip:
        by_path[blob.path].append(blob.size)
    rows = sorted(by_path.items(), key=lambda kv: -sum(kv[1]))
    lines = [f"{sum(s) / 1e6:9.2f} MB  {len(s):3d} version(s)  {p}" for p, s in rows]
    total = sum(b.size for b in strip) / 1e6
    return "\n".join([*lines, f"{total:9.2f} MB in {len(strip)} blob(s) in all"])


def _check_clean(repo: Path) -> None:
    changed = _git(repo, "status", "--porcelain", "--untracked-files=no").strip()
    if changed:
        raise SystemExit("error: the working tree has uncommitted changes; commit or stash "
                         "them before rewriting the history")


def rewrite(repo: Path, strip: list[Blob], backup: Path | None) -> None:
    """Back the history up (a bundle of all refs), then strip `strip` with git filter-repo."""
    try:
        import git_filter_repo  # noqa: F401  (only its presence is checked here)
    except ImportError:
        raise SystemExit("error: git filter-repo is not installed (pip install "
                         "git-filter-repo, or `make venv`)") from None
    _check_clean(repo)
    if backup is not None:
        if backup.exists():
            raise SystemExit(f"error: {backup} exists; give another --backup path")
        _git(repo, "bundle", "create", str(backup.resolve()), "--all")
        print(f"old history kept in {backup} (git clone {backup} to get it back)")
    with tempfile.NamedTemporaryFile("w", suffix=".ids", delete=False) as ids:
        ids.write("".join(f"{b.oid}\n" for b in strip))
    try:
        done = subprocess.run([sys.executable, "-m", "git_filter_repo", "--force",
                               "--strip-blobs-with-ids", ids.name], cwd=repo,
                              capture_output=True, text=True)
    finally:
        Path(ids.name).unlink()
    if done.returncode:
        raise SystemExit(f"error: git filter-repo failed: {done.stderr.strip()}")
    print(f"history rewritten; old -> new commit ids in {repo / '.git/filter-repo/commit-map'}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m training.strip_history",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--repo", type=Path, default=Path("."), help="the repository (.)")
    parser.add_argument("--max-size", default=str(DEFAULT_MAX_SIZE),
                        help="also strip any other past blob over this size (1M)")
    parser.add_argument("--apply", action="store_true", help="rewrite the history")
    parser.add_argument("--backup", type=Path,
                        help="bundle of the old history (default: beside the repository)")
    parser.add_argument("--no-backup", action="store_true", help="keep no bundle")
    args = parser.parse_args(argv)
    repo = Path(_git(args.repo, "rev-parse", "--show-toplevel").strip())
    strip = blobs_to_strip(history_blobs(repo), tip_blob_ids(repo), parse_size(args.max_size))
    print(summary(strip))
    if not strip:
        print("nothing to strip")
        return
    if not args.apply:
        print("dry run: nothing changed (--apply rewrites the history)")
        return
    head = _git(repo, "rev-parse", "--short", "HEAD").strip()
    backup = None if args.no_backup else (
        args.backup or repo.parent / f"{repo.name}-history-{head}.bundle")
    rewrite(repo, strip, backup)


if __name__ == "__main__":
    main()
