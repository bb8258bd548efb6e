"""What `iia up` and `iia demo` install from data/: the demo terrains (Altona's walkable ways
with route configurations, central Helsinki with its buildings as obstacles), the shipped GPS
walks on trace-only terrains cut into legs, and the shipped parameter profiles. Loaded once;
later calls change nothing."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import psycopg

from service.attribution import OSM_ATTRIBUTION
from service.resources import shipped

DATA_DIR = shipped("data")


@dataclass(frozen=True)
class DemoTerrain:
    name: str
    osm: Path
    configs: Path | None


DEMO_TERRAINS = (
    DemoTerrain(
        "altona",
        DATA_DIR / "osm" / "altona-walkable.overpass.json",
        DATA_DIR / "altona-configs.csv",
    ),
    DemoTerrain("helsinki", DATA_DIR / "osm" / "helsinki-centre.osm.pbf", None),
)


def ensure_demo_terrains(
    conn: psycopg.Connection, names: tuple[str, ...] = ("altona", "helsinki")
) -> list[str]:
    """Load the demo terrains that are missing; returns one message per terrain loaded."""
    from loaders.configs import load_configs
    from loaders.osm import load_osm

    messages = []
    for demo in DEMO_TERRAINS:
        if demo.name not in names:
            continue
        exists = conn.execute("SELECT 1 FROM iia.terrain WHERE name = %s", (demo.name,)).fetchone()
        if exists:
            continue
        report = load_osm(conn, demo.name, demo.osm)
        counts = report.counts
        msg = (
            f"loaded terrain {demo.name!r} from {demo.osm.name}: {counts.get('navpoints')} "
            f"navpoints, {counts.get('reachspecs')} reachspecs, {counts.get('obstacles')} "
            f"obstacles ({OSM_ATTRIBUTION})"
        )
        if demo.configs is not None:
            load_configs(conn, demo.name, demo.configs)
            msg += f"; route configurations from {demo.configs.name}"
        conn.commit()
        messages.append(msg)
    conn.commit()
    return messages


@dataclass(frozen=True)
class DemoWalk:
    """A shipped GPS walk: its trace-only terrain is `walk-<name>`, the whole walk category
    WALK (subject <name>), its legs category LEGS."""

    name: str
    gpx: Path

    @property
    def terrain(self) -> str:
        return f"walk-{self.name}"


DEMO_WALKS = tuple(
    DemoWalk(n, DATA_DIR / "gpx" / f"{n}-walk.gpx") for n in ("hamburg", "luebeck", "stockholm")
)
#: Walked metres per leg of the shipped walks (docs/calibration.md, "Real walks").
LEG_M = 400.0
WALK_CATEGORY, LEG_CATEGORY = "WALK", "LEGS"
PROFILES_DIR = DATA_DIR / "profiles"
#: The shipped realistic profile (data/profiles/realistic-walker.json).
REALISTIC_PROFILE = "realistic-walker"


def ensure_demo_walks(conn: psycopg.Connection) -> list[str]:
    """Load the shipped GPS walks that are missing, each into its trace-only terrain, and
    cut them into legs; the walks' terrain names."""
    from loaders.observation_files import Job, load_jobs, terrain
    from loaders.observations import RunMeta
    from service.legs import LegOptions, cut_legs
    from service.trace_terrains import create_trace_terrain, utm_of_gpx

    names = []
    for walk in DEMO_WALKS:
        names.append(walk.terrain)
        if conn.execute("SELECT 1 FROM iia.terrain WHERE name = %s", (walk.terrain,)).fetchone():
            continue
        create_trace_terrain(
            conn,
            walk.terrain,
            utm_of_gpx(walk.gpx),
            description=f"the shipped GPS walk {walk.gpx.name} (data/README.md)",
        )
        conn.commit()
        load_jobs(
            conn, terrain(conn, walk.terrain), [Job(walk.gpx, RunMeta(WALK_CATEGORY, walk.name))]
        )
        cut_legs(conn, walk.terrain, WALK_CATEGORY, LEG_CATEGORY, LegOptions(leg_m=LEG_M))
        conn.commit()
    return names


def shipped_profiles() -> list[dict[str, Any]]:
    """The parameter profiles shipped in data/profiles/ (JSON), by name."""
    out = []
    for path in sorted(PROFILES_DIR.glob("*.json")):
        out.append(json.loads(path.read_text(encoding="utf-8")))
    return out


def ensure_shipped_profiles(conn: psycopg.Connection) -> list[str]:
    """Install the shipped profiles (global); one that exists is replaced only when it was
    installed from the shipped file before (its fit says `shipped`), so a user's own profile
    of the same name is kept. The names installed."""
    from service.profiles import ProfileBody, save_profile

    done = []
    for spec in shipped_profiles():
        name = str(spec["name"])
        row = conn.execute(
            "SELECT coalesce((fit->>'shipped')::boolean, false) FROM iia.param_profile"
            " WHERE name = %s",
            (name,),
        ).fetchone()
        if row is not None and not row[0]:
            continue
        body = {k: v for k, v in spec.items() if k != "name"}
        body["fit"] = {**(body.get("fit") or {}), "shipped": True}
        save_profile(conn, name, ProfileBody.model_validate(body))
        done.append(name)
    conn.commit()
    return done
