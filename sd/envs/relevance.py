"""Resolve the geom selectors of `configs/tasks.yaml` on a compiled MuJoCo model into
lookup tables from segmentation values to part ids and to "background".

Lookup tables are indexed by `segmentation value + 2`, so index 0 is NOT_A_GEOM (-2),
index 1 is NOTHING (-1, the skybox) and index 2 + g is geom g; one numpy gather turns a
segmentation frame into a part map or a background mask.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from sd.errors import UserError

LUT_OFFSET = 2


def _names(model, objtype, count) -> dict[str, int]:
    out = {}
    for i in range(count):
        name = mujoco.mj_id2name(model, objtype, i)
        if name:
            out[name] = i
    return out


def _lookup(kind: str, names: dict[str, int], name: str, where: str) -> int:
    if name not in names:
        raise UserError(f"{where}: unknown {kind} {name!r}; valid: {', '.join(sorted(names))}")
    return names[name]


class GeomIndex:
    """Name lookups and body-subtree membership of one model."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.geoms = _names(model, mujoco.mjtObj.mjOBJ_GEOM, model.ngeom)
        self.bodies = _names(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody)
        parent = np.asarray(model.body_parentid)
        # ancestors[b] = set of bodies on the path from b up to the world body (inclusive)
        self._ancestors = []
        for b in range(model.nbody):
            chain, node = {b}, b
            while node != 0:
                node = int(parent[node])
                chain.add(node)
            self._ancestors.append(chain)
        self.geom_body = np.asarray(model.geom_bodyid)

    def select(self, selector: dict, where: str) -> set[int]:
        """Geom ids a selector picks (see tasks.yaml for the keys)."""
        def geoms_of(key: str) -> set[int]:
            ids: set[int] = set()
            for name in selector.get(key, []):
                ids.add(_lookup("geom", self.geoms, name, where))
            return ids

        def body_geoms(key: str, subtree: bool) -> set[int]:
            ids: set[int] = set()
            for name in selector.get(key, []):
                b = _lookup("body", self.bodies, name, where)
                for g, gb in enumerate(self.geom_body):
                    if (b in self._ancestors[gb]) if subtree else gb == b:
                        ids.add(g)
            return ids

        chosen = geoms_of("geoms") | body_geoms("bodies", False) | body_geoms("subtrees", True)
        removed = (geoms_of("exclude_geoms") | body_geoms("exclude_bodies", False)
                   | body_geoms("exclude_subtrees", True))
        return chosen - removed


def drawable(model: mujoco.MjModel, geom: int) -> bool:
    """Whether the default scene options draw this geom (groups 0-2, alpha > 0)."""
    return model.geom_group[geom] < 3 and model.geom_rgba[geom][3] > 0


@dataclass(frozen=True)
class GeomSets:
    part_names: tuple[str, ...]       # part k (1-based in obs["parts"]) = part_names[k - 1]
    part_geoms: tuple[tuple[int, ...], ...]
    background_geoms: tuple[int, ...]
    part_lut: np.ndarray              # (ngeom + 2,) uint8: segmentation + 2 -> part id, 0 none
    background_lut: np.ndarray        # (ngeom + 2,) bool: segmentation + 2 -> is background

    def parts(self, segmentation: np.ndarray) -> np.ndarray:
        """(H, W) int32 segmentation -> (H, W) uint8 part ids."""
        return self.part_lut[segmentation + LUT_OFFSET]

    def background(self, segmentation: np.ndarray) -> np.ndarray:
        """(H, W) int32 segmentation -> (H, W) bool, True where a video may show."""
        return self.background_lut[segmentation + LUT_OFFSET]


def resolve(model: mujoco.MjModel, parts: dict[str, dict], background: dict,
            where: str) -> GeomSets:
    """parts: part name -> selector (ordered); background: selector. `where` names the task
    and variant in error messages."""
    index = GeomIndex(model)
    part_lut = np.zeros(model.ngeom + LUT_OFFSET, np.uint8)
    owner: dict[int, str] = {}
    part_geoms = []
    for k, (part, selector) in enumerate(parts.items(), start=1):
        geoms = index.select(selector, f"{where}, part {part!r}")
        if not any(drawable(model, g) for g in geoms):
            raise UserError(f"{where}, part {part!r}: selects no drawn geom (check the names)")
        for g in geoms:
            if g in owner:
                raise UserError(f"{where}: geom {g} is in parts {owner[g]!r} and {part!r}; "
                                f"a geom belongs to one part")
            owner[g] = part
            part_lut[g + LUT_OFFSET] = k
        part_geoms.append(tuple(sorted(geoms)))
    bg = index.select(background, f"{where}, background")
    overlap = sorted(bg & set(owner))
    if overlap:
        raise UserError(f"{where}: geoms {overlap} are both background and relevant "
                        f"(part {owner[overlap[0]]!r}); a distracted frame would overwrite them")
    background_lut = np.zeros(model.ngeom + LUT_OFFSET, bool)
    background_lut[1] = True                                   # NOTHING: the skybox
    background_lut[[g + LUT_OFFSET for g in bg]] = True
    return GeomSets(part_names=tuple(parts), part_geoms=tuple(part_geoms),
                    background_geoms=tuple(sorted(bg)), part_lut=part_lut,
                    background_lut=background_lut)
