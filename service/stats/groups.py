"""The group grammar of the statistics: categories, unions of categories (`H1+H3`) and the
dissertation's named unions H6–H11 (Table 5.5), their report order, and the groups a terrain
set holds."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import psycopg

from service.errors import InvalidInput

#: The dissertation's unions of human categories (Table 5.5).
NAMED_UNIONS: dict[str, tuple[str, ...]] = {
    "H6": ("H1", "H2"),
    "H7": ("H2", "H3"),
    "H8": ("H1", "H2", "H3"),
    "H9": ("H3", "H4"),
    "H10": ("H2", "H3", "H4"),
    "H11": ("H1", "H2", "H3", "H4"),
}
_CATEGORY_ORDER = ("H1", "H2", "H3", "H4", "BOT", "IIA")


@dataclass(frozen=True)
class Group:
    """A category or a union of categories, e.g. Group("H6", ("H1", "H2"))."""

    name: str
    members: tuple[str, ...]


def parse_groups(spec: str | Sequence[str] | None) -> list[Group] | None:
    """`H1,H2,H1+H3,H6` → groups; a `+` joins categories, H6–H11 are the named unions."""
    if spec is None:
        return None
    items = spec.split(",") if isinstance(spec, str) else [s for x in spec for s in x.split(",")]
    groups: list[Group] = []
    for raw in items:
        item = raw.strip()
        if not item:
            continue
        members = tuple(m.strip() for m in item.split("+"))
        if any(not m or len(m) > 50 for m in members):
            raise InvalidInput(
                f"bad category {item!r}: names are 1–50 characters", field="categories"
            )
        if len(members) == 1 and members[0] in NAMED_UNIONS:
            groups.append(Group(members[0], NAMED_UNIONS[members[0]]))
        else:
            groups.append(Group(item, tuple(dict.fromkeys(members))))
    if not groups:
        raise InvalidInput("no categories given", field="categories")
    return groups


def category_sort_key(category: str) -> tuple[int, str]:
    if category in _CATEGORY_ORDER:
        return (_CATEGORY_ORDER.index(category), "")
    if category in NAMED_UNIONS:
        return (len(_CATEGORY_ORDER) + int(category[1:]), "")
    return (100, category)


def stored_categories(conn: psycopg.Connection, tids: Sequence[int]) -> list[str]:
    rows = conn.execute(
        "SELECT DISTINCT category FROM iia.run WHERE terrain_id = ANY(%s::int[])", (list(tids),)
    ).fetchall()
    return sorted((r[0] for r in rows), key=category_sort_key)


def default_groups(conn: psycopg.Connection, tids: Sequence[int], unions: bool) -> list[Group]:
    """Every stored category, plus (with `unions`) the H6–H11 whose members are all stored."""
    cats = stored_categories(conn, tids)
    groups = [Group(c, (c,)) for c in cats]
    if unions:
        groups += [Group(k, v) for k, v in NAMED_UNIONS.items() if set(v) <= set(cats)]
    return groups
