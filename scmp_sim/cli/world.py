"""``scmp-sim world info|map|build WORLD``: look at a world, draw its grid, build its meshes.

These commands describe a world even when its mission cannot fly: a start or goal that is not
free (inside a building, or in a cell a building reaches into) is marked in the description and
on the map, with its cause and the nearest free cell, and ``info`` and ``map`` then exit with 1
(0: the world is fine; 2: it cannot be loaded at all)."""

from __future__ import annotations

import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
from shapely.errors import GEOSException
from shapely.geometry.polygon import orient

from planner.online import Knowledge, reference_plan

from scmp_sim.cli import options
from scmp_sim.cli.worlds import load_world, warn
from scmp_sim.errors import UserError
from scmp_sim.outputs.viewer.areas import AREA_ALPHA_MAP, AREA_LABEL, CLASS_RGB, area_rgb, polygon_parts, scenario_areas
from scmp_sim.world.city import BuildingClass
from scmp_sim.world.grid import CODE
from scmp_sim.world.scenario import Scenario


def _load(args) -> Scenario:
    """The world of ``args``, loaded to be described: blocked endpoints are kept, not refused."""
    return load_world(args.world, args.data_dir, check_endpoints=False)


def _blocked_status(sc: Scenario) -> int:
    """The exit status of ``info`` / ``map``: 1 when the mission's start or goal is not free."""
    return 1 if sc.blocked_endpoints else 0


def describe(sc: Scenario) -> str:
    w = sc.mission.world
    b = sc.mission.budget
    lines = [f"world {sc.name} ({sc.kind}) from {sc.source}"]
    if sc.description:
        lines.append(f"  {sc.description}")
    if sc.city is not None:
        city = sc.city
        f = city.frame
        lines.append(f"  city: {city.name}{' (synthetic)' if city.synthetic else ''}, {len(city.buildings)} buildings, "
                     f"frame origin lat {f.lat:.6f} lon {f.lon:.6f} alt {f.alt:g} m")
        lines.append(f"  {'class':<10}{'buildings':>10}{'median h m':>12}{'max h m':>9}{'median m2':>11}")
        for c in BuildingClass:
            bs = city.of_class(c)
            if not bs:
                lines.append(f"  {c.value:<10}{0:>10}")
                continue
            hs = np.array([x.height for x in bs])
            ar = np.array([x.area for x in bs])
            lines.append(f"  {c.value:<10}{len(bs):>10}{np.median(hs):>12.1f}{hs.max():>9.1f}{np.median(ar):>11.0f}")
        rules = Counter(x.height_rule for x in city.modelled())
        lines.append("  heights from: " + ", ".join(f"{k} {v}" for k, v in sorted(rules.items())))
        reasons = Counter(x.ignored_reason for x in city.of_class(BuildingClass.IGNORED))
        if reasons:
            lines.append("  ignored: " + ", ".join(f"{k or 'unspecified'} {v}" for k, v in sorted(reasons.items())))
        if sc.warnings:
            lines.append(f"  import warnings: {len(sc.warnings)} (each on stderr; first: {sc.warnings[0]})")
    if sc.grid is not None:
        g = sc.grid
        st = g.stats()
        e0, n0, e1, n1 = g.spec.extent
        lines.append(f"  grid {g.shape} cells of {g.spec.cell_size:g} m, east {e0:.0f}..{e1:.0f} m, "
                     f"north {n0:.0f}..{n1:.0f} m; {st['buildings_in_grid']} buildings in it")
        sw = g.cell_to_gps((0, 0, 0))
        ne = g.cell_to_gps((g.shape[0] - 1, g.shape[1] - 1, 0))
        lines.append(f"  GPS of cell centres: (0,0,0) lat {sw[0]:.6f} lon {sw[1]:.6f}; "
                     f"({g.shape[0] - 1},{g.shape[1] - 1},0) lat {ne[0]:.6f} lon {ne[1]:.6f}")
        occ = st["cells_per_class"]
        lines.append("  occupied cells: " + ", ".join(f"{k} {v}" for k, v in occ.items())
                     + f"; lambda_o {st['lambda_o']:.4f}, lambda_p {st['lambda_p']:.4f}; "
                     f"{st['cells_partly_covered']} more cells a building reaches into (not free to fly)")
    else:
        lines.append(f"  grid {w.shape}: {int(w.obstacles.sum())} obstacle cells, {w.n_regions} private regions")
    blocked = {x.what: x for x in sc.blocked_endpoints}
    mark = {k: " (NOT FREE)" if k in blocked else "" for k in ("start", "goal")}
    lines.append(f"  mission: start {w.start}{mark['start']} goal {w.goal}{mark['goal']}, T_b {b.t_b:g} "
                 f"T_plan {b.t_plan:g} eta {b.eta:g}, "
                 f"R {sc.view_radius:g}, {w.n_regions} regions ({int(sc.prior.sum())} known before flight), "
                 f"cruise {sc.cruise_speed:g} m/s ({sc.step_seconds:g} s a step)")
    for x in blocked.values():
        lines.append(f"  NOT FREE: {x.message(f'grid.{x.what}')}")
    lines.append("  " + risk_line(sc))
    return "\n".join(lines)


def risk_line(sc: Scenario) -> str:
    """One line: the risk model and the private areas (count, total / median area m2 of the
    non-empty ones, yard width m); a pure grid world has none."""
    try:
        pa = sc.private_areas()
    except GEOSException as e:   # a geometry failure must not hide the rest of `info`
        return f"risk model {sc.risk_model}; private areas: cannot be computed ({type(e).__name__}: {e})"
    if pa is None:
        return f"risk model {sc.risk_model}; private areas: none (a pure grid world)"
    a = pa.area_m2
    nz = a[a > 0]
    med = float(np.median(nz)) if len(nz) else 0.0
    return (f"risk model {sc.risk_model}; private areas: {len(pa)} ({len(nz)} non-empty), "
            f"total {float(a.sum()):.0f} m2, median {med:.0f} m2, yard_m {pa.yard_m:g}")


def cmd_info(args) -> int:
    sc = _load(args)
    print(describe(sc))
    return _blocked_status(sc)


#: RGB per class code, light (low) to dark (tall) ends: residential reds, obstacles blues
#: (the table lives in scmp_sim.outputs.viewer.areas: the private areas use the same colours).
_COLOURS = {CODE[c]: CLASS_RGB[c.value] for c in (BuildingClass.SPARSE, BuildingClass.MEDIUM, BuildingClass.DENSE,
                                                  BuildingClass.OBSTACLE)}


def top_down_image(sc: Scenario) -> np.ndarray:
    """(Y, X, 3) RGB in [0, 1]: each column coloured by its top building cell's class, darker
    with the number of occupied layers; white where empty."""
    w = sc.mission.world
    if sc.grid is not None:
        codes = sc.grid.cell_class
    else:
        codes = w.obstacles.astype(np.uint8) * CODE[BuildingClass.OBSTACLE]
        names = [rc.name for rc in w.risk_classes]
        for c, k in zip(w.region_centres, w.region_classes):
            cls = BuildingClass(names[k]) if names[k] in {x.value for x in BuildingClass} else BuildingClass.SPARSE
            codes[tuple(c)] = CODE[cls]
    X, Y, Z = codes.shape
    top = codes.max(axis=2)
    layers = (codes > 0).sum(axis=2)
    img = np.ones((Y, X, 3))
    for code, (lo, hi) in _COLOURS.items():
        m = top == code
        if not m.any():
            continue
        xs, ys = np.nonzero(m)
        t = np.clip((layers[xs, ys] - 1) / max(1, min(Z, 3) - 1), 0, 1)[:, None]
        img[ys, xs] = np.array(lo)[None, :] * (1 - t) + np.array(hi)[None, :] * t
    return img


#: Hatching of the private areas on the map: a translucent fill alone is too close to the light
#: (one-layer) building cells of the same class.
AREA_HATCH = "////"


def _ring_path(poly, to_img):
    """(vertices, codes) of a matplotlib compound path of a Polygon: its exterior
    counter-clockwise, its holes clockwise (so holes stay open under either fill rule)."""
    from matplotlib.path import Path as MPath  # matplotlib: heavy, only for the map

    poly = orient(poly, 1.0)
    vs, cs = [], []
    for ring in (poly.exterior, *poly.interiors):
        xy = to_img(np.asarray(ring.coords, dtype=float))
        vs.append(xy)
        cs.append(np.r_[MPath.MOVETO, np.full(len(xy) - 2, MPath.LINETO), MPath.CLOSEPOLY])
    return vs, cs


def draw_private_areas(ax, sc: Scenario, zorder: float = 1.0) -> int:
    """Fill the scenario's private areas on a map axes in grid-cell coordinates (cell i's centre
    at i), one translucent PathPatch per class in the class's colour; returns the number of
    polygons drawn (0 for a pure grid world)."""
    # matplotlib: heavy, only for the map
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MPath

    groups = scenario_areas(sc) if sc.grid is not None else None
    if not groups:
        return 0
    e0, n0 = sc.grid.spec.origin
    cs = sc.grid.spec.cell_size

    def to_img(enu: np.ndarray) -> np.ndarray:
        return np.column_stack([(enu[:, 0] - e0) / cs - 0.5, (enu[:, 1] - n0) / cs - 0.5])

    n = 0
    for cls, polys in groups.items():
        vs, codes = [], []
        for poly in polys:
            for p in polygon_parts(poly):
                v, c = _ring_path(p, to_img)
                vs.extend(v)
                codes.extend(c)
                n += 1
        if not vs:
            continue
        rgb = area_rgb(cls)
        patch = PathPatch(MPath(np.concatenate(vs), np.concatenate(codes).astype(np.uint8)),
                          facecolor=(*rgb, AREA_ALPHA_MAP), edgecolor=(*rgb, 0.8), lw=0.4, hatch=AREA_HATCH,
                          zorder=zorder, gid=f"private-areas-{cls}")
        ax.add_patch(patch)
    return n


def draw_map(sc: Scenario, *, path: bool = False, private_areas: bool = True):
    """The top-down map of a scenario (a matplotlib Figure, Agg): grid cells by class (darker =
    taller), the private areas translucent under them (``private_areas``; city worlds only), start,
    goal and, with ``path``, the reference path. Axes in grid cells (cell i's centre at i)."""
    # matplotlib: heavy, only for the map
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # matplotlib, as above
    from matplotlib.patches import Patch  # matplotlib, as above

    w = sc.mission.world
    img = top_down_image(sc)
    X, Y, _ = w.shape
    size = min(12.0, max(5.0, X / 8))
    fig, ax = plt.subplots(figsize=(size + 2.5, size * Y / X + 0.8))
    ax.set_facecolor("white")
    # empty columns transparent: the private areas (zorder 1) show under the building cells (zorder 2)
    empty = np.all(img >= 1.0, axis=2)
    rgba = np.dstack([img, np.where(empty, 0.0, 1.0)])
    ax.imshow(rgba, origin="lower", interpolation="nearest", extent=(-0.5, X - 0.5, -0.5, Y - 0.5), zorder=2)
    n_areas = 0
    if private_areas:
        try:
            n_areas = draw_private_areas(ax, sc, zorder=1)
        except GEOSException as e:   # a geometry failure leaves the rest of the map
            print(f"scmp-sim: warning: private areas not drawn ({type(e).__name__}: {e})", file=sys.stderr)
    ax.set_xlim(-0.5, X - 0.5)
    ax.set_ylim(-0.5, Y - 0.5)
    blocked = {x.what: x for x in sc.blocked_endpoints}
    if path and blocked:
        verb = "are" if len(blocked) > 1 else "is"
        warn(f"{sc.source}: no reference path drawn: the {' and the '.join(blocked)} {verb} not free")
    elif path:
        ref = reference_plan(sc.mission, Knowledge(w, sc.mission.camera, sc.prior))
        if getattr(ref, "feasible", False):
            ax.plot(ref.path[:, 0], ref.path[:, 1], color="black", lw=1.5, label="reference path", zorder=3)
    for what, cell, marker, ms in (("start", w.start, "o", 10), ("goal", w.goal, "*", 14)):
        ax.plot(*cell[:2], marker=marker, color="gold", mec="black", ms=ms, ls="none",
                label=f"{what} {cell}" + (" NOT FREE" if what in blocked else ""), zorder=4)
        if what in blocked:
            ax.plot(*cell[:2], marker="x", color="red", mew=2.5, ms=ms + 4, ls="none", zorder=5)
            free = blocked[what].nearest_free
            if free is not None:
                ax.plot(*free[:2], marker=marker, mfc="none", mec="red", mew=1.5, ms=ms, ls="none",
                        label=f"nearest free cell {free}", zorder=5)
    handles = [Patch(color=_COLOURS[CODE[c]][1], label=c.value) for c in
               (BuildingClass.SPARSE, BuildingClass.MEDIUM, BuildingClass.DENSE, BuildingClass.OBSTACLE)]
    if n_areas:
        rgb = area_rgb(BuildingClass.SPARSE.value)
        handles.append(Patch(facecolor=(*rgb, AREA_ALPHA_MAP), edgecolor=(*rgb, 0.8), lw=0.4, hatch=AREA_HATCH,
                             label=AREA_LABEL))
    h2, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + h2, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    cs = sc.cell_size
    ax.set_xlabel(f"x (cells of {cs:g} m, east)")
    ax.set_ylabel("y (cells, north)")
    ax.set_title(f"{sc.name}: {X}x{Y}x{w.shape[2]} grid, darker = taller")
    fig.tight_layout()
    return fig


def cmd_map(args) -> int:
    import matplotlib.pyplot as plt  # matplotlib: heavy, only for the map

    sc = _load(args)
    fig = draw_map(sc, path=args.path, private_areas=not args.no_private_areas)
    out = Path(args.output)
    try:
        fig.savefig(out, dpi=110)
    except OSError as e:
        raise UserError(f"cannot write {out}: {e.strerror}") from None
    finally:
        plt.close(fig)
    print(f"wrote {out}")
    return _blocked_status(sc)


def cmd_build(args) -> int:
    from scmp_sim.world.mesh import build_meshes   # trimesh: heavy, only for `world build`

    sc = _load(args)
    if sc.city is None:
        raise UserError(f"world {sc.name} is a pure grid world ({sc.kind}): it has no buildings to mesh")
    t0 = time.perf_counter()
    ms = build_meshes(sc.city, Path(args.cache_dir) if args.cache_dir else None)
    dt = time.perf_counter() - t0
    print(f"meshes of {sc.name}: {len(sc.city.modelled())} buildings in {dt:.2f} s "
          f"({'from the cache' if ms.from_cache else 'built and cached'}) in {ms.paths.directory}")
    for cls, mesh in ms.meshes.items():
        print(f"  {cls.value:<9} {len(mesh.faces):>7} faces  {ms.paths.obj[cls]}")
    print(f"  scene     {ms.paths.glb}")
    print(f"  manifest  {ms.paths.manifest}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("world", help="inspect a world, draw its grid map, build its meshes")
    wsub = p.add_subparsers(dest="world_command", metavar="ACTION", required=True)

    def common(q):
        q.add_argument("world", help="a world name under worlds/ (e.g. portland-gateway-100) or a path")
        options.data_dir(q)

    q = wsub.add_parser("info", help="counts per class, heights, grid occupancy, lambdas; a start or goal that is "
                                     "not free is marked (exit 1)")
    common(q)
    q.set_defaults(func=cmd_info)
    q = wsub.add_parser("map", help="top-down grid map (PNG, or SVG / PDF by the file name) with start, goal, classes and private areas")
    common(q)
    q.add_argument("-o", "--output", default="map.png", help="file to write: .png, .svg or .pdf (default map.png)")
    q.add_argument("--path", action="store_true", help="also draw the reference path")
    q.add_argument("--no-private-areas", action="store_true",
                   help="leave out the private areas (yards, translucent under the buildings; city worlds)")
    q.set_defaults(func=cmd_map)
    q = wsub.add_parser("build", help="build the building meshes into the cache")
    common(q)
    options.cache_dir(q)
    q.set_defaults(func=cmd_build)
