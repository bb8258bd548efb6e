"""The dissertation's published classification shares: how many runs of a category fell
inside each human band (Hanold 2013; IIA*: chapter 6, BOT: chapter 5's validation).

`iia reproduce ut2004` prints them next to the shares it reproduces. Copied from the
dissertation's tables (the citation per value); tests/test_reproduce.py checks them against
the transcription in tests/fixtures/dissertation/classification.csv.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PublishedShare:
    """Runs of a category inside a metric's band, out of `total`, as a table prints them."""

    inside: int
    total: int
    table: str

    @property
    def share(self) -> float:
        return self.inside / self.total


#: {category: {metric: share}}; metrics as in service.stats.bands.BAND_METRICS. The
#: dissertation prints no MCDD count for IIA* and no "all four" count for either.
PUBLISHED_SHARES: dict[str, dict[str, PublishedShare]] = {
    "IIA": {
        "cd": PublishedShare(31, 37, "Table 6.2 p. 219"),
        "ccd": PublishedShare(30, 37, "Table 6.4 p. 220"),
        "nrd_r": PublishedShare(26, 37, "Table 6.6 p. 222"),
        "hrl": PublishedShare(30, 37, "Table 6.8 p. 224"),
    },
    "BOT": {
        "cd": PublishedShare(1, 6, "Table 5.25 p. 195"),
        "ccd": PublishedShare(2, 6, "Table 5.27 p. 197"),
        "mcdd": PublishedShare(0, 6, "Table 5.29 p. 198"),
        "nrd_r": PublishedShare(1, 6, "Table 5.31 p. 200"),
        "hrl": PublishedShare(0, 6, "Table 5.33 p. 202"),
    },
}
