"""Drawing a run into a ``meshcat.Visualizer``: the scene tree both views share.

Scene tree (under meshcat's /meshcat root)::

    world/ground                      flat slab under the grid
    world/buildings                   every building, one vertex-coloured mesh
    world/private_areas/<class>       the regions' private areas (yards) of a class: one flat
                                      translucent mesh, 0.05 m above the ground (given to RunDrawing:
                                      RunStarted carries no polygons)
    world/endpoints/{start,goal}      yellow spheres (the paper marks the target in yellow)
    world/regions/unknown             r_high shells of the regions not known before flight (grey;
                                      sphere model only)
    world/regions/known/<n>/{low,high}  r_low / r_high spheres of regions known at step n (the
                                      camera model: r_low only, its risk lives on the yards)
                                      (prior = known before flight; then one group per MapUpdate)
    world/paths/reference             the offline reference path, black
    world/paths/trajectory/<v>/<label>  flown + planned trajectory, version v, by label
    world/uav                         the vehicle's pose (position, attitude)
    world/uav/model                   the M100, scaled up to about a cell (see scene3d)
    world/uav/model/gimbal            the gimbal head (mount offset; pitch / yaw)
    world/uav/frustum                 the camera's view pyramid, real size in metres
    world/notes/<n>                   vehicle events (a crash: a red sphere)
"""

from __future__ import annotations

import meshcat.geometry as g
import numpy as np

from scmp_sim.outputs.viewer import areas as pa
from scmp_sim.outputs.viewer import scene3d as s3
from scmp_sim.world.risk_model import risk_model_traits


class RunDrawing:
    """Draws what the events say into ``vis`` (a meshcat.Visualizer). Keeps the run's state:
    ``frame`` (grid), ``tracker`` (the trajectory), ``regions`` (RegionInfo by index).

    private_areas: the run's private areas, one shapely geometry per planner region in region
    order (``Scenario.private_areas()``, a PrivateAreas, or its ``.polygons``), or None (not
    drawn); each is drawn in its region's class (``RegionInfo.cls``). ``area_classes``: the
    classes drawn, with their triangle counts."""

    def __init__(self, vis, private_areas=None) -> None:
        self.vis = vis
        self.private_areas = private_areas
        self.area_classes: dict[str, int] = {}
        self.frame: s3.GridFrame | None = None
        self.tracker = s3.PlanTracker()
        self.regions: dict[int, object] = {}
        self.known: set[int] = set()
        self.known_groups = 0
        self.notes = 0
        self.uav_scale = 1.0
        self.mount = s3.gimbal_mount()
        self.hfov_deg = 92.0
        self.aspect = 1.0
        self.frustum_length_m = 25.0

    # --- the static scene ----------------------------------------------------------------------
    def start(self, ev) -> None:

        vis = self.vis
        self.frame = f = s3.GridFrame.of(ev)
        cs = f.cell_size
        b = s3.buildings_mesh(ev.buildings)
        bounds = None if b is None else (*b[0][:, :2].min(axis=0), *b[0][:, :2].max(axis=0))
        s3.setup_viewer(vis, f, bounds)
        if b is not None:
            vis["world/buildings"].set_object(s3.mc_mesh(b[0], b[1], vertex_colours=b[2]))
        self.draw_private_areas(ev.regions)
        for name, cell in (("start", ev.start_cell), ("goal", ev.goal_cell)):
            vis[f"world/endpoints/{name}"].set_object(g.Sphere(0.35 * cs), g.MeshLambertMaterial(color=0xFFD000))
            vis[f"world/endpoints/{name}"].set_transform(s3.transform(translation=f.centre(cell)))
        self.regions = {int(r.index): r for r in ev.regions}
        # a model without r_high spheres (the camera model: a region's risk is what the camera
        # resolves of its yard, drawn above) has only its r_low zones (presence denied) drawn
        self.spheres_high = risk_model_traits(getattr(ev, "risk_model", "")).r_high_spheres
        unknown = [r for r in ev.regions if not r.known_before_flight] if self.spheres_high else []
        if unknown:
            m = s3.spheres_mesh([r.centre for r in unknown], [r.r_high_m for r in unknown], subdivisions=1)
            if m is not None:
                vis["world/regions/unknown"].set_object(s3.mc_mesh(*m, colour=s3.SPHERE_UNKNOWN, opacity=0.12))
        self.add_known([r.index for r in ev.regions if r.known_before_flight], name="prior")
        self.tracker.start(ev.reference)
        ref = [(f.centre(a), f.centre(b)) for a, b in zip(self.tracker.reference, self.tracker.reference[1:]) if a != b]
        t = s3.tubes_mesh(ref, 0.22 * cs)
        if t is not None:
            vis["world/paths/reference"].set_object(s3.mc_mesh(*t, colour=s3.hex_colour(s3.PATH_COLOURS["reference"]),
                                                               basic=True))
        self.uav_scale = max(1.0, s3.UAV_SIZE_CELLS * cs / s3.M100_SPAN_M)
        self.frustum_length_m = 2.5 * cs
        self._draw_uav()
        self.pose_uav(f.centre(ev.start_cell), np.array([0.0, 0.0, 0.0, 1.0]), -np.pi / 2, 0.0)

    def draw_private_areas(self, regions) -> dict[str, int]:
        """Draw ``self.private_areas`` as one mesh per class under world/private_areas/<class>
        (``regions``: RunStarted's RegionInfo, for each region's class); returns class ->
        triangles drawn."""
        self.area_classes = {}
        polys = getattr(self.private_areas, "polygons", self.private_areas)
        if polys is None:
            return self.area_classes
        cls_of = {int(r.index): str(r.cls) for r in regions}
        groups: dict[str, list] = {}
        for i, geom in enumerate(polys):
            if i in cls_of:
                groups.setdefault(cls_of[i], []).append(geom)
        for cls, geoms in sorted(groups.items()):
            m = pa.ground_mesh(geoms, pa.AREA_Z_M)
            if m is None:
                continue
            colour = s3.hex_colour(np.asarray(pa.area_rgb(cls)) * 255)
            self.vis[f"world/private_areas/{cls}"].set_object(
                s3.mc_mesh(m[0], m[1], colour=colour, opacity=pa.AREA_OPACITY_3D, basic=True))
            self.area_classes[cls] = int(len(m[1]))
        return self.area_classes

    def _draw_uav(self) -> None:

        vis = self.vis
        k = self.uav_scale
        vis["world/uav/model"].set_transform(s3.transform(scale=k))
        for part in s3.m100_parts():
            node = vis[f"world/uav/model/{'gimbal/' if part.on_gimbal else ''}{part.name}"]
            colour = s3.hex_colour(np.asarray(part.rgba[:3]) * 255)
            mat = g.MeshLambertMaterial(color=colour)
            # (meshcat 0.3.2's ObjMeshGeometry has a broken constructor: MeshGeometry(text, "obj"))
            geom = g.MeshGeometry(part.obj_text, "obj") if part.obj_text is not None else g.Box(list(part.box_size))
            node.set_object(geom, mat)
            node.set_transform(part.pose)
        v, fc = s3.frustum_mesh(self.hfov_deg, self.aspect, self.frustum_length_m)
        vis["world/uav/frustum/faces"].set_object(s3.mc_mesh(v, fc, colour=s3.FRUSTUM_COLOUR, opacity=0.22, basic=True))
        vis["world/uav/frustum/edges"].set_object(g.LineSegments(g.PointsGeometry(s3.frustum_edges(
            self.hfov_deg, self.aspect, self.frustum_length_m)), g.LineBasicMaterial(color=0x806000)))

    def uav_matrices(self, position, attitude, gimbal_pitch: float, gimbal_yaw: float):
        """(world/uav, world/uav/model/gimbal, world/uav/frustum) 4x4 transforms of a pose."""
        body = s3.transform(s3.quat_matrix(attitude), position)
        rg = s3.gimbal_matrix(float(gimbal_pitch), float(gimbal_yaw))
        head = s3.transform(rg, self.mount)                    # inside the scaled model
        frustum = s3.transform(rg, self.mount * self.uav_scale)
        return body, head, frustum

    def pose_uav(self, position, attitude, gimbal_pitch: float, gimbal_yaw: float) -> None:
        body, head, frustum = self.uav_matrices(position, attitude, gimbal_pitch, gimbal_yaw)
        self.vis["world/uav"].set_transform(body)
        self.vis["world/uav/model/gimbal"].set_transform(head)
        self.vis["world/uav/frustum"].set_transform(frustum)

    # --- what changes ---------------------------------------------------------------------------
    def add_known(self, indices, name: str | None = None) -> str | None:
        """Draw r_low / r_high spheres of regions that became known; returns the group's path
        (world/regions/known/<name>) or None if none was new."""
        new = [int(i) for i in indices if int(i) in self.regions and int(i) not in self.known]
        if not new:
            return None
        self.known.update(new)
        rs = [self.regions[i] for i in new]
        name = name or f"{self.known_groups:04d}"
        self.known_groups += 1
        path = f"world/regions/known/{name}"
        lo = s3.spheres_mesh([r.centre for r in rs], [r.r_low_m for r in rs], subdivisions=1)
        hi = s3.spheres_mesh([r.centre for r in rs], [r.r_high_m for r in rs], subdivisions=1) \
            if getattr(self, "spheres_high", True) else None
        if lo is not None:
            self.vis[f"{path}/low"].set_object(s3.mc_mesh(*lo, colour=s3.SPHERE_LOW, opacity=0.35))
        if hi is not None:
            self.vis[f"{path}/high"].set_object(s3.mc_mesh(*hi, colour=s3.SPHERE_HIGH, opacity=0.16))
        return path

    def draw_trajectory(self, path: str) -> None:
        """Draw the tracker's trajectory (edges not on the reference) under ``path``/<label>."""
        if self.frame is None:
            return
        segs = s3.segments_by_label(self.tracker, self.frame)
        w = 0.34 * self.frame.cell_size
        for label in s3.PATH_COLOURS:
            node = self.vis[f"{path}/{label}"]
            t = s3.tubes_mesh(segs[label], w) if label in segs else None
            if t is None:
                node.delete()
            else:
                node.set_object(s3.mc_mesh(*t, colour=s3.hex_colour(s3.PATH_COLOURS[label]), basic=True))

    def note(self, ev) -> str | None:
        """Mark a vehicle event where it happened (crash / failsafe: a red sphere)."""

        if self.frame is None or ev.event not in ("crash", "failsafe", "limit"):
            return None
        path = f"world/notes/{self.notes:03d}"
        self.notes += 1
        self.vis[path].set_object(g.Sphere(0.4 * self.frame.cell_size), g.MeshLambertMaterial(color=0xFF0000))
        self.vis[path].set_transform(s3.transform(translation=ev.position))
        return path
