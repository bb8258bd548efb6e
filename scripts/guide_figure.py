"""Draw docs/figures/iia-settings.png: IIA* routes at a few parameter settings (as the
dissertation's Figs. 6.5–6.8), on the Altona demo terrain. Needs the demo terrain loaded
(`iia up --no-serve`). Usage: .venv/bin/python scripts/guide_figure.py [OUT.png]"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Literal

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from service.attribution import OSM_ATTRIBUTION
from service.db import connect
from service.planner.params import IIAParams
from service.routing import RouteRequest, plan_and_store

SETTINGS: list[tuple[str, Literal["iia", "astar"], IIAParams]] = [
    ("A* (BOT)", "astar", IIAParams()),
    ("IIA*, dissertation (patience off)", "iia", IIAParams(patience_mode="off")),
    ("IIA*, defaults (patience 2)", "iia", IIAParams()),
    ("IIA*, TD = 250 m", "iia", IIAParams(td=250)),
    ("IIA*, FOV = 45°", "iia", IIAParams(fov_deg=45)),
    ("IIA*, goal_weight = 0.5", "iia", IIAParams(goal_weight=0.5)),
]


def main(out: Path) -> None:
    with connect() as conn:
        edges = conn.execute(
            "SELECT ST_X(ST_StartPoint(r.geom)), ST_Y(ST_StartPoint(r.geom)),"
            " ST_X(ST_EndPoint(r.geom)), ST_Y(ST_EndPoint(r.geom))"
            " FROM iia.reachspec r JOIN iia.terrain t ON t.id = r.terrain_id"
            " WHERE t.name = 'altona'"
        ).fetchall()
        fig, axes = plt.subplots(2, 3, figsize=(15, 10), sharex=True, sharey=True)
        for ax, (title, algorithm, params) in zip(axes.flat, SETTINGS, strict=True):
            for x1, y1, x2, y2 in edges:
                ax.plot([x1, x2], [y1, y2], color="0.85", lw=0.6, zorder=1)
            lengths = []
            for seed in (1, 2, 3):
                req = RouteRequest(config="altona-3", algorithm=algorithm, seed=seed, params=params)
                run = plan_and_store(conn, "altona", req)
                conn.commit()
                xy = run["path"]["coordinates"]
                ax.plot([p[0] for p in xy], [p[1] for p in xy], lw=1.2, zorder=2)
                lengths.append(run["length"] / run["straight_line_distance"])
                start, end = xy[0], xy[-1]
                if algorithm == "astar":
                    break
            ax.plot(*start[:2], "go", ms=8, zorder=3, label="start")
            ax.plot(*end[:2], "r*", ms=12, zorder=3, label="destination")
            cds = ", ".join(f"{v:.1f}" for v in lengths)
            ax.set_title(f"{title}\nlength / straight line: {cds}", fontsize=10)
            ax.set_aspect("equal")
            ax.ticklabel_format(useOffset=False, style="plain")
        for ax in axes[-1]:
            ax.set_xlabel("UTM 32N easting (m)")
        for ax in axes[:, 0]:
            ax.set_ylabel("northing (m)")
        axes.flat[0].legend(loc="lower left", fontsize=8)
        fig.suptitle(
            "Routes for route configuration altona-3 (3 seeds per IIA* setting)\n"
            f"Map data {OSM_ATTRIBUTION}",
            fontsize=11,
        )
        fig.tight_layout()
        fig.savefig(out, dpi=90)


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("docs/figures/iia-settings.png"))
