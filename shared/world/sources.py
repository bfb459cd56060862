"""Plan sources named in config: procedural splits, a folder of HouseExpo JSON or images, or one file.

    plans = open_plans("procedural:train")              # or "procedural:42", "data/json/", "maps/"
    plans = open_plans("procedural:train?style=real")   # a named house style (HOUSE_STYLES)
    plans = open_plans("procedural:val?style=real&clutter_max=2")   # and HouseConfig fields on top
    plan = plans.sample(rng)                            # or plans.get(i); both cached

A procedural source is ``procedural:<train|val|test|seed>[?key=value&...]``: ``style`` picks a preset of
:data:`HOUSE_STYLES` (``classic`` by default), any other key a :class:`HouseConfig` field (values parsed
as YAML). The seed ranges of the splits are the same for every style, and disjoint.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path

import numpy as np

from shared.config import ConfigError, apply_overrides, from_dict, to_dict
from shared.world.floorplan import FloorPlan, PlanError
from shared.world.loaders import load_houseexpo, load_image
from shared.world.procedural import HOUSE_STYLES, HouseConfig, generate_house

# Disjoint seed ranges: (first seed, number of seeds).
SPLITS: dict[str, tuple[int, int]] = {
    "train": (0, 1_000_000),
    "val": (10_000_000, 1_000),
    "test": (20_000_000, 1_000),
}
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".pgm")


class PlanSource:
    """An indexable, cached collection of floor plans."""

    def __init__(self, name: str, count: int, load: Callable[[int], FloorPlan], cache_size: int = 256):
        if count <= 0:
            raise PlanError(f"{name}: the plan source is empty")
        self.name = name
        self._count = count
        self._load = load
        self._cache: OrderedDict[int, FloorPlan] = OrderedDict()
        self._cache_size = cache_size

    def __len__(self) -> int:
        return self._count

    def get(self, index: int) -> FloorPlan:
        """Plan ``index`` (procedural: the index-th seed of the split); LRU-cached."""
        if not 0 <= index < self._count:
            raise IndexError(f"{self.name}: plan index {index} outside [0, {self._count})")
        plan = self._cache.get(index)
        if plan is None:
            plan = self._load(index)
            self._cache[index] = plan
            if len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(index)
        return plan

    def sample(self, rng: np.random.Generator) -> FloorPlan:
        return self.get(int(rng.integers(self._count)))

    def __repr__(self) -> str:
        return f"PlanSource({self.name!r}, {self._count} plans)"


def open_plans(source: str, resolution: float = 0.05, **kw) -> PlanSource:
    """Opens ``source``. ``resolution`` is the raster scale (m/px): for images, the scale they were drawn at.

    Keyword arguments go to :class:`HouseConfig` for procedural sources (unknown keys are rejected).
    """
    if not isinstance(source, str) or not source:
        raise PlanError(f"plan source must be a non-empty string, got {source!r}")
    if resolution <= 0:
        raise PlanError(f"{source}: resolution must be > 0, got {resolution}")
    if source.startswith("procedural:"):
        return _procedural(source, resolution, kw)
    if kw:
        raise PlanError(f"{source}: options {sorted(kw)} only apply to procedural sources")
    path = Path(source)
    if path.is_dir():
        # Images win: an image folder may carry an index.json; a HouseExpo json/ folder holds no images.
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            files = sorted(p for p in path.iterdir() if p.suffix.lower() == ".json")
        if not files:
            raise PlanError(f"{path}: folder holds no *.json or image floor plans")
        return PlanSource(str(path), len(files), lambda i: _load_file(files[i], resolution))
    if path.is_file():
        return PlanSource(str(path), 1, lambda i: _load_file(path, resolution))
    raise PlanError(f"{source}: no such file or folder, and not a procedural:<split|seed> source")


def _procedural(source: str, resolution: float, kw: dict) -> PlanSource:
    spec, _, query = source.split(":", 1)[1].partition("?")
    items = [item for item in query.split("&") if item] if query else []
    keys = [item.partition("=")[0] for item in items]
    for item, key in zip(items, keys):
        if "=" not in item or not key:
            raise PlanError(f"{source}: option {item!r} is not of the form key=value")
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise PlanError(f"{source}: option {twice[0]!r} is given twice")
    try:
        options = apply_overrides({}, items)
    except ConfigError as exc:
        raise PlanError(f"{source}: {exc}") from exc
    style = options.pop("style", "classic")
    if style not in HOUSE_STYLES:
        raise PlanError(f"{source}: unknown house style {style!r} (known: {', '.join(sorted(HOUSE_STYLES))})")
    both = sorted(set(options) & set(kw))
    if both:
        raise PlanError(f"{source}: {both} given both in the source and as keyword arguments")
    try:
        cfg = from_dict(HouseConfig, {**to_dict(HOUSE_STYLES[style]), **options, **kw}, prefix="plans")
    except ConfigError as exc:
        raise PlanError(f"{source}: {exc}") from exc
    if spec in SPLITS:
        first, count = SPLITS[spec]
    else:
        try:
            first, count = int(spec), 1
        except ValueError:
            raise PlanError(
                f"{source}: expected procedural:train|val|test or procedural:<seed>, got {spec!r}"
            ) from None
    suffix = f"?{query}" if query else ""
    return PlanSource(source, count,
                      lambda i: generate_house(first + i, cfg, resolution, name=f"procedural:{first + i}{suffix}"))


def _load_file(path: Path, resolution: float) -> FloorPlan:
    if path.suffix.lower() == ".json":
        return load_houseexpo(path, resolution)
    if path.suffix.lower() in IMAGE_SUFFIXES:
        return load_image(path, resolution)
    raise PlanError(f"{path}: unknown floor-plan format (expected .json or an image)")
