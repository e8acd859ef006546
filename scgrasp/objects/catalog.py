"""One object source for every tool: procedural families or a folder of meshes.

Seed splits of ``ProceduralCatalog`` (disjoint, so held-out evaluation never sees a training
shape):

- ``"train"``: seeds ``TRAIN_SEEDS`` = [0, 900_000)
- ``"test"``:  seeds ``TEST_SEEDS``  = [1_000_000, 2_000_000)
- [900_000, 1_000_000) is reserved (debugging, validation) and belongs to neither split.

``FolderCatalog`` serves the meshes of ``load_folder``'s layout; if the folder has ``train/``
and/or ``test/`` sub-folders, the split's sub-folder is used, otherwise the whole folder serves
both splits. Loaded meshes are cached in memory per catalog instance; every call hands out a
copy (``loader.copy_model``), so callers may transform the meshes they get.
"""

from __future__ import annotations

import abc
from pathlib import Path

import numpy as np

from scgrasp.objects.families import VARIANTS, generate
from scgrasp.objects.loader import copy_model, list_folder, load_mesh_file
from scgrasp.objects.model import CATEGORIES, ObjectModel

TRAIN_SEEDS: range = range(0, 900_000)
TEST_SEEDS: range = range(1_000_000, 2_000_000)
SPLITS: dict[str, range] = {"train": TRAIN_SEEDS, "test": TEST_SEEDS}


def _check_split(split: str) -> None:
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; known: {', '.join(SPLITS)}")


class ObjectCatalog(abc.ABC):
    """Where objects come from. Implementations are cheap to construct and hold no global state."""

    @abc.abstractmethod
    def categories(self) -> tuple[str, ...]:
        """The categories this catalog can serve, in ``CATEGORIES`` order."""

    @abc.abstractmethod
    def sample(
        self, category: str, rng: np.random.Generator, variant: str | None = None
    ) -> ObjectModel:
        """A random object of ``category`` drawn with ``rng`` (optionally of one variant)."""

    @abc.abstractmethod
    def get(self, category: str, key: int | str) -> ObjectModel:
        """A specific object: a seed / name (procedural) or a name (folder)."""

    def _check_category(self, category: str) -> None:
        if category not in self.categories():
            raise ValueError(
                f"unknown category {category!r} for {self!r}; known: {', '.join(self.categories())}"
            )


class ProceduralCatalog(ObjectCatalog):
    """The procedural families (``families.generate``) restricted to one seed split."""

    def __init__(self, split: str = "train"):
        _check_split(split)
        self.split = split
        self.seeds = SPLITS[split]

    def __repr__(self) -> str:
        return f"ProceduralCatalog(split={self.split!r})"

    def categories(self) -> tuple[str, ...]:
        return CATEGORIES

    def sample(
        self, category: str, rng: np.random.Generator, variant: str | None = None
    ) -> ObjectModel:
        self._check_category(category)
        seed = int(rng.integers(self.seeds.start, self.seeds.stop))
        return generate(category, seed, variant)

    def get(self, category: str, key: int | str) -> ObjectModel:
        """``key``: a seed (int or digits), a name ``"can-01234"`` / ``"can-01234-soda"``, or a
        source ``"procedural:can:1234[:soda]"``. The seed must lie in this split."""
        self._check_category(category)
        seed, variant = parse_key(category, key)
        if seed not in self.seeds:
            raise ValueError(
                f"seed {seed} is outside the {self.split!r} split "
                f"[{self.seeds.start}, {self.seeds.stop})"
            )
        return generate(category, seed, variant)


def parse_key(category: str, key: int | str) -> tuple[int, str | None]:
    """(seed, variant or None) from a procedural key (see ``ProceduralCatalog.get``)."""
    if isinstance(key, (int, np.integer)):
        return int(key), None
    text = str(key)
    if text.startswith("procedural:"):
        bits = text.split(":")
        if len(bits) in (3, 4) and bits[1] == category and bits[2].isdigit():
            return int(bits[2]), (bits[3] if len(bits) == 4 else None)
    elif text.isdigit():
        return int(text), None
    elif text.startswith(category + "-"):
        rest = text[len(category) + 1 :]
        seed_txt, _, variant = rest.partition("-")
        if seed_txt.isdigit() and (not variant or variant in VARIANTS[category]):
            return int(seed_txt), (variant or None)
    raise ValueError(
        f"bad procedural key {key!r} for {category!r}: expected a seed, "
        f"'{category}-<seed>[-<variant>]' or 'procedural:{category}:<seed>'"
    )


class FolderCatalog(ObjectCatalog):
    """Meshes from a folder laid out as ``<dir>/<category>/<name>.<ext>`` (see ``loader``).

    Files are listed at construction and loaded on first use, then cached.
    ``sample(..., variant=v)`` keeps objects whose label or name contains ``v``
    (underscores read as spaces), e.g. ``"pringles"`` -> label ``"pringles can"``.
    """

    def __init__(self, directory: str | Path, split: str | None = None, **load_kwargs):
        root = Path(directory)
        if split is not None:
            _check_split(split)
            if (root / split).is_dir():
                root = root / split
        self.directory = root
        self.split = split
        self._files = list_folder(root)
        self._load_kwargs = load_kwargs
        self._cache: dict[tuple[str, str], ObjectModel] = {}

    def __repr__(self) -> str:
        return f"FolderCatalog({str(self.directory)!r})"

    def categories(self) -> tuple[str, ...]:
        return tuple(c for c in CATEGORIES if c in self._files)

    def keys(self, category: str) -> tuple[str, ...]:
        """The object names (file stems) of a category, sorted."""
        self._check_category(category)
        return tuple(p.stem for p in self._files[category])

    def _load(self, category: str, stem: str) -> ObjectModel:
        key = (category, stem)
        if key not in self._cache:
            path = next(p for p in self._files[category] if p.stem == stem)
            self._cache[key] = load_mesh_file(path, category, **self._load_kwargs)
        return self._cache[key]

    def get(self, category: str, key: int | str) -> ObjectModel:
        """``key``: a name (file stem) or an index into ``keys(category)``."""
        names = self.keys(category)
        if isinstance(key, (int, np.integer)):
            if not 0 <= int(key) < len(names):
                raise ValueError(f"index {key} out of range for {category!r} ({len(names)})")
            stem = names[int(key)]
        elif str(key) in names:
            stem = str(key)
        else:
            hits = [n for n in names if self._load(category, n).name == str(key)]
            if not hits:
                raise ValueError(
                    f"no {category!r} object named {key!r} in {self.directory}; "
                    f"known: {', '.join(names)}"
                )
            stem = hits[0]
        return copy_model(self._load(category, stem))

    def sample(
        self, category: str, rng: np.random.Generator, variant: str | None = None
    ) -> ObjectModel:
        names = self.keys(category)
        if variant is not None:
            word = variant.replace("_", " ").lower()
            names = tuple(
                n
                for n in names
                if word in self._load(category, n).label.lower()
                or word in n.replace("_", " ").lower()
            )
            if not names:
                raise ValueError(
                    f"no {category!r} object matches variant {variant!r} in {self.directory}"
                )
        stem = names[int(rng.integers(len(names)))]
        return copy_model(self._load(category, stem))


def open_catalog(objects_dir: str | Path | None, split: str = "train") -> ObjectCatalog:
    """``ProceduralCatalog(split)`` when ``objects_dir`` is None (or ""), else a
    ``FolderCatalog`` over that folder (its ``split`` sub-folder if present)."""
    _check_split(split)
    if objects_dir is None or str(objects_dir) == "":
        return ProceduralCatalog(split)
    return FolderCatalog(objects_dir, split)
