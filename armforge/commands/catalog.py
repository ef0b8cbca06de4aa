"""`armforge catalog [NAME|PATH]`: list the modules of a catalog."""

from __future__ import annotations

import argparse
import math
from typing import Any

from armforge.catalog import builtin_catalogs, load_catalog


def add_parser(sub: Any) -> None:
    p = sub.add_parser("catalog", help="list the modules of a catalog")
    p.add_argument("catalog", nargs="?", default="hebi-x",
                   help=f"built-in name ({', '.join(builtin_catalogs())}) or a .toml path (default hebi-x)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    catalog = load_catalog(args.catalog)
    print(f"catalog {catalog.name}: {catalog.description} (max {catalog.max_modules} modules, "
          f"sha256 {catalog.sha256[:12]})")
    print(f"{'#':>2}  {'module':<24} {'group':<13} {'mass kg':>8}  details")
    for i, m in enumerate(catalog.modules):
        if m.group == "actuator":
            detail = f"peak {m.peak_torque_nm:g} N*m, output offset {m.output_offset_m:g} m"
        elif m.group == "link" and m.variables:
            lo, hi = m.extension_range_m or (0.0, 0.0)
            detail = (f"continuous: extension {lo:g}-{hi:g} m, twist 0-2pi rad; "
                      "mass 0.4*(extension+0.03)+0.26 kg")
        elif m.group == "link":
            detail = f"extension {m.extension_m:g} m, twist {m.twist_rad / math.pi:g}*pi rad"
        else:
            detail = f"output at {tuple(round(v, 3) for v in m.output_xyz_m)} m"
        mass = "varies" if m.variables else f"{m.mass_kg:.3f}"
        print(f"{i:>2}  {m.name:<24} {m.group:<13} {mass:>8}  {detail}")
    return 0
