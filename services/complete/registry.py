"""Category -> checkpoint: discovery, lazy loading (once, under a lock), a bounded cache.

A checkpoint folder holds ``<category>.pt`` files (``model.save_checkpoint``); training's side
files (``*.state.pt``, ``*.tmp``) are ignored. The folder is rescanned on every lookup of a
category it did not list yet (a checkpoint the trainer writes later is found without a restart),
and a loaded model is reloaded when its file's modification time changes.

Checkpoints are read with ``torch.load(weights_only=True)`` (``model.load_checkpoint``); at most
``max_loaded`` models stay in memory (least recently used evicted first).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import torch

from scgrasp.errors import FailedPrecondition, NotFound
from services.complete.inference import MODE_DIFFUSION, MODE_FALLBACK, Completer, InferenceConfig
from services.complete.model import load_checkpoint

log = logging.getLogger(__name__)

#: The folder the lead's training writes to (``services/complete/checkpoints``).
DEFAULT_CHECKPOINTS = Path(__file__).resolve().parent / "checkpoints"


@dataclass(frozen=True)
class CheckpointInfo:
    """One servable category.

    Attributes:
        category: the name requests use.
        path: its checkpoint file.
        loaded: whether the model is in memory now.
        metadata: flat string summary of the checkpoint's metadata (stages, steps, Chamfer, ...).
    """

    category: str
    path: Path
    loaded: bool
    metadata: dict[str, str]


def _flat_metadata(meta: dict, path: Path) -> dict[str, str]:
    """The parts of a checkpoint's metadata worth listing, as strings."""
    done = list(meta.get("stages_done", []))
    out = {
        "stages_done": ",".join(done),
        "mode": MODE_DIFFUSION if "diffusion" in done else MODE_FALLBACK,
        "size_bytes": str(path.stat().st_size),
        "modified_unix_s": f"{path.stat().st_mtime:.0f}",
    }
    for key in ("steps", "seconds", "chamfer_mm", "val_sdf_l1_mm"):
        for stage, v in (meta.get(key) or {}).items():
            if v is not None:
                out[f"{key}.{stage}"] = f"{v:.4g}" if isinstance(v, float) else str(v)
    for key in ("data", "data_commit", "data_count"):
        if meta.get(key) is not None:
            out[key] = str(meta[key])
    params = meta.get("parameters") or {}
    if "total" in params:
        out["parameters"] = str(params["total"])
    sdf_input = (meta.get("train_config") or {}).get("sdf_input")
    if sdf_input:
        out["sdf_input"] = str(sdf_input)
    return out


class ModelRegistry:
    """Serves ``Completer`` objects by category from a checkpoint folder.

    Args:
        directory: the checkpoint folder (``<category>.pt`` files).
        categories: serve only these (None: every checkpoint found). A listed category whose
            file does not exist (yet) is reported by ``get`` as NOT_FOUND naming the file.
        max_loaded: most models kept in memory at once.
        config: inference settings every ``Completer`` gets.
    """

    def __init__(
        self,
        directory: str | Path = DEFAULT_CHECKPOINTS,
        categories: list[str] | None = None,
        max_loaded: int = 4,
        config: InferenceConfig | None = None,
    ):
        if max_loaded < 1:
            raise ValueError(f"max_loaded must be >= 1, got {max_loaded}")
        self.directory = Path(directory)
        self.allowed = tuple(categories) if categories else None
        self.max_loaded = max_loaded
        self.config = config or InferenceConfig()
        self._lock = threading.Lock()  # guards the dicts below
        self._load_locks: dict[str, threading.Lock] = {}
        self._cache: OrderedDict[str, tuple[float, Completer]] = OrderedDict()
        self._meta: dict[str, tuple[float, dict[str, str]]] = {}

    # ---------------------------------------------------------------- discovery

    def scan(self) -> dict[str, Path]:
        """category -> checkpoint path of every servable file now in the folder."""
        found: dict[str, Path] = {}
        if self.directory.is_dir():
            for p in sorted(self.directory.glob("*.pt")):
                name = p.name[: -len(".pt")]
                if "." in name:  # bottle.state.pt and the like
                    continue
                if self.allowed is None or name in self.allowed:
                    found[name] = p
        return found

    def categories(self) -> list[str]:
        """Servable category names (sorted)."""
        return sorted(self.scan())

    def _path(self, category: str) -> Path:
        found = self.scan()
        if category in found:
            return found[category]
        if self.allowed is not None and category in self.allowed:
            raise NotFound(
                f"category: no checkpoint for {category!r} yet (expected "
                f"{self.directory / (category + '.pt')}); available now: {sorted(found)}"
            )
        known = sorted(set(found) | set(self.allowed or ()))
        raise NotFound(f"category: unknown category {category!r}; known: {known}")

    # ---------------------------------------------------------------- loading

    def get(self, category: str) -> Completer:
        """The category's ``Completer``, loading (or reloading a changed file) on first use.

        Raises ``NotFound`` (listing the known categories) when there is no such checkpoint,
        ``FailedPrecondition`` naming the file when it cannot be loaded (the next request tries
        again: a file being copied in loads once it is whole).
        """
        path = self._path(category)
        try:
            mtime = path.stat().st_mtime
        except FileNotFoundError:  # removed since the scan
            raise NotFound(f"category: the checkpoint of {category!r} ({path}) is gone") from None
        with self._lock:
            hit = self._cache.get(category)
            if hit is not None and hit[0] == mtime:
                self._cache.move_to_end(category)
                return hit[1]
            load_lock = self._load_locks.setdefault(category, threading.Lock())
        with load_lock:  # one loader per category; others wait for it
            with self._lock:
                hit = self._cache.get(category)
                if hit is not None and hit[0] == mtime:
                    return hit[1]
            t0 = time.perf_counter()
            try:
                model, meta = load_checkpoint(path)
                completer = Completer(model, meta, self.config)
            except Exception as e:  # truncated, mid-copy, or not this code's checkpoint
                log.warning("cannot load %s: %s", path, e)
                raise FailedPrecondition(
                    f"category: the checkpoint of {category!r} ({path}) cannot be loaded: "
                    f"{type(e).__name__}: {e}"[:500]
                ) from e
            log.info(
                "loaded %s from %s in %.2fs (mode %s)",
                category,
                path,
                time.perf_counter() - t0,
                completer.mode,
            )
            with self._lock:
                self._cache[category] = (mtime, completer)
                self._cache.move_to_end(category)
                self._meta[category] = (mtime, _flat_metadata(meta, path))
                while len(self._cache) > self.max_loaded:
                    old, _ = self._cache.popitem(last=False)
                    log.info("evicted %s (max_loaded %d)", old, self.max_loaded)
            return completer

    def metadata(self, category: str) -> dict[str, str]:
        """Flat metadata of a category's checkpoint (read without building the model)."""
        path = self._path(category)
        mtime = path.stat().st_mtime
        with self._lock:
            hit = self._meta.get(category)
        if hit is not None and hit[0] == mtime:
            return hit[1]
        ck = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
        flat = _flat_metadata(ck.get("metadata", {}), path)
        with self._lock:
            self._meta[category] = (mtime, flat)
        return flat

    def info(self) -> list[CheckpointInfo]:
        """Every servable category with its checkpoint, load state and metadata."""
        out = []
        for cat, path in self.scan().items():
            try:
                meta = self.metadata(cat)
            except Exception as e:  # a file being written, or not a checkpoint
                log.warning("cannot read %s: %s", path, e)
                meta = {"error": str(e)}
            with self._lock:
                loaded = cat in self._cache
            out.append(CheckpointInfo(cat, path, loaded, meta))
        return out
