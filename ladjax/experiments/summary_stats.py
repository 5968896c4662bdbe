"""Summary statistics of the reproduction's figures (median, quartiles, range), NaN-aware:
a lap that did not finish or a permutation without a score is left out of the summary but
kept, as ``None``, among the values."""

from __future__ import annotations

import numpy as np


def stats(values) -> dict:
    """Median, quartiles, range and the values themselves (finite ones summarised)."""
    v = np.asarray(values, float).ravel()
    f = v[np.isfinite(v)]
    out = {"values": [None if not np.isfinite(x) else float(x) for x in v]}
    if f.size == 0:
        out.update(median=None, q25=None, q75=None, min=None, max=None, mean=None, std=None)
        return out
    out.update(
        median=float(np.median(f)),
        q25=float(np.percentile(f, 25)),
        q75=float(np.percentile(f, 75)),
        min=float(f.min()),
        max=float(f.max()),
        mean=float(f.mean()),
        std=float(f.std()),
    )
    return out


def curve(rows) -> dict:
    """Per-column median and quartiles of a ``(runs, points)`` array (NaN-aware)."""
    a = np.asarray(rows, float)
    with np.errstate(all="ignore"), quiet():
        med = np.nanmedian(a, axis=0)
        q25 = np.nanpercentile(a, 25, axis=0)
        q75 = np.nanpercentile(a, 75, axis=0)
    fix = lambda r: [None if not np.isfinite(x) else float(x) for x in r]
    return {"median": fix(med), "q25": fix(q25), "q75": fix(q75)}


class quiet:
    def __enter__(self):
        import warnings

        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        self._w.__exit__(*exc)
