"""Split one bag's synchronized frames into training sequences where the clock breaks.

`semarflow bag2dataset` writes one sequence per bag, and training pairs consecutive rows
of a sequence. Where two consecutive synchronized frames could not form a pair for the
node (the break of a `semarflow_core.frame_stream` event: the stamps jump backwards or
lie more than `max_frame_gap` apart, or the image size changes), a new sequence starts, named
`<bag sequence>.part2`, `.part3`, ... (docs/bags.md; `_2` already names a second bag of
the same name). A part with fewer than two kept frames is no training sequence: its
frames are given back to the caller to delete, and its name is used by the next part.
"""

from __future__ import annotations

from collections import Counter

from semarflow_core.sync import PairBreak

Row = tuple[str, int]  # (frame name, header stamp ns), as in index.csv


def part_name(base: str, k: int) -> str:
    """The name of part `k` (2, 3, ...) of sequence `base`."""
    return f"{base}.part{k}"


class SequenceSplitter:
    """Tracks the current part of a bag's sequence and its index rows."""

    def __init__(self, base: str, skipped: Counter[str]) -> None:
        self.base = base
        self.skipped = skipped
        self.done: list[tuple[str, list[Row]]] = []  # finished parts with >= 2 frames
        self.rows: list[Row] = []

    @property
    def name(self) -> str:
        """The sequence the current part is written to."""
        k = len(self.done)
        return self.base if k == 0 else part_name(self.base, k + 1)

    def next_frame(self, broken: PairBreak | None) -> list[Row] | None:
        """The next synchronized frame, with the break that kept it from pairing with the
        previous one (None: it pairs, or it is the first). On a break the current part
        ends and None is not returned: the list holds the rows of a part too short to
        keep (the caller deletes their files; usually empty). None = same part."""
        if broken is None:
            return None
        self.skipped[f"{broken.label} (new sequence, no frame lost)"] += 1
        return self._end_part()

    def _end_part(self) -> list[Row]:
        rows, self.rows = self.rows, []
        if len(rows) >= 2:
            self.done.append((self.name, rows))
            return []
        if rows:
            self.skipped["frames of a part shorter than 2 frames"] += len(rows)
        return rows

    def finish(self) -> tuple[list[tuple[str, list[Row]]], list[Row]]:
        """(every part with >= 2 frames, rows of a too short last part to delete)."""
        short = self._end_part()
        return self.done, short
