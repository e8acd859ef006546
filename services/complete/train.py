"""Staged training of one category's completion model, on a time budget, resumable.

Stages (see ``model.py``): ``sdf`` (triplane encoder + SDF decoder on complete clouds), ``vae``
(latent bottleneck, decoder fine-tuned at 0.1x LR), ``diffusion`` (latent denoiser conditioned on
partial clouds). ``--stage all`` splits ``--minutes`` by ``--fractions``; a single stage gets all
of it (and, if that stage was already finished, trains it further from the current weights).

Files next to ``--out`` (e.g. ``checkpoints/complete/bottle.pt``):
``bottle.pt`` (the checkpoint), ``bottle.state.pt`` (optimizer + progress, for resuming),
``bottle.loss.csv`` (one row per logged step / evaluation), ``bottle.loss.png``,
``bottle.summary.json``. Re-running the same command resumes where it stopped (``--fresh`` to
start over).

CLI::

    python -m services.complete.train --category bottle --data data/complete/bottle \
        --out checkpoints/complete/bottle.pt --minutes 110 [--stage all|sdf|vae|diffusion] \
        [--threads 2]
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from services.complete.data import ViewSet, load_views, reframe_views
from services.complete.model import (
    CompletionModel,
    LatentDiffusion,
    ModelConfig,
    TriplaneVAE,
    chamfer_mm,
    extract_surface,
    kl_divergence,
    load_checkpoint,
    parameter_counts,
    save_checkpoint,
    sdf_grid,
)

log = logging.getLogger(__name__)

STAGES = ("sdf", "vae", "diffusion")
# ModelConfig fields only the diffusion stage reads (what --reset-diffusion may change)
DIFFUSION_FIELDS = {
    "latent_tokens",
    "diff_width",
    "diff_depth",
    "diff_heads",
    "cond_dim",
    "cond_tokens",
    "cond_knn",
    "cond_points",
    "timesteps",
    "ddim_steps",
    "diff_prediction",
    "canonical_yaw",
    "cond_shadow",
}
# ModelConfig fields only the VAE stage (and so the diffusion stage on its latents) reads (what
# --reset-vae may change, besides the diffusion fields)
VAE_FIELDS = {"latent_dim", "vae_channels", "vae_grid", "vae_blocks", "kl_weight"}
CSV_FIELDS = ("stage", "step", "elapsed_s", "kind", "loss", "sdf_l1_mm", "kl", "lr")


@dataclass
class TrainConfig:
    """Training settings (lengths metres, times seconds unless named minutes)."""

    category: str
    data: str
    out: str
    minutes: float = 110.0
    stage: str = "all"
    fractions: tuple[float, float, float] = (0.55, 0.15, 0.30)
    threads: int = 2
    batch: int = 16
    input_points: int = 512
    queries: int = 2048
    lr: float = 1e-3
    warmup_steps: int = 50
    input_noise: float = 0.0005
    sdf_input: str = "complete"  # stage-1 encoder input: "complete" (Diffusion-SDF) | "partial"
    # stage-3 targets: "mean" = the VAE posterior means; "sample" = mean + posterior noise. With
    # the small KL weight the posterior noise is larger than the spread of the means across
    # shapes (bottle: 0.85 vs 0.50), so sampled targets bury the shape in noise the denoiser
    # cannot predict, and it learns the category mean
    diffusion_target: str = "mean"
    val_fraction: float = 0.1
    eval_every_s: float = 60.0
    save_every_s: float = 120.0
    log_every: int = 10
    max_steps: int = 0  # per stage; 0 = until the time budget ends (tests use a few dozen)
    seed: int = 0
    fresh: bool = False
    # a new diffusion stage (fresh weights, ``model``'s diffusion overrides, e.g. diff_prediction)
    # on an existing checkpoint's SDF and VAE stages
    reset_diffusion: bool = False
    # new VAE and diffusion stages (fresh weights, ``model``'s VAE and diffusion overrides) on an
    # existing checkpoint's SDF stage: its encoder, and its decoder as the VAE stage left it
    reset_vae: bool = False
    # with reset_diffusion: start the new diffusion stage from the checkpoint's diffusion weights
    # wherever the new one has a parameter of that name and shape (e.g. to add shadow tokens,
    # ``cond_shadow``, to a trained denoiser); the rest starts fresh
    warm_start: bool = False
    # diffusion stage of a ``cond_shadow`` model: the fraction of items trained with the "no
    # shadow" token instead of their shadow points (what an observation without depth gets)
    shadow_dropout: float = 0.15
    chamfer_views: int = 8
    # VAE stage: encode every training view's complete cloud this many times up front (each a
    # fresh input_points subset with input_noise jitter, kept in float16) and draw the frozen
    # encoder's planes from that cache, instead of running the encoder on every batch (hammer
    # at 32 x 32 planes: a step 0.40 -> 0.36 s at 2 threads, for 136 s of cache). 0: no cache
    vae_cache: int = 0
    model: dict = field(default_factory=dict)  # ModelConfig overrides


# --------------------------------------------------------------------------- batches


class Batcher:
    """Random batches of views as tensors (metres, canonical frame)."""

    def __init__(self, views: ViewSet, cfg: TrainConfig, seed: int):
        self.v = views.arrays
        self.n = len(views)
        self.cfg = cfg
        self.rng = np.random.default_rng(seed)

    def _pick(self, arr: np.ndarray, idx: np.ndarray, k: int) -> np.ndarray:
        cols = self.rng.integers(0, arr.shape[1], size=(len(idx), k))
        return np.take_along_axis(arr[idx], cols[..., None] if arr.ndim == 3 else cols, 1)

    def complete(self, idx: np.ndarray) -> torch.Tensor:
        """(B, input_points, 3) of the views' complete clouds, jittered by ``input_noise``."""
        comp = self._pick(self.v["surface_points"], idx, self.cfg.input_points)
        comp = comp + self.rng.normal(size=comp.shape) * self.cfg.input_noise
        return torch.from_numpy(comp.astype(np.float32))

    def batch(self, idx: np.ndarray | None = None) -> dict[str, torch.Tensor]:
        """Dict of complete (B, N, 3), partial (B, N, 3), query (B, M, 3), sdf (B, M)."""
        c = self.cfg
        if idx is None:
            idx = self.rng.integers(0, self.n, size=c.batch)
        cols = self.rng.integers(0, self.v["sdf_points"].shape[1], size=(len(idx), c.queries))
        q = np.take_along_axis(self.v["sdf_points"][idx], cols[..., None], 1)
        s = np.take_along_axis(self.v["sdf_values"][idx], cols, 1)
        comp = self.complete(idx)
        part = self._pick(self.v["partial_points"], idx, c.input_points)
        t = torch.from_numpy
        out = {
            "complete": comp,
            "partial": t(part.astype(np.float32)),
            "query": t(q),
            "sdf": t(s),
        }
        if "shadow_points" in self.v:  # (B, S, 3); a view without shadow has NaN rows
            out["shadow"] = t(np.ascontiguousarray(self.v["shadow_points"][idx], dtype=np.float32))
        return out


def sdf_l1(pred: torch.Tensor, gt: torch.Tensor, clamp: float) -> torch.Tensor:
    """Mean L1 between SDFs clamped to [-clamp, clamp] (metres), DeepSDF-style, except that a
    prediction beyond the clamp is only let off when the truth is beyond it on the same side:
    clamping the prediction everywhere gives a saturated network no gradient at all (a tiny
    model could start, and stay, there)."""
    g = gt.clamp(-clamp, clamp)
    p = torch.where((pred > clamp) & (g >= clamp), g, pred)
    p = torch.where((pred < -clamp) & (g <= -clamp), g, p)
    return (p - g).abs().mean()


# --------------------------------------------------------------------------- stage steps


class Stage:
    """One stage's parameters, loss and evaluation."""

    def __init__(self, name: str, model: CompletionModel, cfg: TrainConfig):
        self.name, self.m, self.cfg = name, model, cfg
        self.latents: tuple[torch.Tensor, torch.Tensor] | None = None
        # VAE stage with ``TrainConfig.vae_cache``: (planes (V, K, 3, C, R, R) float16, global
        # codes (V, K, G)) of the frozen encoder, K encodings per training view
        self.planes: tuple[torch.Tensor, torch.Tensor] | None = None

    def param_groups(self) -> list[dict]:
        m, lr = self.m, self.cfg.lr
        if self.name == "sdf":
            return [{"params": [*m.encoder.parameters(), *m.decoder.parameters()], "lr": lr}]
        if self.name == "vae":
            return [
                {"params": list(m.vae.parameters()), "lr": lr},
                {"params": list(m.decoder.parameters()), "lr": lr * 0.1},
            ]
        return [{"params": list(m.diffusion.parameters()), "lr": lr}]

    def input_of(self, b: dict[str, torch.Tensor]) -> torch.Tensor:
        return b["partial"] if self.cfg.sdf_input == "partial" else b["complete"]

    def loss(
        self, b: dict[str, torch.Tensor], idx: np.ndarray | None = None
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """(loss, logged extras) on one batch; ``idx`` are its view indices (diffusion)."""
        m, clamp = self.m, self.m.cfg.sdf_clamp
        if self.name == "sdf":
            planes, g = m.encode(self.input_of(b))
            l1 = sdf_l1(m.sdf(planes, g, b["query"]), b["sdf"], clamp)
            return l1, {"sdf_l1_mm": 1000 * l1.item()}
        if self.name == "vae":
            if self.planes is not None and idx is not None:
                k = torch.randint(self.planes[0].shape[1], (len(idx),))
                i = torch.from_numpy(idx)
                planes, g = self.planes[0][i, k].float(), self.planes[1][i, k]
            else:
                with torch.no_grad():
                    planes, g = m.encode(self.input_of(b))
            mu, logvar = m.vae.encode(planes, g)
            z = mu + torch.randn_like(mu) * (0.5 * logvar).exp()
            p2, g2 = m.vae.decode(z)
            l1 = sdf_l1(m.sdf(p2, g2, b["query"]), b["sdf"], clamp)
            kl = kl_divergence(mu, logvar)
            return l1 + m.cfg.kl_weight * kl, {"sdf_l1_mm": 1000 * l1.item(), "kl": kl.item()}
        assert self.latents is not None and idx is not None
        mu, logvar = self.latents
        z0 = mu[idx]
        if self.cfg.diffusion_target == "sample":
            z0 = z0 + torch.randn_like(z0) * (0.5 * logvar[idx]).exp()
        part = b["partial"][:, : m.cfg.cond_points]
        return m.diffusion.loss(
            z0, m.normalise(part), self.shadow_of(b, self.cfg.shadow_dropout)
        ), {}

    def shadow_of(self, b: dict[str, torch.Tensor], dropout: float = 0.0) -> torch.Tensor | None:
        """The batch's normalised shadow points for a ``cond_shadow`` model (None otherwise),
        a ``dropout`` fraction of the items' rows set to NaN (their "no shadow" token)."""
        m = self.m
        if m.cfg.cond_shadow <= 0:
            return None
        if "shadow" not in b:
            raise ValueError("a cond_shadow model needs data with shadow_points (data.py)")
        sh = m.normalise(b["shadow"][:, : m.cfg.cond_shadow])
        if dropout > 0:
            drop = torch.rand(sh.shape[0]) < dropout
            sh = torch.where(drop[:, None, None], torch.nan, sh)
        return sh

    @torch.no_grad()
    def prepare(self, views: ViewSet) -> None:
        """VAE with ``vae_cache``: the frozen encoder's planes of every training view.
        Diffusion: encode every training view's complete cloud to its latent (mu, logvar)
        and set the latent standardisation buffers."""
        if self.name == "vae" and self.cfg.vae_cache > 0:
            self._cache_planes(views)
        if self.name != "diffusion":
            return
        m = self.m
        pts = torch.from_numpy(views.arrays["surface_points"])
        mus, lvs = [], []
        for i in range(0, len(pts), 32):
            planes, g = m.encode(pts[i : i + 32])
            mu, lv = m.vae.encode(planes, g)
            mus.append(mu)
            lvs.append(lv)
        mu, lv = torch.cat(mus), torch.cat(lvs)
        self.latents = (mu, lv)
        m.diffusion.latent_mean.copy_(mu.mean(0))
        std = (mu - mu.mean(0)).std() if len(mu) > 1 else torch.ones(())
        m.diffusion.latent_std.fill_(max(float(std), 1e-4))
        log.info(
            "diffusion: %d latents, mean |mu| %.3f, std %.4f",
            len(mu),
            float(mu.abs().mean()),
            float(std),
        )

    def _cache_planes(self, views: ViewSet) -> None:
        c, m = self.cfg, self.m
        b = Batcher(views, c, c.seed + 777)
        n, k = len(views), c.vae_cache
        planes = g = None
        t0 = time.perf_counter()
        for j in range(k):
            for i in range(0, n, 32):
                idx = np.arange(i, min(i + 32, n))
                p, gg = m.encode(b.complete(idx))
                if planes is None:
                    planes = torch.empty((n, k, *p.shape[1:]), dtype=torch.float16)
                    g = torch.empty((n, k, gg.shape[1]))
                planes[idx, j], g[idx, j] = p.half(), gg
        self.planes = (planes, g)
        log.info(
            "vae: %d x %d encoder planes cached (%.2f GB) in %.0f s",
            n,
            k,
            planes.numel() * 2 / 1e9,
            time.perf_counter() - t0,
        )

    @torch.no_grad()
    def evaluate(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        """Validation numbers on a fixed batch: ``sdf_l1_mm`` of this stage's path."""
        m, clamp = self.m, self.m.cfg.sdf_clamp
        if self.name == "sdf":
            planes, g = m.encode(self.input_of(b))
        elif self.name == "vae":
            planes, g = m.vae.decode(m.vae.encode(*m.encode(self.input_of(b)))[0])
        else:
            part = b["partial"][:, : m.cfg.cond_points]
            sh = b["shadow"][:, : m.cfg.cond_shadow] if m.cfg.cond_shadow > 0 else None
            p_all, g_all, _ = m.complete(
                part, hypotheses=4, generator=torch.Generator().manual_seed(0), shadow=sh
            )
            planes, g = p_all[:, 0], g_all[:, 0]
        l1 = sdf_l1(m.sdf(planes, g, b["query"]), b["sdf"], clamp)
        return {"loss": l1.item(), "sdf_l1_mm": 1000 * l1.item()}


# --------------------------------------------------------------------------- chamfer


@torch.no_grad()
def chamfer_eval(
    model: CompletionModel, views: ViewSet, path: str, n: int, seed: int = 0
) -> dict[str, float]:
    """Mean Chamfer (mm, 2,048 points each, canonical metres) over up to ``n`` views.

    ``path``: "autoencode" (encoder on the complete cloud, stage 1), "direct" (encoder on the
    partial cloud: a stage 1 trained with ``sdf_input="partial"``), "vae", "complete"
    (diffusion from the partial cloud, best of 4 hypotheses) or "partial" (the partial cloud
    itself, the do-nothing baseline). Decoding: 33^3 grid refined 2x near the surface.
    """
    rng = np.random.default_rng(seed)
    a = views.arrays
    sel = rng.choice(len(views), size=min(n, len(views)), replace=False)
    cds, fails, secs = [], 0, []
    for i in sel:
        gt = a["surface_points"][i]
        part = a["partial_points"][i]
        if path == "partial":
            cds.append(chamfer_mm(part, gt))
            continue
        t0 = time.perf_counter()
        comp = torch.from_numpy(gt)[None]
        if path == "autoencode":
            planes, g = model.encode(comp)
        elif path == "direct":
            planes, g = model.encode(torch.from_numpy(part[:512])[None])
        elif path == "vae":
            planes, g = model.vae.decode(model.vae.encode(*model.encode(comp))[0])
        else:
            sh = None
            if model.cfg.cond_shadow > 0 and "shadow_points" in a:
                sh = torch.from_numpy(a["shadow_points"][i][: model.cfg.cond_shadow])[None]
            p_all, g_all, _ = model.complete(
                torch.from_numpy(part[: model.cfg.cond_points])[None], hypotheses=4, shadow=sh
            )
            planes, g = p_all[:, 0], g_all[:, 0]
        grid, origin, spacing = sdf_grid(model, planes, g, 33, refine=2)
        verts, faces = extract_surface(grid, origin, spacing)
        secs.append(time.perf_counter() - t0)
        if len(faces) == 0:
            fails += 1
            continue
        import trimesh

        from services.complete.data import sample_surface

        pts, _ = sample_surface(trimesh.Trimesh(verts, faces, process=False), len(gt), rng)
        cds.append(chamfer_mm(pts, gt))
    return {
        "chamfer_mm": float(np.mean(cds)) if cds else float("nan"),
        "chamfer_median_mm": float(np.median(cds)) if cds else float("nan"),
        "failures": fails,
        "views": len(sel),
        "seconds_per_view": float(np.mean(secs)) if secs else 0.0,
    }


# --------------------------------------------------------------------------- the loop


def split_views(views: ViewSet, val_fraction: float) -> tuple[ViewSet, ViewSet, int]:
    """(train, val, val shape count): the last ``val_fraction`` of the shapes (rounded up) are
    val; with fewer than 3 shapes there are none and val is the training set."""
    shapes = np.unique(views.shape_index)
    n_val = math.ceil(val_fraction * len(shapes)) if len(shapes) >= 3 else 0
    if not n_val:
        return views, views, 0
    is_val = np.isin(views.shape_index, shapes[len(shapes) - n_val :])
    return views.subset(np.flatnonzero(~is_val)), views.subset(np.flatnonzero(is_val)), n_val


class Trainer:
    """Runs the stages with time budgets, logging, checkpoints and resume."""

    def __init__(self, cfg: TrainConfig):
        if cfg.warm_start and (cfg.reset_vae or not cfg.reset_diffusion):
            raise ValueError(
                "--warm-start needs --reset-diffusion without --reset-vae (it starts a new "
                "diffusion stage from the old one's weights; a new VAE makes them meaningless)"
            )
        self.cfg = cfg
        self.out = Path(cfg.out)
        stem = self.out.with_suffix("")
        self.state_path = Path(f"{stem}.state.pt")
        self.csv_path = Path(f"{stem}.loss.csv")
        self.png_path = Path(f"{stem}.loss.png")
        self.summary_path = Path(f"{stem}.summary.json")
        views = load_views(cfg.data)
        self.manifest = views.manifest
        self.train_views, self.val_views, n_val = split_views(views, cfg.val_fraction)
        log.info(
            "data %s: %d train views, %d val views (%d val shapes)",
            cfg.data,
            len(self.train_views),
            len(self.val_views) if n_val else 0,
            n_val,
        )
        cube = self.manifest["cube"]
        if self.out.exists() and not cfg.fresh:
            self.model, meta = load_checkpoint(self.out)
            self.meta = meta
            log.info("resuming from %s (stages done: %s)", self.out, meta.get("stages_done"))
            if cfg.reset_vae:
                self._reset(("vae", "diffusion"))
            elif cfg.reset_diffusion:
                self._reset(("diffusion",))
        else:
            for flag, on in (
                ("--reset-vae", cfg.reset_vae),
                ("--reset-diffusion", cfg.reset_diffusion),
            ):
                if on:
                    raise ValueError(f"{flag} needs a checkpoint at {self.out} (no --fresh)")
            mcfg = ModelConfig(
                category=cfg.category,
                cube_half=float(cube["half"]),
                cube_center=tuple(cube["center"]),
            )
            mcfg = ModelConfig.from_dict({**mcfg.to_dict(), **cfg.model})
            self.model = CompletionModel(mcfg)
            self.meta = {"stages_done": [], "steps": {}, "seconds": {}}
        if self.model.cfg.canonical_yaw != "camera":
            for v in (self.train_views, self.val_views):
                reframe_views(v, self.model.cfg.canonical_yaw)
            log.info("views turned into the %r canonical frame", self.model.cfg.canonical_yaw)
        self.state = (
            torch.load(self.state_path, weights_only=True)
            if self.state_path.exists() and not (cfg.fresh or cfg.reset_diffusion or cfg.reset_vae)
            else {}
        )
        if cfg.fresh or not self.csv_path.exists():
            self.csv_path.parent.mkdir(parents=True, exist_ok=True)
            with self.csv_path.open("w", newline="") as f:
                csv.writer(f).writerow(CSV_FIELDS)
        torch.manual_seed(cfg.seed)

    def _reset(self, stages: tuple[str, ...]) -> None:
        """Replace ``stages`` ("diffusion", or "vae" and "diffusion") by fresh weights built from
        the checkpoint's config with ``TrainConfig.model``'s overrides (only those stages' fields
        may change); their optimizer state, progress, steps and seconds go with them."""
        cfg, m = self.cfg, self.model
        allowed = DIFFUSION_FIELDS | (VAE_FIELDS if "vae" in stages else set())
        bad = sorted(set(cfg.model) - allowed)
        if bad:
            flag = "--reset-vae" if "vae" in stages else "--reset-diffusion"
            raise ValueError(f"{flag} may only change {'/'.join(stages)} fields, not {bad}")
        m.cfg = ModelConfig.from_dict({**m.cfg.to_dict(), **cfg.model})
        if "vae" in stages:
            m.vae = TriplaneVAE(m.cfg)
        old = m.diffusion.state_dict()
        m.diffusion = LatentDiffusion(m.cfg)
        if cfg.warm_start and "vae" not in stages:
            new = m.diffusion.state_dict()
            kept = {k: v for k, v in old.items() if k in new and new[k].shape == v.shape}
            m.diffusion.load_state_dict(kept, strict=False)
            log.info("diffusion warm start: %d of %d tensors kept", len(kept), len(new))
            self.meta["diffusion_warm_start"] = sorted(set(new) - set(kept))
        for s in stages:
            for k in ("steps", "seconds", "val_sdf_l1_mm", "chamfer_mm"):
                self.meta.get(k, {}).pop(s, None)
            self.meta[f"{s}_reset"] = dict(cfg.model)
        self.meta["stages_done"] = [s for s in self.meta.get("stages_done", []) if s not in stages]
        self.state = {}
        log.info("%s reset (%s)", " and ".join(stages), json.dumps(cfg.model))

    def _row(self, **kw) -> None:
        with self.csv_path.open("a", newline="") as f:
            csv.writer(f).writerow([kw.get(k, "") for k in CSV_FIELDS])

    def _save(self, stage: str, progress: dict, opt: torch.optim.Optimizer | None) -> None:
        self.meta.update(
            {
                "category": self.cfg.category,
                "data": str(self.cfg.data),
                "data_commit": self.manifest.get("commit"),
                "data_count": self.manifest.get("count"),
                "parameters": parameter_counts(self.model),
                "train_config": {
                    k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self.cfg).items()
                },
            }
        )
        size = save_checkpoint(self.out, self.model, self.meta)
        state = {
            "progress": progress,
            "stage": stage,
            "optim": opt.state_dict() if opt is not None else {},
        }
        tmp = self.state_path.with_suffix(".tmp")
        torch.save(state, tmp)
        tmp.replace(self.state_path)
        log.info("saved %s (%.1f MB)", self.out, size / 1e6)

    def stages_to_run(self) -> list[tuple[str, float]]:
        """(stage, budget seconds) in order, honouring resume."""
        c = self.cfg
        done = set(self.meta.get("stages_done", []))
        prog = self.state.get("progress", {})
        if c.stage == "all":
            out = []
            for s, f in zip(STAGES, c.fractions, strict=True):
                if s in done:
                    continue
                budget = prog.get(s, {}).get("budget_s", c.minutes * 60 * f)
                out.append((s, float(budget)))
            return out
        if c.stage in done:  # explicitly asked again: train further, a new schedule
            self.meta["stages_done"] = [s for s in self.meta["stages_done"] if s != c.stage]
            self.state.get("progress", {}).pop(c.stage, None)
            return [(c.stage, c.minutes * 60)]
        return [(c.stage, float(prog.get(c.stage, {}).get("budget_s", c.minutes * 60)))]

    def run(self) -> dict:
        """Train the requested stages; returns the summary (also written as JSON)."""
        c = self.cfg
        torch.set_num_threads(c.threads)
        summary = (
            json.loads(self.summary_path.read_text())
            if (self.summary_path.exists() and not c.fresh)
            else {}
        )
        for name, budget in self.stages_to_run():
            summary[name] = self.run_stage(name, budget)
            self.plot()
            self.summary_path.write_text(json.dumps(summary, indent=1))
        summary["parameters"] = parameter_counts(self.model)
        summary["checkpoint_mb"] = round(self.out.stat().st_size / 1e6, 2)
        self.summary_path.write_text(json.dumps(summary, indent=1))
        return summary

    def run_stage(self, name: str, budget: float) -> dict:
        c, m = self.cfg, self.model
        stage = Stage(name, m, c)
        prog_all = self.state.get("progress", {})
        prog = prog_all.get(name, {"budget_s": budget, "elapsed_s": 0.0, "step": 0})
        prog_all[name] = prog
        opt = torch.optim.AdamW(stage.param_groups(), weight_decay=0.0)
        if self.state.get("stage") == name and self.state.get("optim"):
            opt.load_state_dict(self.state["optim"])
            log.info(
                "%s: resumed at step %d, %.0f/%.0f s",
                name,
                prog["step"],
                prog["elapsed_s"],
                prog["budget_s"],
            )
        base_lrs = [g["lr"] for g in stage.param_groups()]
        m.train()
        t_prep = time.perf_counter()
        stage.prepare(self.train_views)
        if prog["step"] == 0:  # a new stage's preparation (the VAE's cache) eats its budget
            prog["elapsed_s"] = time.perf_counter() - t_prep
        tb = Batcher(self.train_views, c, c.seed + 1000 * STAGES.index(name) + prog["step"])
        vb = Batcher(self.val_views, c, 12345)
        val_batch = vb.batch(np.arange(min(len(self.val_views), 32)))
        t_eval = t_save = time.perf_counter()
        run_loss: list[float] = []
        if prog["step"] == 0:
            self._eval(stage, val_batch, prog, 0.0)
        t_start = time.perf_counter() - prog["elapsed_s"]
        log.info(
            "stage %s: budget %.0f s, %d parameters being trained",
            name,
            prog["budget_s"],
            sum(p.numel() for g in opt.param_groups for p in g["params"]),
        )
        while True:
            elapsed = time.perf_counter() - t_start
            if elapsed >= prog["budget_s"] or (c.max_steps and prog["step"] >= c.max_steps):
                break
            frac = min(elapsed / max(prog["budget_s"], 1e-9), 1.0)
            warm = min(1.0, (prog["step"] + 1) / c.warmup_steps)
            scale = warm * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * frac)))
            for g, lr0 in zip(opt.param_groups, base_lrs, strict=True):
                g["lr"] = lr0 * scale
            idx = tb.rng.integers(0, tb.n, size=c.batch)
            b = tb.batch(idx)
            loss, extra = stage.loss(b, idx)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(m.parameters(), 1.0)
            opt.step()
            prog["step"] += 1
            run_loss.append(loss.item())
            if prog["step"] % c.log_every == 0:
                self._row(
                    stage=name,
                    step=prog["step"],
                    elapsed_s=round(elapsed, 2),
                    kind="train",
                    loss=float(np.mean(run_loss)),
                    sdf_l1_mm=extra.get("sdf_l1_mm", ""),
                    kl=extra.get("kl", ""),
                    lr=opt.param_groups[0]["lr"],
                )
                log.info(
                    "%s step %d  %.0f/%.0f s  loss %.5f %s",
                    name,
                    prog["step"],
                    elapsed,
                    prog["budget_s"],
                    np.mean(run_loss),
                    " ".join(f"{k} {v:.3f}" for k, v in extra.items()),
                )
                run_loss = []
            now = time.perf_counter()
            if now - t_eval >= c.eval_every_s:
                self._eval(stage, val_batch, prog, elapsed)
                t_eval = time.perf_counter()
                t_start += t_eval - now  # evaluation time does not eat the budget
            if now - t_save >= c.save_every_s:
                prog["elapsed_s"] = time.perf_counter() - t_start
                self._save(name, prog_all, opt)
                t_save = time.perf_counter()
        prog["elapsed_s"] = time.perf_counter() - t_start
        final = self._eval(stage, val_batch, prog, prog["elapsed_s"])
        first_val = self._first_val(name)
        self.meta.setdefault("stages_done", []).append(name)
        self.meta.setdefault("steps", {})[name] = prog["step"]
        self.meta.setdefault("seconds", {})[name] = round(prog["elapsed_s"], 1)
        self.meta.setdefault("val_sdf_l1_mm", {})[name] = final["sdf_l1_mm"]
        result = {
            "steps": prog["step"],
            "seconds": round(prog["elapsed_s"], 1),
            "val_sdf_l1_mm": final["sdf_l1_mm"],
            "val_sdf_l1_mm_first": first_val,
            "seconds_per_step": round(prog["elapsed_s"] / max(prog["step"], 1), 4),
        }
        if c.chamfer_views:
            m.eval()
            path = {"sdf": "autoencode", "vae": "vae", "diffusion": "complete"}[name]
            if name == "sdf" and c.sdf_input == "partial":
                path = "direct"
            result["chamfer"] = chamfer_eval(m, self.val_views, path, c.chamfer_views)
            result["chamfer_partial_baseline"] = chamfer_eval(
                m, self.val_views, "partial", c.chamfer_views
            )
            self.meta.setdefault("chamfer_mm", {})[name] = result.get("chamfer", {}).get(
                "chamfer_mm"
            )
            log.info("%s chamfer: %s", name, json.dumps(result.get("chamfer")))
        self._save(name, prog_all, None)
        m.train()
        return result

    def _eval(self, stage: Stage, val_batch: dict, prog: dict, elapsed: float) -> dict:
        self.model.eval()
        r = stage.evaluate(val_batch)
        self.model.train()
        self._row(
            stage=stage.name,
            step=prog["step"],
            elapsed_s=round(elapsed, 2),
            kind="val",
            loss=r["loss"],
            sdf_l1_mm=r["sdf_l1_mm"],
        )
        log.info("%s val sdf L1 %.3f mm", stage.name, r["sdf_l1_mm"])
        return r

    def _first_val(self, name: str) -> float | None:
        with self.csv_path.open() as f:
            for row in csv.DictReader(f):
                if row["stage"] == name and row["kind"] == "val":
                    return float(row["sdf_l1_mm"])
        return None

    def plot(self) -> None:
        """Loss curves per stage (train loss and val SDF L1) to the PNG next to the checkpoint."""
        plot_curves(self.csv_path, self.png_path, self.cfg.category)


def plot_curves(csv_path: Path, png_path: Path, category: str) -> None:
    """Loss curves per stage (train loss and val SDF L1) of a ``.loss.csv`` to a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with Path(csv_path).open() as f:
        rows = list(csv.DictReader(f))
    for x, m in zip(rows, cumulative_minutes(rows), strict=True):
        x["minutes"] = m
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, s in zip(axes, STAGES, strict=True):
        for kind, style in (("train", "-"), ("val", "o-")):
            r = [x for x in rows if x["stage"] == s and x["kind"] == kind]
            if not r:
                continue
            t = [x["minutes"] for x in r]
            key = "loss" if (kind == "train" and s == "diffusion") else "sdf_l1_mm"
            y = [float(x[key]) if x[key] else float(x["loss"]) * 1000 for x in r]
            what = "x0 MSE" if key == "loss" else "SDF L1 mm"
            ax.plot(t, y, style, ms=3, label=f"{kind} {what}")
        ax.set_title(f"{category}: {s}")
        ax.set_xlabel("minutes (runs of a stage one after another)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png_path, dpi=90)
    plt.close(fig)


def cumulative_minutes(rows: list[dict]) -> list[float]:
    """Minutes into each row's stage over all of its runs: a stage trained further restarts its
    ``elapsed_s`` at 0, so each restart is drawn after the run before it instead of on top."""
    out, offset, last = [], {}, {}
    for x in rows:
        s, e = x["stage"], float(x["elapsed_s"])
        if e < last.get(s, 0.0):
            offset[s] = offset.get(s, 0.0) + last[s]
        last[s] = e
        out.append((offset.get(s, 0.0) + e) / 60)
    return out


def tune_malloc() -> None:
    """Keep freed tensor memory in the heap (glibc mallopt): CPU training here is dominated by
    page faults of fresh 10-30 MB activations otherwise (elementwise ops ran ~2x slower)."""
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    libc.mallopt(-3, 32 * 1024 * 1024)  # M_MMAP_THRESHOLD: the glibc maximum
    libc.mallopt(-1, 1 << 30)  # M_TRIM_THRESHOLD
    libc.mallopt(-2, 256 << 20)  # M_TOP_PAD


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--category", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--minutes", type=float, default=110.0)
    ap.add_argument("--stage", default="all", choices=["all", *STAGES])
    ap.add_argument("--fractions", default="0.55,0.15,0.30", help="sdf,vae,diffusion shares")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--sdf-input", default="complete", choices=["complete", "partial"])
    ap.add_argument("--diffusion-target", default="mean", choices=["mean", "sample"])
    ap.add_argument("--eval-every", type=float, default=60.0, help="seconds")
    ap.add_argument("--chamfer-views", type=int, default=8)
    ap.add_argument(
        "--vae-cache",
        type=int,
        default=0,
        help="VAE stage: encodings per training view cached up front (0: encode every batch)",
    )
    ap.add_argument("--model", default="{}", help="JSON ModelConfig overrides (new runs)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fresh", action="store_true", help="ignore an existing checkpoint/state")
    ap.add_argument(
        "--reset-diffusion",
        action="store_true",
        help="new diffusion weights on the checkpoint's SDF/VAE (--model: diffusion fields)",
    )
    ap.add_argument(
        "--warm-start",
        action="store_true",
        help="with --reset-diffusion: keep the old diffusion weights that fit the new stage",
    )
    ap.add_argument("--shadow-dropout", type=float, default=0.15)
    ap.add_argument(
        "--reset-vae",
        action="store_true",
        help="new VAE and diffusion weights on the checkpoint's SDF stage (--model: their fields)",
    )
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", stream=sys.stdout)
    tune_malloc()
    cfg = TrainConfig(
        category=a.category,
        data=a.data,
        out=a.out,
        minutes=a.minutes,
        stage=a.stage,
        fractions=tuple(float(x) for x in a.fractions.split(",")),
        threads=a.threads,
        batch=a.batch,
        lr=a.lr,
        sdf_input=a.sdf_input,
        diffusion_target=a.diffusion_target,
        eval_every_s=a.eval_every,
        chamfer_views=a.chamfer_views,
        vae_cache=a.vae_cache,
        model=json.loads(a.model),
        seed=a.seed,
        fresh=a.fresh,
        reset_diffusion=a.reset_diffusion,
        reset_vae=a.reset_vae,
        warm_start=a.warm_start,
        shadow_dropout=a.shadow_dropout,
    )
    summary = Trainer(cfg).run()
    log.info("summary: %s", json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
