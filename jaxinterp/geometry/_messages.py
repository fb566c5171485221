"""How validation errors name what they refuse: counts with their nouns, and the first few
offending indices of a long list.

Every `ValueError` of the mesh checks names the argument, the problem and the offending indices;
these helpers keep those messages short and alike (`3 faces are degenerate: faces [2, 7, 9]`).
"""

import numpy as np

#: How many offending indices an error message lists.
SHOW = 5


def plural(count: int, noun: str, many: str | None = None) -> str:
    """`1 face`, `3 faces`; `many` for irregular nouns (`vertex`, `vertices`)."""
    return f"{count} {noun}" if count == 1 else f"{count} {many or noun + 's'}"


def verb(count: int, singular: str, many: str) -> str:
    """`singular` for a count of one, else `many` (`is`, `are`)."""
    return singular if count == 1 else many


def show(indices, limit: int = SHOW) -> str:
    """`[3, 7, 9]`, or `[3, 7, 9, 11, 12, ...] (40 in total)` when there are many."""
    indices = np.asarray(indices).reshape(-1)
    shown = ", ".join(str(int(i)) for i in indices[:limit])
    if indices.size > limit:
        return f"[{shown}, ...] ({indices.size} in total)"
    return f"[{shown}]"


def show_rows(rows, limit: int = SHOW) -> str:
    """`[(0, 1), (4, 5)]`, with the same truncation as `show`."""
    rows = np.asarray(rows)
    shown = ", ".join("(" + ", ".join(str(int(i)) for i in row) + ")" for row in rows[:limit])
    if len(rows) > limit:
        return f"[{shown}, ...] ({len(rows)} in total)"
    return f"[{shown}]"
