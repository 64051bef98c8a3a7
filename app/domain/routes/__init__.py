"""The route as one value: built once from a rollout's or a planner's result (``build_route``), rendered
by every answer and export (the API's JSON, the CLI's, GeoJSON, GPX, RTZ) without recomputing it."""

from app.domain.routes.route import Route, build_route, build_routes, iso_duration

__all__ = ["Route", "build_route", "build_routes", "iso_duration"]
