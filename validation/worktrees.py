"""Commits checked out beside this repository for the comparison scripts.

:func:`checked_out` gives the directory of each revision (a temporary ``git
worktree``, detached; the empty revision is this checkout's working tree) and
removes the worktrees afterwards, whatever happens inside. The scripts run the
package of a directory through ``PYTHONPATH``, in this environment.
"""

from __future__ import annotations

import subprocess
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def short(rev: str) -> str:
    """The abbreviated commit of a revision."""
    return subprocess.run(["git", "rev-parse", "--short", rev], cwd=REPO, check=True,
                          capture_output=True, text=True).stdout.strip()


@contextmanager
def checked_out(revs: Sequence[str]) -> Iterator[list[Path]]:
    """A directory per revision ('' = the working tree), removed on leaving."""
    with tempfile.TemporaryDirectory() as tmp:
        trees: list[Path] = []
        try:
            for i, rev in enumerate(revs):
                if not rev:
                    trees.append(REPO)
                    continue
                wt = Path(tmp) / f"tree{i}"
                subprocess.run(["git", "worktree", "add", "--detach", str(wt), rev],
                               cwd=REPO, check=True, capture_output=True)
                trees.append(wt)
            yield trees
        finally:
            for wt in trees:
                if wt != REPO:
                    subprocess.run(["git", "worktree", "remove", "--force", str(wt)],
                                   cwd=REPO, check=False, capture_output=True)
