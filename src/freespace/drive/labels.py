"""The class merge table of drivable free-space segmentation, as data, and the vectorised merges it drives.

Every source data set has its own label space; a :class:`LabelScheme` says, per source, which of our classes each
source label becomes (or the ignore index). The merges are 256-entry lookup tables applied to whole maps.

Source label spaces (the names the tables use):

* BDD100K drivable maps, 2018 release (``*_drivable_id.png``): 0 ``background``, 1 ``direct`` (the lane the car
  drives in: ego lane), 2 ``alternative`` (any other lane it could move to). The later release
  (``labels/drivable/masks``) stores 0 direct, 1 alternative, 2 background (BDD100K toolkit ``label/label.py``
  ``drivables`` and ``label/to_mask.py``, background drawn as ``len(drivables) - 1``);
  :func:`bdd_mask_to_drivable_id` turns it into the 2018 ids, which every merge here takes.
* BDD100K object categories (``labels[*].category`` in the detection JSON): those listed in
  ``bdd_obstacle_categories`` become class ``obstacle`` where they stand on the drivable area (see
  :func:`merge_bdd`).
* KITTI road (``gt_image_2``): magenta (255, 0, 255) road, red (255, 0, 0) not road, black (0, 0, 0) outside the
  evaluated area; ``um_lane`` files mark the ego lane in magenta. Source names: ``not_road``, ``road`` (lane not
  known: no lane file), ``ego_lane``, ``other_road`` (road outside the ego lane, where a lane file is given),
  ``invalid``.
* Cityscapes ``gtFine_labelIds``: ids 0..33 (7 road, 24 person, 26 car, ...); ids a table leaves out become the
  scheme's ``background`` class.
* CamVid, 12-class ids of the SegNet tutorial's ``*annot`` maps: 0 Sky, 1 Building, 2 Pole, 3 Road, 4 Pavement,
  5 Tree, 6 SignSymbol, 7 Fence, 8 Car, 9 Pedestrian, 10 Bicyclist, 11 Unlabelled (:data:`CAMVID_NAMES`).
* IDD level-1 ids (IDD-Lite ``*_label.png``; full IDD ``*_gtFine_labellevel1Ids.png``, the same ids): 0 drivable,
  1 non-drivable, 2 living things, 3 vehicles, 4 roadside objects, 5 far objects, 6 sky, 255 ignore
  (:data:`IDD_NAMES`).

A source that does not say which lane a road pixel belongs to (Cityscapes, KITTI without a lane file) maps its
road to the ignore index in the four-class ``default`` scheme: neither lane class would be true. Use ``binary`` or
``drivable_obstacles`` to train or evaluate drivable area on such sources.

Partial ("set-valued") labels say what a pixel may be where a source knows less than our classes: CamVid and IDD
mark road surface, but not whether it is the ego lane, another lane, or road that is not drivable (a parking deck,
the far side of a divider), nor whether a car stands on the drivable area (an obstacle) or beside it (background).
A scheme's ``partial`` table names such sets of class ids; their label ids follow the classes
(``num_classes + i`` for the i-th set) and stay below the ignore index. A loss learns from a partial pixel through
the sum of the probabilities of the classes it allows (:meth:`LabelScheme.allowed_matrix`); a binary drivable
evaluation reads them through :meth:`LabelScheme.drivable_target_lut`. The built-in schemes name two sets,
``road_surface`` (background or any drivable class) and ``not_drivable`` (background or obstacle).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

import numpy as np

from freespace.core.errors import FreespaceInputError

#: 2018 BDD100K drivable ids, in id order.
BDD_DRIVABLE_NAMES: tuple[str, ...] = ("background", "direct", "alternative")
#: Later BDD100K drivable mask value -> 2018 id (0 direct -> 1, 1 alternative -> 2, 2 background -> 0).
BDD_MASK_TO_ID: tuple[int, ...] = (1, 2, 0)
#: 2018 ``*_drivable_color.png`` colour per 2018 id.
BDD_2018_COLORS: tuple[tuple[int, int, int], ...] = ((0, 0, 0), (255, 0, 0), (0, 0, 255))
#: Later ``labels/drivable/colormaps`` colour per 2018 id (the toolkit's palette: direct (219, 94, 86),
#: alternative (86, 211, 219), background black).
BDD_LATER_COLORS: tuple[tuple[int, int, int], ...] = ((0, 0, 0), (219, 94, 86), (86, 211, 219))
#: KITTI road ``gt_image_2`` colours.
KITTI_ROAD_COLOR = (255, 0, 255)
KITTI_NOT_ROAD_COLOR = (255, 0, 0)
KITTI_INVALID_COLOR = (0, 0, 0)
#: KITTI source label names a scheme's ``kitti`` table must map.
KITTI_SOURCE_NAMES: tuple[str, ...] = ("not_road", "road", "ego_lane", "other_road", "invalid")
#: Cityscapes labelIds range (0..33; the license plate, -1, is not drawn in labelIds images).
CITYSCAPES_MAX_ID = 33
CITYSCAPES_NAMES: tuple[str, ...] = (
    "unlabeled", "ego vehicle", "rectification border", "out of roi", "static", "dynamic", "ground", "road",
    "sidewalk", "parking", "rail track", "building", "wall", "fence", "guard rail", "bridge", "tunnel", "pole",
    "polegroup", "traffic light", "traffic sign", "vegetation", "terrain", "sky", "person", "rider", "car", "truck",
    "bus", "caravan", "trailer", "train", "motorcycle", "bicycle",
)  # fmt: skip

#: BDD100K categories (2018 and later names) that are obstacles on the road.
BDD_OBSTACLE_CATEGORIES: tuple[str, ...] = (
    "car", "truck", "bus", "train", "trailer", "motorcycle", "motor", "bicycle", "bike", "person", "pedestrian",
    "rider", "other vehicle", "other person", "traffic cone",
)  # fmt: skip
#: Cityscapes obstacle ids: dynamic, person, rider, car, truck, bus, caravan, trailer, train, motorcycle, bicycle.
CITYSCAPES_OBSTACLE_IDS: tuple[int, ...] = (5, 24, 25, 26, 27, 28, 29, 30, 31, 32, 33)
#: Cityscapes ids no scheme should learn from: unlabeled, ego vehicle, rectification border, out of roi, and the
#: ambiguous flat classes parking and rail track (Cityscapes ignores them in evaluation too).
CITYSCAPES_IGNORE_IDS: tuple[int, ...] = (0, 1, 2, 3, 9, 10)
CITYSCAPES_ROAD_ID = 7

#: CamVid 12-class ids (SegNet tutorial), in id order; 11 is Unlabelled.
CAMVID_NAMES: tuple[str, ...] = (
    "sky", "building", "pole", "road", "pavement", "tree", "sign_symbol", "fence", "car", "pedestrian", "bicyclist",
    "unlabelled",
)  # fmt: skip
CAMVID_MAX_ID = 11
CAMVID_ROAD_ID = 3
CAMVID_UNLABELLED_ID = 11
#: CamVid obstacle ids: Car, Pedestrian, Bicyclist (for an obstacle IoU where the source labels them).
CAMVID_OBSTACLE_IDS: tuple[int, ...] = (8, 9, 10)
#: IDD level-1 ids 0..6 in id order (IDD-Lite's labels; the full IDD's ``level1Id`` column of ``anue_labels.py``
#: has the same ids: road, parking and drivable fallback are 0, the void labels 255).
IDD_NAMES: tuple[str, ...] = (
    "drivable", "non_drivable", "living_things", "vehicles", "roadside_objects", "far_objects", "sky",
)  # fmt: skip
IDD_MAX_ID = 6
IDD_DRIVABLE_ID = 0
IDD_IGNORE_ID = 255
#: IDD level-1 obstacle ids: living things, vehicles (IDD-Lite and full IDD alike).
IDD_LITE_OBSTACLE_IDS: tuple[int, ...] = (2, 3)

#: What "ignore" is called where a table may name classes (JSON).
IGNORE_NAME = "ignore"
#: Names of the partial label sets the built-in schemes define and the CamVid / IDD defaults look for.
ROAD_SURFACE = "road_surface"
NOT_DRIVABLE = "not_drivable"


#: The keys of a label scheme's dict (:meth:`LabelScheme.to_dict`).
_SCHEME_KEYS = frozenset({
    "name", "classes", "palette", "ignore_index", "background", "obstacle", "bdd_drivable",
    "bdd_obstacle_categories", "kitti", "cityscapes", "partial", "camvid", "idd",
})  # fmt: skip


@dataclass(frozen=True)
class _SchemeNames:
    """The names a scheme's dict may use for its values (:meth:`LabelScheme.from_dict`): class names, partial set
    names and ``"ignore"``, read into ids."""

    classes: Sequence[str]
    ignore_index: int
    partial_names: tuple[str, ...]

    @classmethod
    def of(cls, data: Mapping[str, Any]) -> _SchemeNames:
        """The classes, ignore index and partial set names of a scheme's dict, checked."""
        classes = data["classes"]
        if not isinstance(classes, list | tuple) or not all(isinstance(c, str) for c in classes):
            raise FreespaceInputError(f"'classes' must be a list of names, got {classes!r}")
        ignore_index = data.get("ignore_index", 255)
        if isinstance(ignore_index, bool) or not isinstance(ignore_index, int):
            raise FreespaceInputError(f"'ignore_index' must be an integer, got {ignore_index!r}")
        raw_partial = data.get("partial", {})
        if not isinstance(raw_partial, Mapping):
            raise FreespaceInputError(f"'partial' must be an object (set name -> class list), got {raw_partial!r}")
        return cls(classes, ignore_index, tuple(str(k) for k in raw_partial))

    def resolve(self, value: object, where: str, *, ignore: bool = True, sets: bool = False) -> int:
        """The id of a class id or name (``"ignore"`` with ``ignore``; a partial set's name with ``sets``)."""
        classes, partial_names = self.classes, self.partial_names
        if isinstance(value, str):
            if ignore and value == IGNORE_NAME:
                return self.ignore_index
            if value in classes:
                return list(classes).index(value)
            if sets and value in partial_names:
                return len(classes) + partial_names.index(value)
            known = ", ".join(classes)
            if sets and partial_names:
                known += f"; partial sets: {', '.join(partial_names)}"
            extra = " (or 'ignore')" if ignore else ""
            raise FreespaceInputError(f"{where}: unknown class {value!r}; classes: {known}{extra}")
        if isinstance(value, bool) or not isinstance(value, int):
            raise FreespaceInputError(f"{where}: expected a class id or name, got {value!r}")
        return value

    def table(self, data: Mapping[str, Any], key: str) -> dict[str, int]:
        """The source table ``data[key]`` (source label -> class, partial set or ignore), values as ids."""
        raw = data.get(key, {})
        if not isinstance(raw, Mapping):
            raise FreespaceInputError(f"{key!r} must be an object (source label -> class), got {raw!r}")
        return {str(k): self.resolve(v, f"{key}[{k!r}]", sets=True) for k, v in raw.items()}

    def id_table(self, data: Mapping[str, Any], key: str, valid: str) -> dict[int, int]:
        """:meth:`table` of a source whose labels are integer ids (``valid`` says which, for the error)."""
        out: dict[int, int] = {}
        for k, value in self.table(data, key).items():
            try:
                out[int(k)] = value
            except ValueError:
                raise FreespaceInputError(f"{key}: keys must be {valid}, got {k!r}") from None
        return out

    def partial_sets(self, raw_partial: Mapping[str, Any]) -> dict[str, tuple[int, ...]]:
        """``partial``: set name -> its class ids (names or ids in the dict; not ``"ignore"``)."""
        partial: dict[str, tuple[int, ...]] = {}
        for set_name, members in raw_partial.items():
            if not isinstance(members, list | tuple):
                raise FreespaceInputError(
                    f"partial[{set_name!r}] must be a list of class ids or names, got {members!r}"
                )
            partial[str(set_name)] = tuple(self.resolve(m, f"partial[{set_name!r}]", ignore=False) for m in members)
        return partial


@dataclass(frozen=True)
class LabelScheme:
    """Our classes and the tables that map every source label space onto them.

    Class ids are the positions in ``classes``; partial label ids follow them (``num_classes + i`` for the i-th
    entry of ``partial``); every source table value is a class id, a partial id or ``ignore_index``.

    Attributes:
        name: the scheme's name (``"default"``, ``"binary"``, ... or a user's).
        classes: class names by id, unique, non-empty; at most ``ignore_index`` of them.
        palette: an RGB colour (0..255 each) per class, for overlays.
        ignore_index: the label of pixels no loss or metric counts; 1..255, greater than every class id.
        background: the class of source labels no table names (Cityscapes ids left out).
        obstacle: the class BDD100K obstacles cut out of the drivable area become (``binary``: background).
        bdd_drivable: 2018 BDD100K drivable name (``background``, ``direct``, ``alternative``) -> class.
        bdd_obstacle_categories: BDD100K label categories that are obstacles (case-insensitive).
        kitti: KITTI source name (see :data:`KITTI_SOURCE_NAMES`) -> class.
        cityscapes: Cityscapes labelId (0..33) -> class; ids left out become ``background``.
        partial: named sets of class ids a pixel may be (partial labels), in id order: each of at least 2 distinct
            class ids, its name neither a class name nor ``"ignore"``; stored sorted. Empty: no partial labels.
        camvid: CamVid id (0..11) -> class or partial id; ids left out take the default of
            :func:`default_camvid_table` (road to ``road_surface``, the rest to ``not_drivable``, 11 ignored, for
            the built-in schemes).
        idd: IDD level-1 id (0..6, 255) -> class or partial id; ids left out take the default of
            :func:`default_idd_table`.
    """

    name: str
    classes: tuple[str, ...]
    palette: tuple[tuple[int, int, int], ...]
    bdd_drivable: Mapping[str, int]
    kitti: Mapping[str, int]
    cityscapes: Mapping[int, int]
    obstacle: int
    background: int = 0
    ignore_index: int = 255
    bdd_obstacle_categories: tuple[str, ...] = BDD_OBSTACLE_CATEGORIES
    partial: Mapping[str, tuple[int, ...]] = field(default_factory=dict)
    camvid: Mapping[int, int] = field(default_factory=dict)
    idd: Mapping[int, int] = field(default_factory=dict)
    # The partial sets' order gives their ids; mappings compare equal in any order, so equality needs it too.
    _partial_order: tuple[str, ...] = field(default=(), init=False, repr=False)
    _hash: int = field(default=0, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _validate(self)
        # Immutable views and a normal form, so two equal schemes compare and hash equal.
        object.__setattr__(self, "classes", tuple(self.classes))
        object.__setattr__(self, "palette", tuple(tuple(int(c) for c in rgb) for rgb in self.palette))
        drivable = {k: int(self.bdd_drivable[k]) for k in BDD_DRIVABLE_NAMES}
        object.__setattr__(self, "bdd_drivable", MappingProxyType(drivable))
        object.__setattr__(self, "kitti", MappingProxyType({k: int(self.kitti[k]) for k in KITTI_SOURCE_NAMES}))
        object.__setattr__(
            self, "cityscapes", MappingProxyType({int(k): int(v) for k, v in sorted(self.cityscapes.items())})
        )
        object.__setattr__(
            self, "bdd_obstacle_categories", tuple(sorted({c.strip().lower() for c in self.bdd_obstacle_categories}))
        )
        partial = {str(k): tuple(sorted(int(i) for i in v)) for k, v in self.partial.items()}
        object.__setattr__(self, "partial", MappingProxyType(partial))
        object.__setattr__(self, "_partial_order", tuple(partial))
        camvid, idd = default_camvid_table(self), default_idd_table(self)
        camvid.update({int(k): int(v) for k, v in self.camvid.items()})
        idd.update({int(k): int(v) for k, v in self.idd.items()})
        object.__setattr__(self, "camvid", MappingProxyType(dict(sorted(camvid.items()))))
        object.__setattr__(self, "idd", MappingProxyType(dict(sorted(idd.items()))))
        key = json.dumps(self.to_dict(), sort_keys=True)
        if partial:  # sort_keys loses the sets' order, which gives their ids
            key += json.dumps(list(partial))
        object.__setattr__(self, "_hash", hash(key))

    def __hash__(self) -> int:
        return self._hash

    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]:
        # Mapping proxies do not pickle; rebuild from the dict form (DataLoader workers pickle datasets).
        return (LabelScheme.from_dict, (self.to_dict(),))

    @property
    def num_classes(self) -> int:
        """Number of classes (the ignore index excluded)."""
        return len(self.classes)

    @property
    def num_labels(self) -> int:
        """Number of label ids below the ignore index in use: the classes, then the partial sets."""
        return len(self.classes) + len(self.partial)

    def class_id(self, name: str) -> int:
        """The id of class ``name``; ``"ignore"`` gives ``ignore_index``.

        Raises:
            FreespaceInputError: no class of that name (partial sets are not classes: see :meth:`partial_id`).
        """
        if name == IGNORE_NAME:
            return self.ignore_index
        try:
            return self.classes.index(name)
        except ValueError:
            raise FreespaceInputError(
                f"scheme {self.name!r} has no class {name!r}; classes: {', '.join(self.classes)}"
            ) from None

    def partial_id(self, name: str) -> int:
        """The label id of partial set ``name``: ``num_classes + `` its position in ``partial``.

        Raises:
            FreespaceInputError: no partial set of that name.
        """
        try:
            return self.num_classes + self._partial_order.index(name)
        except ValueError:
            sets = ", ".join(self._partial_order) or "none"
            raise FreespaceInputError(
                f"scheme {self.name!r} has no partial label set {name!r}; partial sets: {sets}"
            ) from None

    @cached_property
    def drivable_classes(self) -> tuple[int, ...]:
        """Class ids that are drivable: every class but ``background`` and ``obstacle``."""
        return tuple(i for i in range(self.num_classes) if i not in (self.background, self.obstacle))

    def allowed_matrix(self) -> np.ndarray:
        """Which classes each label value allows, for a loss over partial labels.

        Returns:
            (256, num_classes) bool, read-only: row v is one-hot for a class id v, the set's classes for a partial
            id v, and all False (no supervision) for the ignore index and every unused value. A partial-label loss
            is ``-log(sum(softmax(logits)[allowed[v]]))``.
        """
        return self._allowed

    @cached_property
    def _allowed(self) -> np.ndarray:
        allowed = np.zeros((256, self.num_classes), dtype=bool)
        allowed[np.arange(self.num_classes), np.arange(self.num_classes)] = True
        for i, ids in enumerate(self.partial.values()):
            allowed[self.num_classes + i, list(ids)] = True
        allowed.setflags(write=False)
        return allowed

    def drivable_target_lut(self) -> np.ndarray:
        """Label value -> binary drivable target, for evaluating drivable area on any source.

        Returns:
            (256,) uint8, read-only: 1 for a drivable class (:attr:`drivable_classes`), for the partial set named
            ``road_surface`` and for a partial set of drivable classes only; 0 for ``background``, ``obstacle``
            and a partial set without a drivable class (``not_drivable``); 255 (not counted) for the ignore index,
            unused values and a partial set that mixes drivable and other classes under another name.
        """
        return self._drivable_target

    @cached_property
    def _drivable_target(self) -> np.ndarray:
        lut = np.full(256, 255, dtype=np.uint8)
        drivable = set(self.drivable_classes)
        for c in range(self.num_classes):
            lut[c] = 1 if c in drivable else 0
        for i, (name, ids) in enumerate(self.partial.items()):
            n = len(drivable.intersection(ids))
            lut[self.num_classes + i] = 1 if name == ROAD_SURFACE or n == len(ids) else 0 if n == 0 else 255
        lut.setflags(write=False)
        return lut

    # --- lookup tables (256 entries, uint8; a source value with no entry maps to UNMAPPED) ---

    @cached_property
    def bdd_lut(self) -> np.ndarray:
        """(256,) int16: 2018 BDD100K drivable id -> class; -1 for values outside 0..2."""
        return _lut({i: self.bdd_drivable[n] for i, n in enumerate(BDD_DRIVABLE_NAMES)})

    @cached_property
    def cityscapes_lut(self) -> np.ndarray:
        """(256,) int16: Cityscapes labelId -> class; -1 for values outside 0..33."""
        table = {i: self.background for i in range(CITYSCAPES_MAX_ID + 1)}
        table.update(self.cityscapes)
        return _lut(table)

    @cached_property
    def camvid_lut(self) -> np.ndarray:
        """(256,) int16: CamVid id -> class or partial id; -1 for values outside 0..11."""
        return _lut(self.camvid)

    @cached_property
    def idd_lut(self) -> np.ndarray:
        """(256,) int16: IDD level-1 id -> class or partial id; -1 for values outside 0..6 and 255."""
        return _lut(self.idd)

    @cached_property
    def palette_array(self) -> np.ndarray:
        """(num_classes, 3) uint8 RGB colour per class."""
        return np.asarray(self.palette, dtype=np.uint8).reshape(-1, 3)

    @cached_property
    def partial_palette_array(self) -> np.ndarray:
        """(len(partial), 3) uint8 RGB colour per partial set: its first class other than ``background``; grey
        (128, 128, 128) for a set without one."""
        colours = [
            next((self.palette[c] for c in ids if c != self.background), (128, 128, 128))
            for ids in self.partial.values()
        ]
        return np.asarray(colours, dtype=np.uint8).reshape(-1, 3)

    @cached_property
    def _obstacle_set(self) -> frozenset[str]:
        return frozenset(self.bdd_obstacle_categories)

    def is_bdd_obstacle(self, category: str) -> bool:
        """Whether a BDD100K label category is an obstacle under this scheme (case-insensitive)."""
        return category.strip().lower() in self._obstacle_set

    # --- JSON ---

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict :meth:`from_dict` reads back to an equal scheme (class ids, not names, as values).

        ``partial`` is left out when empty, ``camvid`` and ``idd`` when they are the defaults the scheme's names
        give: a scheme of before partial labels keeps its dict (and JSON, and hash) byte for byte.
        """
        out: dict[str, Any] = {
            "name": self.name,
            "classes": list(self.classes),
            "palette": [list(rgb) for rgb in self.palette],
            "ignore_index": self.ignore_index,
            "background": self.background,
            "obstacle": self.obstacle,
            "bdd_drivable": dict(self.bdd_drivable),
            "bdd_obstacle_categories": list(self.bdd_obstacle_categories),
            "kitti": dict(self.kitti),
            "cityscapes": {str(k): v for k, v in self.cityscapes.items()},
        }
        if self.partial:
            out["partial"] = {k: list(v) for k, v in self.partial.items()}
        if dict(self.camvid) != default_camvid_table(self):
            out["camvid"] = {str(k): v for k, v in self.camvid.items()}
        if dict(self.idd) != default_idd_table(self):
            out["idd"] = {str(k): v for k, v in self.idd.items()}
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], path: str | os.PathLike[str] | None = None) -> LabelScheme:
        """Build a scheme from a dict like :meth:`to_dict`'s.

        Table values and ``background`` / ``obstacle`` may be class ids or class names (``"ignore"`` for the
        ignore index); source table values may also name partial sets. ``partial`` maps set names to lists of
        class ids or names. ``palette`` defaults to a grey ramp, ``bdd_obstacle_categories`` to
        :data:`BDD_OBSTACLE_CATEGORIES`, ``cityscapes`` to ``{}`` (all background), ``partial`` to ``{}`` (none),
        ``camvid`` and ``idd`` to ``{}`` (the defaults of :func:`default_camvid_table` and
        :func:`default_idd_table`), ``ignore_index`` to 255, ``background`` to 0.

        Raises:
            FreespaceInputError: naming ``path`` when given: unknown keys, missing keys, wrong types, unknown
                class names or ids, duplicate class names, ids out of range.
        """
        if not isinstance(data, Mapping):
            raise FreespaceInputError(f"a label scheme must be a JSON object, got {type(data).__name__}", path)
        unknown = sorted(set(data) - _SCHEME_KEYS)
        if unknown:
            raise FreespaceInputError(
                f"label scheme has unknown keys {unknown}; expected some of {sorted(_SCHEME_KEYS)}", path
            )
        for key in ("classes", "bdd_drivable", "kitti", "obstacle"):
            if key not in data:
                raise FreespaceInputError(f"label scheme lacks {key!r}", path)
        try:
            names = _SchemeNames.of(data)
            partial = names.partial_sets(data.get("partial", {}))
            cityscapes = names.id_table(data, "cityscapes", f"labelIds 0..{CITYSCAPES_MAX_ID}")
            camvid = names.id_table(data, "camvid", f"CamVid ids 0..{CAMVID_MAX_ID}")
            idd = names.id_table(data, "idd", f"IDD level-1 ids 0..{IDD_MAX_ID} or {IDD_IGNORE_ID}")
            categories = data.get("bdd_obstacle_categories", BDD_OBSTACLE_CATEGORIES)
            if not isinstance(categories, list | tuple) or not all(isinstance(c, str) for c in categories):
                raise FreespaceInputError(f"'bdd_obstacle_categories' must be a list of names, got {categories!r}")
            classes = names.classes
            palette = data.get("palette")
            if palette is None:
                n = max(len(classes), 1)
                palette = [[round(255 * i / max(n - 1, 1))] * 3 for i in range(len(classes))]
            name = data.get("name", "custom")
            if not isinstance(name, str):
                raise FreespaceInputError(f"'name' must be a string, got {name!r}")
            return cls(
                name=name,
                classes=tuple(classes),
                palette=tuple(tuple(rgb) if isinstance(rgb, list | tuple) else rgb for rgb in palette),
                ignore_index=names.ignore_index,
                background=names.resolve(data.get("background", 0), "background"),
                obstacle=names.resolve(data["obstacle"], "obstacle"),
                bdd_drivable=names.table(data, "bdd_drivable"),
                bdd_obstacle_categories=tuple(categories),
                kitti=names.table(data, "kitti"),
                cityscapes=cityscapes,
                partial=partial,
                camvid=camvid,
                idd=idd,
            )
        except FreespaceInputError as exc:
            if path is None:
                raise
            raise FreespaceInputError(exc.reason, path) from exc

    @classmethod
    def from_json(cls, path: str | os.PathLike[str]) -> LabelScheme:
        """Read a scheme from a JSON file (see :meth:`from_dict`).

        Raises:
            FreespaceInputError: naming the file: missing, unreadable, not JSON, or an invalid scheme.
        """
        p = Path(path)
        if not p.is_file():
            raise FreespaceInputError("no such label scheme file", p)
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise FreespaceInputError(f"cannot read label scheme: {exc}", p) from exc
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise FreespaceInputError(f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}", p) from exc
        except (RecursionError, ValueError) as exc:  # absurd nesting; an integer of more than 4300 digits
            raise FreespaceInputError(f"not valid JSON: {type(exc).__name__}: {str(exc)[:160]}", p) from exc
        return cls.from_dict(data, p)

    def save_json(self, path: str | os.PathLike[str]) -> None:
        """Write :meth:`to_dict` to ``path`` as JSON (atomically)."""
        from freespace.core.atomic import atomic_write

        with atomic_write(path) as tmp:
            tmp.write_text(json.dumps(self.to_dict(), indent=2) + "\n", encoding="utf-8")


def _is_int(value: object) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def _validate(s: LabelScheme) -> None:
    where = f"label scheme {s.name!r}"
    if not isinstance(s.name, str) or not s.name:
        raise FreespaceInputError(f"label scheme name must be a non-empty string, got {s.name!r}")
    if not _is_int(s.ignore_index) or not 1 <= s.ignore_index <= 255:
        raise FreespaceInputError(f"{where}: ignore_index must be an integer in 1..255, got {s.ignore_index!r}")
    classes = tuple(s.classes)
    if not classes:
        raise FreespaceInputError(f"{where}: needs at least one class")
    if len(classes) > s.ignore_index:
        raise FreespaceInputError(
            f"{where}: {len(classes)} classes need ids 0..{len(classes) - 1}, which must stay below "
            f"ignore_index {s.ignore_index}"
        )
    for c in classes:
        if not isinstance(c, str) or not c.strip():
            raise FreespaceInputError(f"{where}: class names must be non-empty strings, got {c!r}")
    if IGNORE_NAME in classes:
        raise FreespaceInputError(f"{where}: {IGNORE_NAME!r} is reserved for the ignore index, not a class name")
    duplicates = sorted({c for c in classes if classes.count(c) > 1})
    if duplicates:
        raise FreespaceInputError(f"{where}: duplicate class names {duplicates}")
    palette = tuple(s.palette)
    if len(palette) != len(classes):
        raise FreespaceInputError(f"{where}: palette has {len(palette)} colours for {len(classes)} classes")
    for i, rgb in enumerate(palette):
        if not isinstance(rgb, tuple | list) or len(rgb) != 3 or not all(_is_int(c) and 0 <= c <= 255 for c in rgb):
            raise FreespaceInputError(f"{where}: palette[{i}] must be 3 integers in 0..255, got {rgb!r}")

    n_partial = _validate_partial(s, classes, where)

    def check_id(value: object, what: str, allow_ignore: bool = True, allow_partial: bool = False) -> None:
        top = len(classes) + (n_partial if allow_partial else 0)
        ok = _is_int(value) and (0 <= value < top or (allow_ignore and value == s.ignore_index))
        if not ok:
            extra = f", a partial id ({len(classes)}..{top - 1})" if allow_partial and n_partial else ""
            extra += f" or the ignore index {s.ignore_index}" if allow_ignore else ""
            raise FreespaceInputError(f"{where}: {what} is {value!r}, not a class id (0..{len(classes) - 1}{extra})")

    check_id(s.background, "background", allow_ignore=False)
    check_id(s.obstacle, "obstacle")
    _check_table(s.bdd_drivable, BDD_DRIVABLE_NAMES, "bdd_drivable", where)
    for k, v in s.bdd_drivable.items():
        check_id(v, f"bdd_drivable[{k!r}]", allow_partial=True)
    _check_table(s.kitti, KITTI_SOURCE_NAMES, "kitti", where)
    for k, v in s.kitti.items():
        check_id(v, f"kitti[{k!r}]", allow_partial=True)
    sources = (
        ("cityscapes", s.cityscapes, range(CITYSCAPES_MAX_ID + 1), f"0..{CITYSCAPES_MAX_ID}"),
        ("camvid", s.camvid, range(CAMVID_MAX_ID + 1), f"0..{CAMVID_MAX_ID}"),
        ("idd", s.idd, (*range(IDD_MAX_ID + 1), IDD_IGNORE_ID), f"0..{IDD_MAX_ID} or {IDD_IGNORE_ID}"),
    )
    for key, table, valid, text in sources:
        if not isinstance(table, Mapping):
            raise FreespaceInputError(f"{where}: {key} must be a mapping source id -> class id")
        label = "labelId" if key == "cityscapes" else "id"
        for k, v in table.items():
            if not _is_int(k) or k not in valid:
                raise FreespaceInputError(f"{where}: {key} {label} {k!r} is outside {text}")
            check_id(v, f"{key}[{k}]", allow_partial=True)
    if isinstance(s.bdd_obstacle_categories, str) or not all(
        isinstance(c, str) and c.strip() for c in s.bdd_obstacle_categories
    ):
        raise FreespaceInputError(f"{where}: bdd_obstacle_categories must be a sequence of non-empty names")


def _validate_partial(s: LabelScheme, classes: tuple[str, ...], where: str) -> int:
    """Check ``s.partial`` (sets of at least 2 distinct class ids, fresh names, ids below the ignore index)."""
    if not isinstance(s.partial, Mapping):
        raise FreespaceInputError(f"{where}: partial must be a mapping set name -> class ids")
    for name, ids in s.partial.items():
        if not isinstance(name, str) or not name.strip():
            raise FreespaceInputError(f"{where}: partial set names must be non-empty strings, got {name!r}")
        if name == IGNORE_NAME or name in classes:
            what = "the ignore index" if name == IGNORE_NAME else "a class"
            raise FreespaceInputError(f"{where}: partial set {name!r} has the name of {what}")
        if isinstance(ids, str) or not isinstance(ids, Iterable):
            raise FreespaceInputError(f"{where}: partial[{name!r}] must be a sequence of class ids, got {ids!r}")
        ids = tuple(ids)
        for i in ids:
            if not _is_int(i) or not 0 <= i < len(classes):
                raise FreespaceInputError(
                    f"{where}: partial[{name!r}] holds {i!r}, not a class id (0..{len(classes) - 1})"
                )
        if len(set(ids)) != len(ids):
            raise FreespaceInputError(f"{where}: partial[{name!r}] names a class twice: {list(ids)}")
        if len(ids) < 2:
            raise FreespaceInputError(
                f"{where}: partial[{name!r}] must hold at least 2 class ids, got {list(ids)} (one class is a class)"
            )
    top = len(classes) + len(s.partial)
    if top > s.ignore_index:
        raise FreespaceInputError(
            f"{where}: {len(classes)} classes and {len(s.partial)} partial sets need ids 0..{top - 1}, which must "
            f"stay below ignore_index {s.ignore_index}"
        )
    return len(s.partial)


def _check_table(table: object, names: tuple[str, ...], key: str, where: str) -> None:
    if not isinstance(table, Mapping):
        raise FreespaceInputError(f"{where}: {key} must be a mapping source label -> class id")
    missing = [n for n in names if n not in table]
    unknown = sorted(str(k) for k in table if k not in names)
    if missing or unknown:
        raise FreespaceInputError(
            f"{where}: {key} must map exactly {list(names)}; missing {missing}, unknown {unknown}"
        )


def _lut(table: Mapping[int, int]) -> np.ndarray:
    lut = np.full(256, -1, dtype=np.int16)
    for source, target in table.items():
        lut[source] = target
    lut.setflags(write=False)
    return lut


def _road_targets(scheme: LabelScheme) -> tuple[int, int, int]:
    """(road, obstacle, rest) label ids a source that marks only road surface gets by default.

    road: the ``road_surface`` partial set if there is one, else the only drivable class, else (several drivable
    classes: the lane is unknown; or none) the ignore index. obstacle: ``not_drivable`` if there is one, else
    ``obstacle``. rest: ``not_drivable`` if there is one, else ``background``.
    """
    names = tuple(scheme.partial)
    drivable = tuple(i for i in range(len(scheme.classes)) if i not in (scheme.background, scheme.obstacle))
    if ROAD_SURFACE in names:
        road = len(scheme.classes) + names.index(ROAD_SURFACE)
    else:
        road = drivable[0] if len(drivable) == 1 else scheme.ignore_index
    if NOT_DRIVABLE in names:
        obstacle = rest = len(scheme.classes) + names.index(NOT_DRIVABLE)
    else:
        obstacle, rest = scheme.obstacle, scheme.background
    return road, obstacle, rest


#: (largest id, vehicle and people ids, road id, unlabelled id) of CamVid's 12 classes and IDD's level-1 ids.
_CAMVID_IDS = (CAMVID_MAX_ID, CAMVID_OBSTACLE_IDS, CAMVID_ROAD_ID, CAMVID_UNLABELLED_ID)
_IDD_IDS = (IDD_MAX_ID, IDD_LITE_OBSTACLE_IDS, IDD_DRIVABLE_ID, IDD_IGNORE_ID)


def _source_table(
    source: tuple[int, Iterable[int], int, int], road: int, obstacle: int, rest: int, ignore: int
) -> dict[int, int]:
    """A road-surface source's table: its ids 0..max to ``rest``, then its vehicles and people to ``obstacle``,
    its road to ``road`` and its unlabelled id to ``ignore`` (``source``: :data:`_CAMVID_IDS`, :data:`_IDD_IDS`)."""
    max_id, obstacle_ids, road_id, unlabelled_id = source
    table = dict.fromkeys(range(max_id + 1), rest)
    table.update(dict.fromkeys(obstacle_ids, obstacle))
    table[road_id] = road
    table[unlabelled_id] = ignore
    return table


def _camvid_table(road: int, obstacle: int, rest: int, ignore: int) -> dict[int, int]:
    return _source_table(_CAMVID_IDS, road, obstacle, rest, ignore)


def _idd_table(road: int, obstacle: int, rest: int, ignore: int) -> dict[int, int]:
    return _source_table(_IDD_IDS, road, obstacle, rest, ignore)


def default_camvid_table(scheme: LabelScheme) -> dict[int, int]:
    """The CamVid table a scheme gets for the ids its ``camvid`` leaves out, from its classes and partial sets.

    3 Road -> ``road_surface`` (a partial set, if the scheme names one; else its only drivable class; else
    ignore); 8 Car, 9 Pedestrian, 10 Bicyclist -> ``not_drivable`` (else the ``obstacle`` class); every other id
    -> ``not_drivable`` (else ``background``); 11 Unlabelled -> the ignore index.

    Returns:
        CamVid id (0..11) -> label id.
    """
    return _camvid_table(*_road_targets(scheme), scheme.ignore_index)


def default_idd_table(scheme: LabelScheme) -> dict[int, int]:
    """The IDD level-1 table a scheme gets for the ids its ``idd`` leaves out (as :func:`default_camvid_table`).

    0 drivable -> ``road_surface``; 2 living things, 3 vehicles -> ``not_drivable`` (else ``obstacle``); 1, 4, 5, 6
    -> ``not_drivable`` (else ``background``); 255 -> the ignore index. Only the drivable id 0 and the ignore id
    255 matter to the built-in schemes, whose obstacles and rest are one ``not_drivable`` set.

    Returns:
        IDD level-1 id (0..6, 255) -> label id.
    """
    return _idd_table(*_road_targets(scheme), scheme.ignore_index)


# --- built-in schemes ---


def _cityscapes_table(road: int, obstacle: int, ignore: int) -> dict[int, int]:
    table = {i: ignore for i in CITYSCAPES_IGNORE_IDS}
    table[CITYSCAPES_ROAD_ID] = road
    table.update({i: obstacle for i in CITYSCAPES_OBSTACLE_IDS})
    return table


_BLACK, _GREEN, _BLUE, _ORANGE = (0, 0, 0), (0, 200, 83), (41, 121, 255), (255, 145, 0)


def _builtin() -> dict[str, LabelScheme]:
    ign = 255
    # CamVid and IDD mark road surface only: road_surface (4) may be background (road that is not drivable) or
    # either lane; everything else, cars included (on the road or beside it), not_drivable (5): background or
    # obstacle.
    default = LabelScheme(
        name="default",
        classes=("background", "ego_lane", "other_lanes", "obstacle"),
        palette=(_BLACK, _GREEN, _BLUE, _ORANGE),
        bdd_drivable={"background": 0, "direct": 1, "alternative": 2},
        kitti={"not_road": 0, "road": ign, "ego_lane": 1, "other_road": 2, "invalid": ign},
        cityscapes=_cityscapes_table(road=ign, obstacle=3, ignore=ign),
        obstacle=3,
        partial={ROAD_SURFACE: (0, 1, 2), NOT_DRIVABLE: (0, 3)},
        camvid=_camvid_table(road=4, obstacle=5, rest=5, ignore=ign),
        idd=_idd_table(road=4, obstacle=5, rest=5, ignore=ign),
    )
    # binary: not drivable is background, a class; obstacles are cut out to background too.
    binary = LabelScheme(
        name="binary",
        classes=("background", "drivable"),
        palette=(_BLACK, _GREEN),
        bdd_drivable={"background": 0, "direct": 1, "alternative": 1},
        kitti={"not_road": 0, "road": 1, "ego_lane": 1, "other_road": 1, "invalid": ign},
        cityscapes=_cityscapes_table(road=1, obstacle=0, ignore=ign),
        obstacle=0,
        partial={ROAD_SURFACE: (0, 1)},
        camvid=_camvid_table(road=2, obstacle=0, rest=0, ignore=ign),
        idd=_idd_table(road=2, obstacle=0, rest=0, ignore=ign),
    )
    drivable_obstacles = LabelScheme(
        name="drivable_obstacles",
        classes=("background", "drivable", "obstacle"),
        palette=(_BLACK, _GREEN, _ORANGE),
        bdd_drivable={"background": 0, "direct": 1, "alternative": 1},
        kitti={"not_road": 0, "road": 1, "ego_lane": 1, "other_road": 1, "invalid": ign},
        cityscapes=_cityscapes_table(road=1, obstacle=2, ignore=ign),
        obstacle=2,
        partial={ROAD_SURFACE: (0, 1), NOT_DRIVABLE: (0, 2)},
        camvid=_camvid_table(road=3, obstacle=4, rest=4, ignore=ign),
        idd=_idd_table(road=3, obstacle=4, rest=4, ignore=ign),
    )
    return {s.name: s for s in (default, binary, drivable_obstacles)}


#: Built-in schemes by name (read-only): ``default`` (background, ego_lane, other_lanes, obstacle; partial sets
#: 4 road_surface = {background, ego_lane, other_lanes}, 5 not_drivable = {background, obstacle}), ``binary``
#: (background, drivable = direct + alternative; obstacles cut out to background; 2 road_surface = {background,
#: drivable}), ``drivable_obstacles`` (background, drivable, obstacle; 3 road_surface = {background, drivable},
#: 4 not_drivable = {background, obstacle}).
SCHEMES: Mapping[str, LabelScheme] = MappingProxyType(_builtin())
DEFAULT_SCHEME = SCHEMES["default"]


def get_scheme(scheme: LabelScheme | str | os.PathLike[str] = "default") -> LabelScheme:
    """Return ``scheme`` itself, the built-in scheme of that name, or the scheme read from that JSON file.

    Raises:
        FreespaceInputError: a name that is neither built in nor an existing ``.json`` file, or a bad file.
    """
    if isinstance(scheme, LabelScheme):
        return scheme
    if isinstance(scheme, str) and scheme in SCHEMES:
        return SCHEMES[scheme]
    p = Path(scheme)
    if p.suffix.lower() == ".json" or p.exists():
        return LabelScheme.from_json(p)
    raise FreespaceInputError(
        f"unknown label scheme {str(scheme)!r}: expected one of {', '.join(SCHEMES)} or a JSON file path"
    )


# --- merges ---

ObstaclePolicy = Literal["standing", "drivable", "box", "none"]
OBSTACLE_POLICIES: tuple[str, ...] = ("standing", "drivable", "box", "none")
#: ``"standing"`` policy: the ground-contact probe under an object reaches this share of the image height below
#: its lowest pixel in each column (at least :data:`STANDING_MIN_ROWS` rows).
STANDING_REACH = 0.02
STANDING_MIN_ROWS = 2
#: ``"standing"`` policy: an object stands on the drivable area when at least this share of its probe pixels is
#: drivable or belongs to a nearer object that does.
STANDING_SUPPORT = 0.5


def _check_map(array: object, what: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    if not isinstance(array, np.ndarray) or array.ndim != 2 or array.dtype != np.uint8:
        got = f"{array.shape} {array.dtype}" if isinstance(array, np.ndarray) else type(array).__name__
        raise FreespaceInputError(f"{what} must be an (H, W) uint8 array, got {got}")
    if shape is not None and array.shape != shape:
        raise FreespaceInputError(f"{what} is {array.shape[0]}x{array.shape[1]}, expected {shape[0]}x{shape[1]}")
    return array


def _apply_lut(values: object, lut: np.ndarray, what: str, valid: str) -> np.ndarray:
    """``lut`` (256,) int of an (H, W) uint8 map (:func:`_check_map`) as (H, W) uint8; a value the table maps
    below 0 is an error naming the ``valid`` ones."""
    values = _check_map(values, what)
    out = lut[values]
    if out.size and int(out.min()) < 0:
        bad = np.unique(values[out < 0])
        raise FreespaceInputError(
            f"{what} holds values {bad[:8].tolist()}{' ...' if bad.size > 8 else ''} outside {valid}"
        )
    return out.astype(np.uint8)


def merge_bdd(
    drivable_id: np.ndarray,
    obstacle_mask: np.ndarray | None = None,
    scheme: LabelScheme = DEFAULT_SCHEME,
    *,
    policy: ObstaclePolicy = "standing",
    on_drivable: Sequence[bool | None] | None = None,
) -> np.ndarray:
    """Map a BDD100K drivable map to the scheme's classes and cut the obstacles out of it.

    Args:
        drivable_id: (H, W) uint8 2018 drivable ids: 0 background, 1 direct, 2 alternative (later-release masks:
            convert with :func:`bdd_mask_to_drivable_id` first).
        obstacle_mask: the obstacles (boxes or polygons of the categories in ``scheme.bdd_obstacle_categories``,
            see :func:`rasterize_obstacles`): (N, H, W) bool, one mask per object, or (H, W) bool, all of them in
            one mask (for ``"standing"``: one object); None for none.
        scheme: the label scheme.
        policy: where an obstacle overrides the drivable map:

            * ``"standing"`` (default): the whole of every object that stands on the drivable area
              (:func:`standing_obstacles`: a car in a drivable lane, a pedestrian crossing it, a cone on it),
              nothing of the others (a pedestrian on the pavement, a car parked on the verge or beyond a solid
              line): the class says what blocks the drivable area, object by object, as the image shows it;
            * ``"drivable"``: only the pixels where a mask covers the drivable area (direct or alternative; with
              BDD100K's maps, which leave the road under objects out, that is the part of a 2D box around the
              object, and no pixel of a tight polygon);
            * ``"box"``: every mask pixel; ``"none"``: nowhere.
        on_drivable: ``"standing"``: per mask, whether its object stands on the drivable area where the labels
            say so (``Obstacle.on_drivable``), None where they do not; None: the map decides for all.

    Returns:
        (H, W) uint8 class ids of ``scheme`` (``scheme.ignore_index`` where a table says ignore).

    Raises:
        FreespaceInputError: wrong shape or dtype, ids outside 0..2, unknown policy.
    """
    if policy not in OBSTACLE_POLICIES:
        raise FreespaceInputError(f"obstacle policy must be one of {OBSTACLE_POLICIES}, got {policy!r}")
    out = _apply_lut(drivable_id, scheme.bdd_lut, "BDD100K drivable id map", "0 background, 1 direct, 2 alternative")
    if obstacle_mask is None or policy == "none":
        return out
    if not isinstance(obstacle_mask, np.ndarray) or obstacle_mask.dtype != np.bool_:
        raise FreespaceInputError("obstacle_mask must be a bool array")
    if obstacle_mask.ndim not in (2, 3) or obstacle_mask.shape[-2:] != drivable_id.shape:
        raise FreespaceInputError(
            f"obstacle_mask is {obstacle_mask.shape}, the drivable map {drivable_id.shape}: they must match"
        )
    masks = obstacle_mask if obstacle_mask.ndim == 3 else obstacle_mask[None]
    if policy == "standing":
        cut = standing_obstacles(drivable_id, masks, on_drivable)
    else:
        cut = masks.any(axis=0)
        if policy == "drivable":
            cut &= drivable_id != 0
    out[cut] = scheme.obstacle
    return out


def standing_obstacles(
    drivable_id: np.ndarray, masks: np.ndarray, on_drivable: Sequence[bool | None] | None = None
) -> np.ndarray:
    """The union of the objects that stand on the drivable area (the ``"standing"`` obstacle policy).

    Where the labels say whether an object stands on the drivable area (``on_drivable[i]`` True or False), that
    decides; the others are read off the map:

    An object stands on the drivable area when what lies just under it is drivable: in each of its columns, the
    probe takes the pixels from its lowest pixel down :data:`STANDING_REACH` of the image height (at least
    :data:`STANDING_MIN_ROWS` rows, clipped to the image, the object's own pixels left out); an object cut by the
    image's bottom edge in every column probes the same reach beside its lowest rows instead. It stands when at
    least :data:`STANDING_SUPPORT` of its probe pixels are drivable (ids 1, 2) or belong to an object already found
    standing. Objects are taken nearest first (lowest bottom edge first), so a queue of cars whose wheels hide
    behind the car ahead stands on the road through it. A hand label that stops a few rows above the wheels still
    finds the road in the probe; a pedestrian on the pavement or a car on the verge or beyond a solid line (not
    drivable) does not stand, and neither does an object on nothing but sky or buildings.

    Args:
        drivable_id: (H, W) uint8 2018 drivable ids (0 background, 1 direct, 2 alternative): the visible road,
            as BDD100K draws it (the road under objects left out, or drawn: either works).
        masks: (N, H, W) bool, one mask per object.
        on_drivable: N entries, True, False or None (read off the map); None: all read off the map.

    Returns:
        (H, W) bool, True on the pixels of the standing objects.

    Raises:
        FreespaceInputError: ``on_drivable`` not of length N.
    """
    H, W = drivable_id.shape
    known: list[bool | None] = [None] * len(masks) if on_drivable is None else list(on_drivable)
    if len(known) != len(masks):
        raise FreespaceInputError(f"on_drivable has {len(known)} entries for {len(masks)} obstacle masks")
    reach = max(STANDING_MIN_ROWS, round(STANDING_REACH * H))
    drivable = drivable_id != 0
    standing = np.zeros((H, W), dtype=bool)
    bottoms: list[tuple[int, int]] = []
    for i, m in enumerate(masks):
        rows = np.flatnonzero(m.any(axis=1))
        if rows.size:
            bottoms.append((int(rows[-1]), i))
    steps = np.arange(1, reach + 1)
    for _, i in sorted(bottoms, key=lambda b: (-b[0], b[1])):
        m = masks[i]
        if known[i] is not None:
            if known[i]:
                standing |= m
            continue
        cols = np.flatnonzero(m.any(axis=0))
        lowest = H - 1 - np.argmax(m[::-1, cols], axis=0)  # lowest pixel of each column
        rr = (lowest[:, None] + steps[None, :]).ravel()
        cc = np.repeat(cols, reach)
        inside = rr < H
        rr, cc = rr[inside], cc[inside]
        if rr.size == 0:  # cut by the bottom edge everywhere: probe beside its lowest rows
            band = np.arange(max(H - reach, 0), H)
            side = np.concatenate([np.arange(cols[0] - reach, cols[0]), np.arange(cols[-1] + 1, cols[-1] + reach + 1)])
            side = side[(side >= 0) & (side < W)]
            rr, cc = np.repeat(band, side.size), np.tile(side, band.size)
        keep = ~m[rr, cc]
        rr, cc = rr[keep], cc[keep]
        if rr.size and float(np.mean(drivable[rr, cc] | standing[rr, cc])) >= STANDING_SUPPORT:
            standing |= m
    return standing


def bdd_mask_to_drivable_id(mask: np.ndarray) -> np.ndarray:
    """Later BDD100K drivable mask (0 direct, 1 alternative, 2 background) -> 2018 ids (0 bg, 1 direct, 2 alt).

    Args:
        mask: (H, W) uint8.

    Returns:
        (H, W) uint8 2018 ids.

    Raises:
        FreespaceInputError: wrong shape or dtype, values outside 0..2.
    """
    lut = _lut(dict(enumerate(BDD_MASK_TO_ID)))
    return _apply_lut(mask, lut, "BDD100K drivable mask", "0 direct, 1 alternative, 2 background")


def _colors_to_index(rgb: np.ndarray, colors: Iterable[tuple[int, int, int]], what: str) -> np.ndarray:
    """(H, W, 3) uint8 -> (H, W) uint8 index of each pixel's colour in ``colors``, or raise on another colour."""
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        got = f"{rgb.shape} {rgb.dtype}" if isinstance(rgb, np.ndarray) else type(rgb).__name__
        raise FreespaceInputError(f"{what} must be an (H, W, 3) uint8 RGB array, got {got}")
    packed = (rgb[..., 0].astype(np.uint32) << 16) | (rgb[..., 1].astype(np.uint32) << 8) | rgb[..., 2]
    keys = np.array([(r << 16) | (g << 8) | b for r, g, b in colors], dtype=np.uint32)
    order = np.argsort(keys)
    pos = np.searchsorted(keys[order], packed).clip(0, len(keys) - 1)
    found = keys[order][pos] == packed
    if not found.all():
        bad = np.unique(packed[~found])[:4]
        shown = ", ".join(str(((int(v) >> 16) & 255, (int(v) >> 8) & 255, int(v) & 255)) for v in bad)
        expected = ", ".join(str(tuple(c)) for c in colors)
        raise FreespaceInputError(
            f"{what}: {int((~found).sum())} pixels have colours outside the legend ({expected}), e.g. {shown}"
        )
    return order[pos].astype(np.uint8)


def bdd_color_to_drivable_id(rgb: np.ndarray, *, later: bool = False) -> np.ndarray:
    """A BDD100K drivable colour label -> 2018 ids.

    Args:
        rgb: (H, W, 3) uint8 RGB. 2018 ``*_drivable_color.png``: background black, direct red (255, 0, 0),
            alternative blue (0, 0, 255); ``later=True``: the later colormaps' colours
            (:data:`BDD_LATER_COLORS`: direct (219, 94, 86), alternative (86, 211, 219)).

    Returns:
        (H, W) uint8: 0 background, 1 direct, 2 alternative.

    Raises:
        FreespaceInputError: wrong shape or dtype, or a pixel of another colour.
    """
    colors = BDD_LATER_COLORS if later else BDD_2018_COLORS
    return _colors_to_index(rgb, colors, "BDD100K drivable colour label")


def kitti_to_classes(
    road_rgb: np.ndarray, lane_rgb: np.ndarray | None, scheme: LabelScheme = DEFAULT_SCHEME
) -> np.ndarray:
    """Map KITTI road ground truth (and the ego lane, where given) to the scheme's classes.

    Args:
        road_rgb: (H, W, 3) uint8 ``<cat>_road_<id>.png``: magenta road, red not road, black invalid.
        lane_rgb: (H, W, 3) uint8 ``um_lane_<id>.png`` (magenta = ego lane), or None.
        scheme: the label scheme; its ``kitti`` table maps ``invalid`` (black in the road file), ``ego_lane``
            (magenta in the lane file), ``other_road`` (road, not ego lane, with a lane file), ``road`` (road,
            no lane file) and ``not_road``.

    Returns:
        (H, W) uint8 class ids.

    Raises:
        FreespaceInputError: wrong shapes or dtypes, or colours other than magenta, red and black.
    """
    legend = (KITTI_INVALID_COLOR, KITTI_NOT_ROAD_COLOR, KITTI_ROAD_COLOR)
    road = _colors_to_index(road_rgb, legend, "KITTI road ground truth")
    t = scheme.kitti
    out = np.full(road.shape, t["not_road"], dtype=np.uint8)
    if lane_rgb is None:
        out[road == 2] = t["road"]
    else:
        if not isinstance(lane_rgb, np.ndarray) or lane_rgb.shape != road_rgb.shape:
            got = lane_rgb.shape if isinstance(lane_rgb, np.ndarray) else type(lane_rgb).__name__
            raise FreespaceInputError(f"KITTI lane ground truth is {got}, the road ground truth {road_rgb.shape}")
        lane = _colors_to_index(lane_rgb, legend, "KITTI lane ground truth")
        out[road == 2] = t["other_road"]
        out[lane == 2] = t["ego_lane"]
    out[road == 0] = t["invalid"]
    return out


def cityscapes_to_classes(label_ids: np.ndarray, scheme: LabelScheme = DEFAULT_SCHEME) -> np.ndarray:
    """Map a Cityscapes ``gtFine_labelIds`` map to the scheme's classes.

    Args:
        label_ids: (H, W) uint8 labelIds 0..33.
        scheme: the label scheme (``cityscapes`` table; ids it leaves out become ``background``).

    Returns:
        (H, W) uint8 class ids.

    Raises:
        FreespaceInputError: wrong shape or dtype, or ids above 33.
    """
    return _apply_lut(label_ids, scheme.cityscapes_lut, "Cityscapes labelIds map", f"0..{CITYSCAPES_MAX_ID}")


def camvid_to_classes(ids: np.ndarray, scheme: LabelScheme = DEFAULT_SCHEME) -> np.ndarray:
    """Map a CamVid 12-class id map (SegNet tutorial ``*annot``) to the scheme's class and partial ids.

    Args:
        ids: (H, W) uint8 CamVid ids 0..11 (:data:`CAMVID_NAMES`; 11 Unlabelled).
        scheme: the label scheme (``camvid`` table; built-in: 3 Road -> ``road_surface``, 11 -> ignore, the rest
            -> ``not_drivable``).

    Returns:
        (H, W) uint8 class ids, partial ids or the ignore index.

    Raises:
        FreespaceInputError: wrong shape or dtype, or ids above 11.
    """
    return _apply_lut(ids, scheme.camvid_lut, "CamVid label map", f"0..{CAMVID_MAX_ID}")


def idd_to_classes(ids: np.ndarray, scheme: LabelScheme = DEFAULT_SCHEME) -> np.ndarray:
    """Map an IDD level-1 id map (IDD-Lite ``*_label.png``, IDD ``*_gtFine_labellevel1Ids.png``) to the scheme.

    Args:
        ids: (H, W) uint8 level-1 ids 0..6 (:data:`IDD_NAMES`) or 255 (ignore).
        scheme: the label scheme (``idd`` table; built-in: 0 drivable -> ``road_surface``, 255 -> ignore, the rest
            -> ``not_drivable``).

    Returns:
        (H, W) uint8 class ids, partial ids or the ignore index.

    Raises:
        FreespaceInputError: wrong shape or dtype, or ids other than 0..6 and 255.
    """
    return _apply_lut(ids, scheme.idd_lut, "IDD level-1 label map", f"0..{IDD_MAX_ID} and {IDD_IGNORE_ID}")


def colorize(
    class_map: np.ndarray, scheme: LabelScheme = DEFAULT_SCHEME, ignore_color: tuple[int, int, int] = (128, 128, 128)
) -> np.ndarray:
    """Paint a class map with the scheme's palette.

    Args:
        class_map: (H, W) uint8 class ids, partial ids (painted in :attr:`LabelScheme.partial_palette_array`'s
            colour: the set's first class other than background, else grey) or the ignore index.
        scheme: the label scheme.
        ignore_color: RGB of ignored pixels.

    Returns:
        (H, W, 3) uint8 RGB.

    Raises:
        FreespaceInputError: wrong shape or dtype, or values that are neither class ids, partial ids nor the
            ignore index.
    """
    _check_ids(_check_map(class_map, "class map"), scheme)
    lut = np.zeros((256, 3), dtype=np.uint8)
    lut[: scheme.num_classes] = scheme.palette_array
    lut[scheme.num_classes : scheme.num_labels] = scheme.partial_palette_array
    lut[scheme.ignore_index] = ignore_color
    return np.take(lut, class_map, axis=0)  # np.take: several times faster than lut[class_map]


def _check_ids(class_map: np.ndarray, scheme: LabelScheme) -> None:
    """Refuse an (H, W) uint8 map holding values that are neither class ids, partial ids nor the ignore index."""
    valid = np.zeros(256, dtype=bool)
    valid[: scheme.num_labels] = True
    valid[scheme.ignore_index] = True
    present = np.bincount(class_map.ravel(), minlength=256) > 0
    if (present & ~valid).any():
        bad = np.flatnonzero(present & ~valid)[:8].tolist()
        partial = f", partial ids {scheme.num_classes}..{scheme.num_labels - 1}," if scheme.partial else ""
        raise FreespaceInputError(
            f"class map holds values {bad} that are neither class ids 0..{scheme.num_classes - 1}{partial} nor the "
            f"ignore index {scheme.ignore_index}"
        )


def overlay(
    image: np.ndarray, class_map: np.ndarray, scheme: LabelScheme = DEFAULT_SCHEME, alpha: float = 0.5
) -> np.ndarray:
    """Blend the class colours over an image; background (class 0) and ignored pixels stay as they are.

    Args:
        image: (H, W, 3) uint8 RGB.
        class_map: (H, W) uint8 class ids, partial ids (see :func:`colorize`) or the ignore index.
        scheme: the label scheme.
        alpha: weight of the class colour, 0..1.

    Returns:
        (H, W, 3) uint8 RGB.
    """
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise FreespaceInputError("image must be an (H, W, 3) uint8 RGB array")
    if not 0.0 <= alpha <= 1.0:
        raise FreespaceInputError(f"alpha must be in 0..1, got {alpha}")
    _check_ids(_check_map(class_map, "class map", image.shape[:2]), scheme)
    # Per label id, channel and image value, the blended value: (num_labels + 1, 3, 256), the last row (ignored
    # pixels) and background's the value itself; then one np.take per pixel instead of float maths on each.
    n = scheme.num_labels
    colours = np.zeros((n + 1, 3), dtype=np.float64)
    colours[: scheme.num_classes] = scheme.palette_array
    colours[scheme.num_classes : n] = scheme.partial_palette_array
    value = np.arange(256, dtype=np.float64)
    table = np.clip(np.rint((1.0 - alpha) * value + alpha * colours[:, :, None]), 0, 255).astype(np.uint8)
    table[[scheme.background, n]] = np.arange(256, dtype=np.uint8)
    row = np.full(256, n * 768, dtype=np.int32)
    row[:n] = np.arange(n, dtype=np.int32) * 768
    index = np.take(row, class_map)[..., None] + (np.arange(3, dtype=np.int32) * 256 + image)
    return np.take(table.reshape(-1), index)


@dataclass(frozen=True)
class Obstacle:
    """One BDD100K object label, in image pixels (x right, y down; (0, 0) is the top-left pixel's corner).

    Attributes:
        category: the label's category, as in the file (``"car"``, ``"pedestrian"``, ...).
        box: (x1, y1, x2, y2) pixels, x1 <= x2, y1 <= y2, or None.
        polygons: closed polygons, each (N, 2) float64 (x, y) pixels, N >= 3 (Bezier control points are taken
            as vertices: a slight over-approximation of a curved edge).
        on_drivable: whether the object stands on the drivable area, where its label says so (attribute
            ``onDrivable``: the simulator writes it, as it knows where each object stands); None: not given, the
            ``"standing"`` policy reads it off the drivable map (:func:`standing_obstacles`).
    """

    category: str
    box: tuple[float, float, float, float] | None = None
    polygons: tuple[np.ndarray, ...] = ()
    on_drivable: bool | None = None


def rasterize_obstacles(shape: tuple[int, int], obstacles: Iterable[Obstacle], *, separate: bool = False) -> np.ndarray:
    """Paint obstacle boxes and polygons into a mask, or one mask per obstacle.

    A pixel (row r, column c) is in a box when its centre (c + 0.5, r + 0.5) is inside [x1, x2] x [y1, y2];
    polygons are filled with Pillow (outline included). Boxes and polygons off the image are clipped.

    Args:
        shape: (H, W) of the image.
        obstacles: the obstacles to paint (filter the categories first, e.g. with ``scheme.is_bdd_obstacle``).
        separate: one mask per obstacle (its box and polygons together) instead of one for all.

    Returns:
        (H, W) bool, True on obstacle pixels; with ``separate``, (N, H, W) bool, N = the number of obstacles.
    """
    if separate:
        masks = [rasterize_obstacles(shape, [ob]) for ob in obstacles]
        return np.stack(masks) if masks else np.zeros((0, *shape), dtype=bool)
    height, width = shape
    mask = np.zeros((height, width), dtype=bool)
    polygons: list[np.ndarray] = []
    for ob in obstacles:
        if ob.box is not None:
            x1, y1, x2, y2 = ob.box
            c0, c1 = max(int(np.ceil(x1 - 0.5)), 0), min(int(np.floor(x2 - 0.5)), width - 1)
            r0, r1 = max(int(np.ceil(y1 - 0.5)), 0), min(int(np.floor(y2 - 0.5)), height - 1)
            if c0 <= c1 and r0 <= r1:
                mask[r0 : r1 + 1, c0 : c1 + 1] = True
        polygons.extend(ob.polygons)
    if polygons:
        from PIL import Image, ImageDraw

        canvas = Image.new("L", (width, height), 0)
        draw = ImageDraw.Draw(canvas)
        for poly in polygons:
            # Pillow's pixel (i, j) covers [i, i+1) x [j, j+1) with its centre at (i, j): shift by half a pixel.
            draw.polygon([(float(x) - 0.5, float(y) - 0.5) for x, y in poly], fill=1, outline=1)
        mask |= np.asarray(canvas, dtype=np.uint8) > 0
    return mask
