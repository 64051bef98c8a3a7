"""``flowroute field import | fetch``: real current snapshots from a NetCDF file or from CMEMS (``app.adapters.cmems``)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.domain.errors import InvalidInput

if TYPE_CHECKING:  # xarray and numba load only when a command runs, so --help stays instant
    from app.domain.fields.netcdf import FieldMetadata
    from app.domain.geo import BBox

DEFAULT_MAX_CELLS = 250_000  # app.domain.fields.netcdf.DEFAULT_MAX_CELLS (a test keeps them equal)
DEFAULT_DATASET = "cmems_mod_glo_phy_anfc_0.083deg_PT1H-m"  # app.domain.cmems.DEFAULT_DATASET (likewise)
DEFAULT_DEADLINE_S = 120.0  # app.adapters.cmems.DEFAULT_DEADLINE_S (likewise)


def _bbox_arg(text: str) -> BBox:
    from app.domain.geo import parse_bbox

    try:
        return parse_bbox(text)
    except InvalidInput as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _print(meta: FieldMetadata, as_json: bool, extra: dict[str, Any] | None = None) -> None:
    out = {**meta.to_dict(), **(extra or {})}
    if as_json:
        print(json.dumps(out))
        return
    ny, nx = meta.shape
    print(f"source        {meta.source} ({meta.dataset_id or 'dataset unknown'})")
    print(f"time, depth   {out['time'] or '-'}, {'-' if meta.depth is None else f'{meta.depth:g} m'}")
    print(f"bbox          {meta.bbox.to_list()}")
    print(f"grid          {ny} x {nx} nodes, {meta.spacing_m[0] / 1000:.2f} x {meta.spacing_m[1] / 1000:.2f} km")
    print(f"land, V_fm    {meta.land_fraction:.1%}, {meta.max_speed:.3f} m/s")
    for key, value in (extra or {}).items():
        print(f"{key:<13} {value}")


def cmd_import(args: argparse.Namespace) -> int:
    from app.domain.fields.netcdf import open_current_file

    _, meta = open_current_file(args.file, args.bbox, args.time, args.depth, args.max_cells, None, args.time_end)
    _print(meta, args.json)
    return 0


def cmd_fetch(args: argparse.Namespace) -> int:
    from app.adapters.cmems import load_cmems_field
    from app.domain.cmems import CmemsRequest

    request = CmemsRequest(
        dataset_id=args.dataset, dataset_version=args.dataset_version, bbox=args.bbox, time=args.time, time_end=args.time_end, depth=args.depth
    )
    (_, meta), path = load_cmems_field(request, args.cache_dir, deadline_s=args.deadline, max_cells=args.max_cells)
    _print(meta, args.json, {"path": str(path), "cache_key": request.cache_key})
    return 0


def register(sub: Any) -> None:
    field = sub.add_parser("field", help="import real current snapshots (NetCDF file or CMEMS)")
    actions = field.add_subparsers(dest="field_command", required=True)

    p = actions.add_parser("import", help="read a NetCDF file (CMEMS subset, MOTU, lat/lon, 0-360) and print its metadata")
    p.add_argument("file", type=Path)
    p.add_argument("--bbox", type=_bbox_arg, required=True, help="LON_MIN,LAT_MIN,LON_MAX,LAT_MAX (degrees)")
    p.add_argument("--time", help="ISO-8601 UTC time; nearest step (required when the file has several), or a window's start")
    p.add_argument("--time-end", help="ISO-8601 UTC: keep every time step from --time to this (a time-varying field)")
    p.add_argument("--depth", type=float, help="metres, nearest level (default: the surface)")
    p.add_argument("--max-cells", type=int, default=DEFAULT_MAX_CELLS, help="refuse larger grids (native nodes in the box)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_import)

    p = actions.add_parser("fetch", help="download a CMEMS snapshot (or a window of them) once into the cache (needs network and credentials)")
    p.add_argument("--bbox", type=_bbox_arg, required=True, help="LON_MIN,LAT_MIN,LON_MAX,LAT_MAX (degrees)")
    p.add_argument("--time", required=True, help="ISO-8601 UTC time; nearest step, or a window's start")
    p.add_argument("--time-end", help="ISO-8601 UTC: fetch every step from --time to this, both snapped outward to the dataset's steps")
    p.add_argument("--dataset", default=DEFAULT_DATASET)
    p.add_argument("--dataset-version", help="pin a version such as 202406 (default: the catalogue's)")
    p.add_argument("--depth", type=float, help="metres, nearest level (default: the surface)")
    p.add_argument("--cache-dir", type=Path, default=Path("data"), help="cache root; files go to DIR/cmems/<dataset>/<version>/")
    p.add_argument("--deadline", type=float, default=DEFAULT_DEADLINE_S, help="give up after this many seconds")
    p.add_argument("--max-cells", type=int, default=DEFAULT_MAX_CELLS)
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_fetch)
