"""bench diversity: how different the completion hypotheses of one observation are.

    python -m benchmarks diversity [--views 5] [--hypotheses 16] [--categories ...]
        [--checkpoints DIR] [--out DIR]

The complete service draws several hypotheses per observation (DDIM from different start noise)
and keeps the one that agrees best with the observation; that ranking can only help when the
hypotheses differ. Per category, on held-out views made by the data pipeline (test split,
``VIEW_SEED`` + view, as the checkpoint test's fixed view), this reports

- ``latent_std``: the standard deviation across hypotheses of the standardised latent (the
  diffusion's own units: the training latents have spread 1), averaged over dimensions and
  views;
- ``occupancy_disagreement``: on the 17^3 ranking grid, the fraction of the cells inside any
  hypothesis that are not inside all of them;
- ``score_spread``: best minus worst hypothesis score (``HypothesisScore.score``).

A model whose hypotheses all decode to the same shape (latent_std near 0) gains nothing from
more of them: they average the possibilities (a hammer whose head is hidden comes out headless).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

from benchmarks.common import RESULTS, md_table, write_results
from scgrasp.objects import CATEGORIES

VIEW_SEED = 1_000_000


def measure(completer, views: int, hypotheses: int) -> dict:
    import torch

    from services.complete import data
    from services.complete.inference import Observation, multilevel_sdf_grids

    d = completer.model.diffusion
    stds, disagree, spread = [], [], []
    for k in range(views):
        pts, cam, _ = data.held_out_view(completer.category, k, VIEW_SEED)
        items = [completer._prepare(Observation(pts, cam, seed=k, num_hypotheses=hypotheses))]
        with torch.inference_mode():
            planes, g, z = completer._hypotheses(items)
        scores = [h.score for h in completer._score(items, planes, g)[0]]
        spread.append(max(scores) - min(scores))
        if z is not None:
            stds.append(float(((z - d.latent_mean) / d.latent_std).std(0).mean()))
        grids = multilevel_sdf_grids(completer.model, planes, g, [17])[0] < 0
        anywhere = grids.any(0)
        disagree.append(float((anywhere & ~grids.all(0)).sum() / max(anywhere.sum(), 1)))
    return {
        "latent_std": float(np.mean(stds)) if stds else float("nan"),
        "occupancy_disagreement": float(np.mean(disagree)),
        "score_spread": float(np.mean(spread)),
        "views": views,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=5)
    ap.add_argument("--hypotheses", type=int, default=16)
    ap.add_argument("--categories", default=",".join(CATEGORIES))
    ap.add_argument("--checkpoints", default=None, help="<category>.pt folder (default: committed)")
    ap.add_argument("--out", default=str(RESULTS))
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    import torch

    from services.complete.registry import DEFAULT_CHECKPOINTS, ModelRegistry

    torch.set_num_threads(1)
    checkpoints = a.checkpoints or str(DEFAULT_CHECKPOINTS)
    registry = ModelRegistry(checkpoints)
    per = {}
    for cat in [c for c in a.categories.split(",") if c]:
        per[cat] = measure(registry.get(cat), a.views, a.hypotheses)
        print(cat, per[cat], flush=True)
    data = {
        "settings": {
            "views": a.views,
            "hypotheses": a.hypotheses,
            "view_seed": VIEW_SEED,
            "checkpoints": checkpoints,
        },
        "per_category": per,
    }
    md = (
        f"Completion hypotheses of one observation: {a.hypotheses} per view, {a.views} held-out "
        "views per category (data pipeline, test split). latent_std: spread across hypotheses "
        "of the standardised latent (the training latents: 1); occupancy_disagreement: cells "
        "of the 17^3 grid inside some hypotheses but not all, over the cells inside any; "
        "score_spread: best minus worst hypothesis score.\n\n"
        + md_table(
            [{"category": c, **v} for c, v in per.items()],
            ["category", "latent_std", "occupancy_disagreement", "score_spread"],
        )
        + "\n\nCommand: `python -m benchmarks diversity"
        + (f" --checkpoints {a.checkpoints}" if a.checkpoints else "")
        + "`\n"
    )
    path = write_results("diversity", data, md, Path(a.out))
    print(f"-> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
