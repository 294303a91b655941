"""Step records on the wire to the viewer process: each record's viewer keys flattened into one row
of a float64 array, so a batch pickles as one array and a layout, not as dicts of small arrays.

No equation of the paper is implemented here; the keys carried are the energy-state of Eq. (18),
E* of Eq. (19), the model's prediction (Fig. 6) and the teaching keys of :mod:`viz.steps` (control
space Eq. 24-30, swing reference Eq. 12-13, the plan's predicted means and variances).

Why: the learning loop runs its first trial ~20x faster than real time (no plan yet), so a batch
every 1/60 s holds ~10 records; pickling their ~25 arrays each cost more than the step itself
(measured with ``eed bench view``, viz/README.md). Packing is one ``np.concatenate`` per record.

A :class:`Packer` keeps rows of one layout (``((key, shape), ...)``); a record with another layout
(a key added, the plan's horizon changed) starts a new batch. :func:`unpack` gives the records back
as dicts of arrays (integers and flags as floats: :func:`viz.live.frame_from_record` casts them).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

Layout = tuple[tuple[str, tuple[int, ...]], ...]


def layout_of(record: Mapping, keys) -> Layout:
    """The ``(key, shape)`` of each of ``keys`` present in ``record``, in ``keys``' order."""
    return tuple((k, np.shape(record[k])) for k in keys if k in record and record[k] is not None)


class Packer:
    """Rows of one layout; :meth:`add` says whether the record fitted (else flush and add again).
    A record fits if it has the same viewer keys with the same sizes (a value of the same size but
    another shape is taken in the layout's shape)."""

    def __init__(self, keys) -> None:
        self.keys = tuple(keys)
        self.layout: Layout | None = None
        self._spans: list[tuple[str, bool, int, int]] = []
        self.rows: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self.rows)

    def _start(self, record: Mapping) -> None:
        self.layout = layout_of(record, self.keys)
        self._spans, start = [], 0
        for key, shape in self.layout:
            size = int(np.prod(shape, dtype=int))
            self._spans.append((key, shape == (), start, start + size))
            start += size
        self._width = start

    def add(self, record: Mapping) -> bool:
        if not self.rows:
            self._start(record)
        elif sum(k in record and record[k] is not None for k in self.keys) != len(self._spans):
            return False
        row = np.empty(self._width)
        try:
            for key, scalar, a, b in self._spans:
                if scalar:
                    row[a] = record[key]
                else:
                    row[a:b] = np.ravel(record[key])
        except (KeyError, TypeError, ValueError):  # a key went, or a size changed
            if not self.rows:
                raise
            return False
        self.rows.append(row)
        return True

    def take(self) -> tuple[Layout, np.ndarray] | None:
        """``(layout, (n, width) array)`` of the rows so far, and start empty; None if none."""
        if not self.rows:
            return None
        out = (self.layout, np.stack(self.rows))
        self.rows = []
        return out


def unpack(layout: Layout, rows: np.ndarray) -> list[dict]:
    """The records of :meth:`Packer.take`'s ``(layout, rows)``: views into ``rows``."""
    spans, start = [], 0
    for key, shape in layout:
        size = int(np.prod(shape, dtype=int))
        spans.append((key, shape, start, start + size))
        start += size
    return [{key: row[a:b].reshape(shape) for key, shape, a, b in spans} for row in rows]
