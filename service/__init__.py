"""Route realism service: IIA* route planning and realism metrics on PostGIS + pgRouting."""

__version__ = "0.1.0"
