"""The planner's belief built from perception's region updates (the loop's *Knowledge*).

See :mod:`scmp_sim.mission.loop`'s docstring: obstacles come from the map; a private update marks
the building cells it covers (snapped to the nearest building cell within one cell, else dropped);
a detection that is not a true region of that class becomes an *extra* region of the belief.
Imports: numpy, planner.
"""

from __future__ import annotations

import math

import numpy as np

from planner.model import GridWorld
from planner.online import Knowledge

class Belief:
    """The planner's knowledge built from perception (see the module docstring, *Knowledge*).

    ``knowledge`` (planner.online.Knowledge) is over the true regions plus any extra regions the
    detections made up; indices < ``n_true`` are the world's own regions."""

    def __init__(self, world: GridWorld, camera, prior: np.ndarray) -> None:
        self.world = world
        self.camera = camera
        self.n_true = world.n_regions
        self.names = [rc.name for rc in world.risk_classes]
        self.centres = [tuple(int(v) for v in c) for c in world.region_centres]
        self.classes = [int(k) for k in world.region_classes]
        self.index = {(c, k): i for i, (c, k) in enumerate(zip(self.centres, self.classes))}
        self.knowledge = Knowledge(world, camera, prior)
        self._extras = 0

    def _snap(self, u) -> list[tuple[int, int, int]]:
        obs = self.world.obstacles
        shape = obs.shape
        cells = [tuple(int(v) for v in c) for c in u.cells
                 if all(0 <= int(c[i]) < shape[i] for i in range(3)) and obs[tuple(int(v) for v in c)]]
        if cells:
            return cells
        i0, j0, k0 = (int(v) for v in u.cell)
        best, bd = None, math.inf
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                c = (i0 + di, j0 + dj, k0)
                if all(0 <= c[i] < shape[i] for i in range(3)) and obs[c]:
                    d = di * di + dj * dj
                    if d < bd:
                        best, bd = c, d
        return [best] if best is not None else []

    def apply(self, updates: list) -> tuple[list[int], list, int, list[tuple[int, int, int]]]:
        """Apply region updates: (newly known planner indices, extra regions as (index, cell,
        class), dropped private detections, detected obstacle cells the map lacks)."""
        want: list[int] = []
        extras: list[tuple[tuple[int, int, int], int]] = []
        dropped = 0
        obstacle_cells: list[tuple[int, int, int]] = []
        obs = self.world.obstacles
        for u in updates:
            if getattr(u, "kind", "private") != "private":
                for c in getattr(u, "cells", ()):
                    c = tuple(int(v) for v in c)
                    if all(0 <= c[i] < obs.shape[i] for i in range(3)) and not obs[c]:
                        obstacle_cells.append(c)
                continue
            cls = str(u.cls).strip().lower()
            if cls not in self.names:
                dropped += 1
                continue
            k = self.names.index(cls)
            cells = self._snap(u)
            if not cells:
                dropped += 1
                continue
            for c in cells:
                i = self.index.get((c, k))
                if i is None:
                    extras.append((c, k))
                else:
                    want.append(i)
        known = self.knowledge.known
        extra_out = []
        if extras:
            for c, k in extras:
                if (c, k) in self.index:
                    continue
                self.index[(c, k)] = len(self.centres)
                self.centres.append(c)
                self.classes.append(k)
                extra_out.append((len(self.centres) - 1, c, self.names[k]))
            if extra_out:
                w = self.world
                bw = w.with_extra_regions(np.array(self.centres[self.n_true:], dtype=np.int64).reshape(-1, 3),
                                          np.array(self.classes[self.n_true:], dtype=np.int64))
                mask = np.zeros(len(self.centres), dtype=bool)
                mask[:len(known)] = known
                mask[[e[0] for e in extra_out]] = True
                mask[want] = True
                new = [i for i in sorted(set(want)) if not known[i]] + [e[0] for e in extra_out]
                self.knowledge = Knowledge(bw, self.camera, mask)
                return new, extra_out, dropped, obstacle_cells
        new = self.knowledge.detect(np.array(sorted(set(want)), dtype=np.int64)).tolist() if want else []
        return [int(i) for i in new], extra_out, dropped, obstacle_cells
