"""Where the service finds its files: the shipped ones (migrations, SQL, data, docs, the
viewer) and the local cluster's state. The one module that knows the package's layout.

The top-level folders `migrations/`, `sql/`, `data/` and `docs/` of the source tree are
installed as package data inside the `service` package (`pyproject.toml` maps them there:
`service/migrations/` …) and read through `importlib.resources`. Run from a checkout
(`PYTHONPATH=.` or an editable install) they are the checkout's own folders.
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path
from typing import Literal

#: The shipped folders, by their name in the source tree and in the installed package.
Shipped = Literal["migrations", "sql", "data", "docs"]
#: The application's name in the user data directory (`~/.local/share/iia`).
APP_NAME = "iia"
#: The local cluster's state folder of checkouts made before it moved to the user data
#: directory; a checkout that holds a cluster there keeps using it (docs/guide.md).
LEGACY_STATE = ".iia"


def _package_dir() -> Path:
    # An installed wheel or a checkout: a real folder (zipped installs are not supported; the
    # OSM reader and the static file server need real paths).
    return Path(str(files("service")))


def source_checkout() -> Path | None:
    """The checkout the service runs from, or None for an installed package."""
    package = _package_dir()
    if (package / "migrations").is_dir():
        return None
    root = package.parent
    return root if (root / "migrations").is_dir() and (root / "service").is_dir() else None


def shipped(name: Shipped) -> Path:
    """The folder of shipped files `name`: in the installed package, else in the checkout."""
    installed = _package_dir() / name
    if installed.is_dir():
        return installed
    checkout = source_checkout()
    if checkout is None:
        raise FileNotFoundError(f"the installed package has no {name}/ folder: reinstall it")
    return checkout / name


def user_data_dir() -> Path:
    """`$XDG_DATA_HOME/iia`, by default `~/.local/share/iia` (the XDG base directories)."""
    base = os.environ.get("XDG_DATA_HOME", "")
    root = Path(base) if base and Path(base).is_absolute() else Path.home() / ".local" / "share"
    return root / APP_NAME


def default_state_dir() -> Path:
    """Where the local cluster lives unless IIA_STATE_DIR says: the checkout's `.iia/` when
    it already holds a cluster (made before the move), else the user data directory."""
    checkout = source_checkout()
    if checkout is not None and (checkout / LEGACY_STATE / "db.env").is_file():
        return checkout / LEGACY_STATE
    return user_data_dir()


def viewer_dir() -> Path:
    """The route viewer's static files (`service/static/viewer/`)."""
    return _package_dir() / "static" / "viewer"
