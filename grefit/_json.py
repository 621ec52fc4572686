"""Reading JSON that people edit by hand: a key written twice is an error, not a silent overwrite."""

from __future__ import annotations

from collections import Counter


def repeated_names(names):
    """The names that occur more than once in ``names``, sorted (JSON keys, CSV header cells)."""
    return sorted(k for k, count in Counter(names).items() if count > 1)


class JsonObject(dict):
    """A JSON object (``json.loads(..., object_pairs_hook=JsonObject)``) that remembers the keys it held twice.

    ``json`` keeps the last of two like-named keys and drops the first
    without a word; ``repeated`` lists such keys, sorted, for the reader to refuse.
    """

    def __init__(self, pairs):
        super().__init__(pairs)
        self.repeated = repeated_names(k for k, _ in pairs)
