"""Diffusion-SDF-style shape completion networks, sized for a CPU.

Three stages, as in Diffusion-SDF (Chou et al.), all in the *canonical frame* of
``services.complete.data`` (metres) mapped to [-1, 1]^3 by the category's fixed cube
(``normalised = (p - cube_center) / cube_half``):

1. ``TriplaneEncoder`` + ``SDFDecoder`` (GenSDF-like): a point cloud (complete, in stage 1) ->
   PointNet features with local pooling, scatter-averaged onto three axis-aligned planes
   (xy, xz, yz; ``plane_res``^2 cells, ``plane_channels`` channels), refined by a small 2D U-Net,
   plus a global code (max-pool). The decoder is an MLP on the bilinear plane features at a query
   point, its Fourier features and the global code; it outputs the signed distance in metres
   (negative inside).
2. ``TriplaneVAE``: triplane + global code -> ``latent_dim`` Gaussian latent -> triplane + global
   code (KL weight ~1e-5), so a latent vector can be sampled.
3. ``LatentDiffusion``: a transformer denoiser over the latent (split into tokens) predicting x0
   or v (``diff_prediction``), cosine schedule over ``timesteps`` steps, conditioned on the
   *partial* cloud through a PointNet-ish local encoder by cross-attention; DDIM sampling
   (``ddim_steps``, eta 0) gives several hypotheses in one batch.

``CompletionModel`` holds all parts; ``save_checkpoint`` / ``load_checkpoint`` write one file that
``torch.load(path, weights_only=True)`` reads (tensors, dicts, lists, strings, numbers only).
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = 1


@dataclass
class ModelConfig:
    """Architecture and normalisation; saved in every checkpoint.

    Lengths are metres. ``cube_center``/``cube_half`` must match the data (``manifest.json``).
    """

    category: str = "bottle"
    cube_half: float = 0.20
    cube_center: tuple[float, float, float] = (0.0, 0.0, 0.18)
    # stage 1: encoder
    point_hidden: int = 64
    pool_blocks: int = 3
    plane_res: int = 32
    plane_channels: int = 32
    unet_channels: int = 24
    global_dim: int = 64
    # stage 1: decoder
    decoder_hidden: int = 128
    decoder_layers: int = 4
    fourier_freqs: int = 4
    sdf_clamp: float = 0.02
    # stage 2: VAE
    latent_dim: int = 256
    vae_channels: int = 32
    # rows of the VAE's bottleneck image: the rolled (R, 3R) planes are halved by strided
    # convolutions until R becomes this (32 -> 4: three halvings; 64 -> 4: four), so the latent's
    # linear layers, most of the checkpoint, stay the same size at any plane_res
    vae_grid: int = 4
    # residual 3x3 convolution blocks after each of the VAE decoder's up-samplings (0: none, as
    # in checkpoints before session 24): depth for the decoder, which otherwise turns the latent
    # into planes with one transposed convolution per halving
    vae_blocks: int = 0
    kl_weight: float = 1e-5
    # stage 3: diffusion
    latent_tokens: int = 16
    diff_width: int = 128
    diff_depth: int = 4
    diff_heads: int = 4
    cond_dim: int = 128
    cond_tokens: int = 64
    cond_knn: int = 16
    cond_points: int = 512
    timesteps: int = 1000
    ddim_steps: int = 15
    # what the denoiser outputs: "x0" (the clean latent; checkpoints before session 7) or "v"
    # (sqrt(ab) eps - sqrt(1 - ab) x0, Salimans & Ho). The x0 loss weighs an error at noise
    # level t by 1/SNR(t) in epsilon terms, so the low- and mid-noise steps, where one sample's
    # shape departs from the conditional mean, count for little; v weighs them (1 + SNR) times
    # more (see bench diversity)
    diff_prediction: str = "x0"
    # how the observation's canonical frame is turned about z (``data.CANONICAL_YAWS``): "camera"
    # (the camera on -x; every checkpoint before session 29) or "principal" (x along the visible
    # points' longest horizontal extent, the camera on the -y side). Every stage trains in it
    # (the trainer turns the views), and --reset-diffusion may change it: stage-1 and VAE stages
    # trained in the camera frame saw shapes at every turn and still read the turned shapes, less
    # well (hammer's VAE path: 1.04 -> 1.26 mm SDF L1 on unseen views, tools/complete_gap.py)
    canonical_yaw: str = "camera"
    # shadow points (``data.shadow_points``: the boundary of what the camera did not see empty)
    # the denoiser also attends to, this many per item; 0 = none (every checkpoint before
    # session 32). Items without a scene depth get a learned "no shadow" token instead
    cond_shadow: int = 0

    def to_dict(self) -> dict:
        """JSON / weights_only-safe dict (tuples become lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        """Inverse of ``to_dict``; unknown keys are ignored (older/newer checkpoints)."""
        known = {f.name for f in fields(cls)}
        return cls(
            **{k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in known}
        )


# --------------------------------------------------------------------------- helpers


def fourier(x: torch.Tensor, freqs: int) -> torch.Tensor:
    """(..., 3) -> (..., 3 + 6 freqs): x, sin(2^k pi x), cos(2^k pi x)."""
    if freqs == 0:
        return x
    k = (2.0 ** torch.arange(freqs, dtype=x.dtype, device=x.device)) * math.pi
    xk = x[..., None] * k  # (..., 3, F)
    return torch.cat([x, torch.sin(xk).flatten(-2), torch.cos(xk).flatten(-2)], -1)


def plane_coords(p: torch.Tensor) -> list[torch.Tensor]:
    """Normalised (..., 3) points -> [(..., 2)] coordinates on the xy, xz and yz planes."""
    return [p[..., [0, 1]], p[..., [0, 2]], p[..., [1, 2]]]


def plane_index(uv: torch.Tensor, res: int) -> torch.Tensor:
    """(B, N, 2) coordinates in [-1, 1] -> (B, N) flat cell index in a res x res plane.

    Row = v (second coordinate), column = u, matching ``grid_sample``'s (x=u, y=v) convention.
    """
    ij = ((uv.clamp(-1, 1 - 1e-6) + 1) * 0.5 * res).long()
    return ij[..., 1] * res + ij[..., 0]


def scatter_mean(feat: torch.Tensor, index: torch.Tensor, cells: int) -> torch.Tensor:
    """(B, N, C) features, (B, N) index -> (B, cells, C) mean per cell (0 where empty)."""
    b, _, c = feat.shape
    out = feat.new_zeros(b, cells, c)
    cnt = feat.new_zeros(b, cells, 1)
    out.scatter_add_(1, index[..., None].expand(-1, -1, c), feat)
    cnt.scatter_add_(1, index[..., None], torch.ones_like(feat[..., :1]))
    return out / cnt.clamp_min(1.0)


def scatter_max(feat: torch.Tensor, index: torch.Tensor, cells: int) -> torch.Tensor:
    """(B, N, C), (B, N) -> (B, cells, C) max per cell (0 where empty)."""
    b, _, c = feat.shape
    out = feat.new_zeros(b, cells, c)
    return out.scatter_reduce(
        1, index[..., None].expand(-1, -1, c), feat, reduce="amax", include_self=False
    )


class ResBlockFC(nn.Module):
    """Fully connected residual block (ConvONet style)."""

    def __init__(self, d_in: int, d_out: int):
        super().__init__()
        self.fc0 = nn.Linear(d_in, d_out)
        self.fc1 = nn.Linear(d_out, d_out)
        self.skip = nn.Linear(d_in, d_out, bias=False) if d_in != d_out else nn.Identity()
        nn.init.zeros_(self.fc1.weight)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.skip(x) + self.fc1(F.relu(self.fc0(F.relu(x))))


# --------------------------------------------------------------------------- stage 1


class UNet2D(nn.Module):
    """Small 2-level 2D U-Net applied to each plane (planes share weights)."""

    def __init__(self, c_in: int, base: int):
        super().__init__()

        def block(i: int, o: int) -> nn.Sequential:
            return nn.Sequential(
                nn.Conv2d(i, o, 3, padding=1),
                nn.GroupNorm(8, o),
                nn.SiLU(),
                nn.Conv2d(o, o, 3, padding=1),
                nn.GroupNorm(8, o),
                nn.SiLU(),
            )

        self.e0 = block(c_in, base)
        self.e1 = block(base, base * 2)
        self.e2 = block(base * 2, base * 4)
        self.d1 = block(base * 4 + base * 2, base * 2)
        self.d0 = block(base * 2 + base, base)
        self.out = nn.Conv2d(base, c_in, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h0 = self.e0(x)
        h1 = self.e1(F.avg_pool2d(h0, 2))
        h2 = self.e2(F.avg_pool2d(h1, 2))
        u1 = self.d1(torch.cat([F.interpolate(h2, scale_factor=2.0), h1], 1))
        u0 = self.d0(torch.cat([F.interpolate(u1, scale_factor=2.0), h0], 1))
        return x + self.out(u0)


class TriplaneEncoder(nn.Module):
    """Point cloud -> (triplane (B, 3, C, R, R), global code (B, G)).

    Input points are normalised (cube -> [-1, 1]^3), shape (B, N, 3).
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        h, self.res = cfg.point_hidden, cfg.plane_res
        self.fc_in = nn.Linear(3 + 6 * 2, 2 * h)
        self.blocks = nn.ModuleList(
            [ResBlockFC(2 * h, h)] + [ResBlockFC(2 * h, h) for _ in range(cfg.pool_blocks - 1)]
        )
        self.fc_c = nn.Linear(h, cfg.plane_channels)
        self.fc_g = nn.Sequential(
            nn.Linear(h, cfg.global_dim), nn.SiLU(), nn.Linear(cfg.global_dim, cfg.global_dim)
        )
        self.unet = UNet2D(cfg.plane_channels, cfg.unet_channels)

    def forward(self, pts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b = pts.shape[0]
        r2 = self.res * self.res
        idx = [plane_index(uv, self.res) for uv in plane_coords(pts)]
        net = self.fc_in(fourier(pts, 2))
        for i, blk in enumerate(self.blocks):
            if i > 0:  # local pooling: each point sees the max over its cell on every plane
                pooled = sum(
                    torch.gather(
                        scatter_max(net, ix, r2), 1, ix[..., None].expand(-1, -1, net.shape[-1])
                    )
                    for ix in idx
                )
                net = torch.cat([net, pooled], -1)
            net = blk(net)
        c = self.fc_c(net)
        planes = torch.stack(
            [
                scatter_mean(c, ix, r2).transpose(1, 2).reshape(b, -1, self.res, self.res)
                for ix in idx
            ],
            1,
        )  # (B, 3, C, R, R)
        planes = self.unet(planes.flatten(0, 1)).view_as(planes)
        g = self.fc_g(net.max(1).values)
        return planes, g


class SDFDecoder(nn.Module):
    """(triplane, global code, normalised query (B, M, 3)) -> SDF (B, M) in metres."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.freqs = cfg.fourier_freqs
        self.scale = cfg.cube_half
        d_q = 3 + 6 * cfg.fourier_freqs
        hdim = cfg.decoder_hidden
        self.fc_in = nn.Linear(3 * cfg.plane_channels + d_q, hdim)
        self.fc_g = nn.Linear(cfg.global_dim, hdim)
        self.hidden = nn.ModuleList([nn.Linear(hdim, hdim) for _ in range(cfg.decoder_layers - 1)])
        self.out = nn.Linear(hdim, 1)

    @staticmethod
    def sample_planes(planes: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """Bilinear features (B, M, 3C) of the triplane at normalised points (B, M, 3)."""
        feats = []
        for k, uv in enumerate(plane_coords(q)):
            f = F.grid_sample(
                planes[:, k],
                uv[:, :, None, :],
                mode="bilinear",
                padding_mode="border",
                align_corners=False,
            )  # (B, C, M, 1)
            feats.append(f[..., 0].transpose(1, 2))
        return torch.cat(feats, -1)

    def forward(self, planes: torch.Tensor, g: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        x = torch.cat([self.sample_planes(planes, q), fourier(q, self.freqs)], -1)
        return self._mlp(self.fc_in(x) + self.fc_g(g)[:, None, :])

    def _mlp(self, h: torch.Tensor) -> torch.Tensor:
        """First-layer pre-activations (B, M, hidden) -> SDF (B, M) metres."""
        h = F.relu(h, inplace=True)
        for lin in self.hidden:
            h = F.relu(lin(h), inplace=True)
        return self.out(h)[..., 0] * self.scale

    def grid_parts(self, planes: torch.Tensor, g: torch.Tensor, n: int) -> GridParts:
        """The first layer of ``forward`` split by what each part depends on, on a grid of n
        points per axis over the cube (normalised coordinates ``linspace(-1, 1, n)``): each
        plane's share of ``fc_in`` depends on two coordinates (evaluated on that plane's n x n
        grid) and each Fourier feature on one (n points per axis). ``grid_sdf`` sums them per
        grid point: no triplane sampling and no 3C + 27 wide product at every point."""
        b, c = planes.shape[0], planes.shape[2]
        lin = torch.linspace(-1.0, 1.0, n, dtype=planes.dtype)
        u, v = torch.meshgrid(lin, lin, indexing="ij")  # point [i, j] at (u, v) = (lin i, lin j)
        uv = torch.stack([u, v], -1).reshape(1, n * n, 1, 2).expand(b, -1, -1, -1)
        w = self.fc_in.weight  # (H, 3C + d_q): the plane features, then the Fourier features
        planes_h = []
        for k in range(3):
            f = F.grid_sample(
                planes[:, k], uv, mode="bilinear", padding_mode="border", align_corners=False
            )[..., 0]  # (B, C, n*n)
            # (B, n*n, C) @ (C, H): rows contiguous for the gathers of grid_sdf
            planes_h.append((f.transpose(1, 2) @ w[:, k * c : (k + 1) * c].T).flatten(0, 1))
        fq = fourier(lin[:, None].expand(-1, 3), self.freqs)  # (n, d_q), every axis at lin
        f = self.freqs
        axes_h = []
        for a in range(3):  # fourier's columns: x y z, sin (axis, freq), cos (axis, freq)
            cols = [
                a,
                *(3 + a * f + i for i in range(f)),
                *(3 + 3 * f + a * f + i for i in range(f)),
            ]
            axes_h.append(fq[:, cols] @ w[:, 3 * c :][:, cols].T)  # (n, H)
        fx, fy, fz = axes_h
        bias = self.fc_in.bias + self.fc_g(g)  # (B, H)
        # folded in: x, y and the biases into the xy plane's share, z into the yz plane's
        hd = w.shape[0]
        xy = planes_h[0].view(b, n, n, hd) + (fx[:, None] + fy[None, :]) + bias[:, None, None]
        yz = planes_h[2].view(b, n, n, hd) + fz[None, :]
        return GridParts(n, [xy.reshape(b * n * n, hd), planes_h[1], yz.reshape(b * n * n, hd)])

    def grid_sdf(self, parts: GridParts, idx: torch.Tensor) -> torch.Tensor:
        """``forward`` at grid points: idx (B, M, 3) long [ix, iy, iz] of ``parts``' grid
        (point = lin[idx]) -> SDF (B, M) metres; the same to float rounding."""
        n = parts.n
        b, m = idx.shape[:2]
        ix, iy, iz = (i.reshape(-1) for i in idx.unbind(-1))
        shape = (torch.arange(b)[:, None] * (n * n)).expand(b, m).reshape(-1)  # row offsets
        pxy, pxz, pyz = parts.planes
        h = pxy.index_select(0, shape + ix * n + iy)
        h += pxz.index_select(0, shape + ix * n + iz)
        h += pyz.index_select(0, shape + iy * n + iz)
        return self._mlp(h.view(b, m, -1))


@dataclass
class GridParts:
    """``SDFDecoder.grid_parts``: the first layer's shares on an n^3 grid, for B shapes: xy
    (+ the x and y Fourier shares + fc_in's bias + fc_g(g)), xz, yz (+ the z Fourier share),
    each (B * n * n, H) with row b * n * n + i * n + j for the plane point (lin i, lin j)."""

    n: int
    planes: list[torch.Tensor]


# --------------------------------------------------------------------------- stage 2


class ResBlock2D(nn.Module):
    """x + conv(SiLU(GN(conv(x)))), 3x3, channels kept."""

    def __init__(self, c: int):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(c, c, 3, padding=1),
            nn.GroupNorm(8, c),
            nn.SiLU(),
            nn.Conv2d(c, c, 3, padding=1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.body(x)


class TriplaneVAE(nn.Module):
    """(triplane (B, 3, C, R, R), global (B, G)) <-> latent (B, latent_dim).

    The three planes are rolled side by side into one (C, R, 3R) image, halved by strided
    convolutions down to (vae_grid, 3 vae_grid) cells, flattened with the global code into
    (mu, logvar).
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        c, v, r = cfg.plane_channels, cfg.vae_channels, cfg.plane_res
        self.c, self.r, self.v, self.g = c, r, v, cfg.global_dim
        halvings = (r // cfg.vae_grid).bit_length() - 1
        if halvings < 1 or cfg.vae_grid << halvings != r:
            raise ValueError(f"plane_res {r} is not vae_grid {cfg.vae_grid} times a power of 2")
        self.hw = (cfg.vae_grid, 3 * cfg.vae_grid)
        flat = v * self.hw[0] * self.hw[1]

        def down(i: int, o: int) -> nn.Sequential:
            return nn.Sequential(
                nn.Conv2d(i, o, 4, stride=2, padding=1), nn.GroupNorm(8, o), nn.SiLU()
            )

        def up(i: int, o: int) -> nn.Sequential:
            return nn.Sequential(
                nn.ConvTranspose2d(i, o, 4, stride=2, padding=1), nn.GroupNorm(8, o), nn.SiLU()
            )

        self.enc = nn.Sequential(down(c, v), *(down(v, v) for _ in range(halvings - 1)))
        self.to_stats = nn.Linear(flat + cfg.global_dim, 2 * cfg.latent_dim)
        self.from_z = nn.Linear(cfg.latent_dim, flat + cfg.global_dim)
        ups = [
            m
            for _ in range(halvings)
            for m in (up(v, v), *(ResBlock2D(v) for _ in range(cfg.vae_blocks)))
        ]
        self.dec = nn.Sequential(*ups, nn.Conv2d(v, c, 3, padding=1))

    def encode(self, planes: torch.Tensor, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """-> (mu, logvar), each (B, latent_dim)."""
        x = torch.cat(list(planes.unbind(1)), -1)  # (B, C, R, 3R)
        h = self.enc(x).flatten(1)
        mu, logvar = self.to_stats(torch.cat([h, g], -1)).chunk(2, -1)
        return mu, logvar.clamp(-12, 6)

    def decode(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, latent_dim) -> (triplane (B, 3, C, R, R), global (B, G))."""
        h = self.from_z(z)
        img = self.dec(h[:, : -self.g].view(-1, self.v, *self.hw))  # (B, C, R, 3R)
        planes = torch.stack(img.split(self.r, -1), 1)
        return planes, h[:, -self.g :]


def kl_divergence(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """Mean over the batch of KL(N(mu, exp(logvar)) || N(0, I)), summed over dimensions."""
    return 0.5 * (mu.pow(2) + logvar.exp() - 1 - logvar).sum(-1).mean()


# --------------------------------------------------------------------------- stage 3


def farthest_point_indices(pts: torch.Tensor, k: int) -> torch.Tensor:
    """(B, N, 3) -> (B, k) indices of a farthest-point sample (deterministic, starts at 0)."""
    b, n, _ = pts.shape
    idx = torch.zeros(b, k, dtype=torch.long, device=pts.device)
    dist = torch.full((b, n), float("inf"), device=pts.device)
    cur = torch.zeros(b, dtype=torch.long, device=pts.device)
    ar = torch.arange(b, device=pts.device)
    for i in range(k):
        idx[:, i] = cur
        d = (pts - pts[ar, cur][:, None]).pow(2).sum(-1)
        dist = torch.minimum(dist, d)
        cur = dist.argmax(1)
    return idx


class PartialEncoder(nn.Module):
    """Partial cloud (B, N, 3) normalised -> condition tokens (B, cond_tokens + 1, cond_dim).

    Farthest-point centres, k nearest neighbours each, a shared MLP on (offset, point feature),
    max over the neighbourhood; plus one global token (max over all points).
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d = cfg.cond_dim
        self.k, self.m = cfg.cond_knn, cfg.cond_tokens
        self.point = nn.Sequential(nn.Linear(3 + 12, 64), nn.SiLU(), nn.Linear(64, 64))
        self.group = nn.Sequential(nn.Linear(64 + 3, d), nn.SiLU(), nn.Linear(d, d))
        self.pos = nn.Linear(3 + 12, d)
        self.glob = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))

    def forward(self, pts: torch.Tensor) -> torch.Tensor:
        b, n, _ = pts.shape
        m, k = min(self.m, n), min(self.k, n)
        ar = torch.arange(b, device=pts.device)[:, None]
        centres = pts[ar, farthest_point_indices(pts, m)]  # (B, m, 3)
        nn_idx = torch.cdist(centres, pts).topk(k, largest=False).indices  # (B, m, k)
        f = self.point(fourier(pts, 2))  # (B, N, 64)
        nb = ar[..., None]
        rel = (pts[nb, nn_idx] - centres[:, :, None]) * 8.0
        tok = self.group(torch.cat([f[nb, nn_idx], rel], -1)).max(2).values
        tok = tok + self.pos(fourier(centres, 2))
        return torch.cat([self.glob(tok.max(1).values)[:, None], tok], 1)


class DenoiserBlock(nn.Module):
    """Pre-norm transformer block: self-attention, cross-attention to the condition, MLP;
    the timestep enters as a FiLM (scale, shift) on each norm."""

    def __init__(self, width: int, heads: int, cond_dim: int):
        super().__init__()
        self.n1, self.n2, self.n3 = (
            nn.LayerNorm(width, elementwise_affine=False) for _ in range(3)
        )
        self.attn = nn.MultiheadAttention(width, heads, batch_first=True)
        self.cross = nn.MultiheadAttention(
            width, heads, kdim=cond_dim, vdim=cond_dim, batch_first=True
        )
        self.mlp = nn.Sequential(
            nn.Linear(width, 4 * width), nn.GELU(), nn.Linear(4 * width, width)
        )
        self.film = nn.Linear(width, 6 * width)
        nn.init.zeros_(self.film.weight)
        nn.init.zeros_(self.film.bias)

    def _cross_weights(self) -> list[tuple[torch.Tensor, torch.Tensor | None]]:
        """The cross-attention's (weight, bias) of its query, key and value projections."""
        a = self.cross
        ws = (
            a.in_proj_weight.chunk(3)
            if a._qkv_same_embed_dim
            else (a.q_proj_weight, a.k_proj_weight, a.v_proj_weight)
        )
        bs = a.in_proj_bias.chunk(3) if a.in_proj_bias is not None else (None,) * 3
        return list(zip(ws, bs, strict=True))

    def cross_kv(self, cond: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Keys and values (B, heads, T, width / heads) of the cross-attention for condition
        tokens (B, T, cond_dim). They are the same at every denoising step, so DDIM projects
        them once (``forward(..., kv=)``) instead of once per step and block."""
        (_, _), (wk, bk), (wv, bv) = self._cross_weights()
        b, t, _ = cond.shape
        heads = self.cross.num_heads
        k = F.linear(cond, wk, bk).view(b, t, heads, -1).transpose(1, 2)
        v = F.linear(cond, wv, bv).view(b, t, heads, -1).transpose(1, 2)
        return k, v

    def _cross_cached(self, h: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        """``self.cross(h, cond, cond)`` from keys and values of ``cross_kv(cond)`` (no dropout,
        no extra key / value biases in this block: the same result to float rounding)."""
        (wq, bq), _, _ = self._cross_weights()
        b, n, w = h.shape
        q = F.linear(h, wq, bq).view(b, n, self.cross.num_heads, -1).transpose(1, 2)
        o = F.scaled_dot_product_attention(q, *kv).transpose(1, 2).reshape(b, n, w)
        return self.cross.out_proj(o)

    def forward(
        self,
        x: torch.Tensor,
        temb: torch.Tensor,
        cond: torch.Tensor | None,
        kv: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """``kv``: ``cross_kv(cond)`` computed once (``cond`` is then not used)."""
        s1, b1, s2, b2, s3, b3 = self.film(temb)[:, None].chunk(6, -1)
        h = self.n1(x) * (1 + s1) + b1
        x = x + self.attn(h, h, h, need_weights=False)[0]
        h = self.n2(x) * (1 + s2) + b2
        if kv is None:
            x = x + self.cross(h, cond, cond, need_weights=False)[0]
        else:
            x = x + self._cross_cached(h, kv)
        h = self.n3(x) * (1 + s3) + b3
        return x + self.mlp(h)


def cosine_alpha_bar(timesteps: int, s: float = 0.008) -> torch.Tensor:
    """(T,) cumulative signal fraction alpha_bar_t of the cosine schedule (Nichol & Dhariwal)."""
    t = torch.arange(timesteps + 1, dtype=torch.float64) / timesteps
    f = torch.cos((t + s) / (1 + s) * math.pi / 2) ** 2
    ab = f / f[0]
    betas = (1 - ab[1:] / ab[:-1]).clamp(max=0.999)
    return torch.cumprod(1 - betas, 0).float()


class LatentDiffusion(nn.Module):
    """Denoiser over the (standardised) VAE latent, conditioned on a partial cloud; it predicts
    x0 or v (``cfg.diff_prediction``), ``predict_x0`` gives x0 either way.

    Buffers ``latent_mean`` (latent_dim,) and ``latent_std`` (a scalar in a (1,) tensor)
    standardise latents: x0 = (z - mean) / std (set at the start of stage 3).
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        w, nt = cfg.diff_width, cfg.latent_tokens
        assert cfg.latent_dim % nt == 0, "latent_dim must be a multiple of latent_tokens"
        if cfg.diff_prediction not in ("x0", "v"):
            raise ValueError(f"diff_prediction must be 'x0' or 'v', not {cfg.diff_prediction!r}")
        self.tok = cfg.latent_dim // nt
        self.cond = PartialEncoder(cfg)
        if cfg.cond_shadow > 0:
            self.shadow = PartialEncoder(cfg)
            self.shadow_type = nn.Parameter(torch.zeros(1, 1, cfg.cond_dim))
            self.shadow_null = nn.Parameter(torch.randn(1, 1, cfg.cond_dim) * 0.02)
        self.inp = nn.Linear(self.tok, w)
        self.pos = nn.Parameter(torch.randn(1, nt, w) * 0.02)
        self.temb = nn.Sequential(nn.Linear(w, w), nn.SiLU(), nn.Linear(w, w))
        self.blocks = nn.ModuleList(
            [DenoiserBlock(w, cfg.diff_heads, cfg.cond_dim) for _ in range(cfg.diff_depth)]
        )
        self.norm = nn.LayerNorm(w)
        self.out = nn.Linear(w, self.tok)
        self.register_buffer("alpha_bar", cosine_alpha_bar(cfg.timesteps))
        self.register_buffer("latent_mean", torch.zeros(cfg.latent_dim))
        self.register_buffer("latent_std", torch.ones(1))

    def time_embedding(self, t: torch.Tensor) -> torch.Tensor:
        """(B,) integer steps -> (B, width) sinusoidal features through an MLP."""
        half = self.cfg.diff_width // 2
        f = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device) / half)
        a = t.float()[:, None] * f
        return self.temb(torch.cat([torch.sin(a), torch.cos(a)], -1))

    def forward(
        self,
        x_t: torch.Tensor,
        t: torch.Tensor,
        cond: torch.Tensor | None,
        kv: list[tuple[torch.Tensor, torch.Tensor]] | None = None,
    ) -> torch.Tensor:
        """The network's output (B, latent_dim), x0 or v (standardised), from x_t (B,
        latent_dim), t (B,) and condition tokens (or ``kv``: ``cross_kv(cond)``)."""
        b = x_t.shape[0]
        h = self.inp(x_t.view(b, -1, self.tok)) + self.pos
        te = self.time_embedding(t)
        for i, blk in enumerate(self.blocks):
            h = blk(h, te, cond, kv[i] if kv is not None else None)
        return self.out(self.norm(h)).reshape(b, -1)

    def condition(self, partial: torch.Tensor, shadow: torch.Tensor | None = None) -> torch.Tensor:
        """Condition tokens (B, T, cond_dim) of normalised partial clouds (B, N, 3) and, for a
        ``cond_shadow`` model, normalised shadow points (B, S, 3): an item whose row holds a NaN,
        or every item when ``shadow`` is None, gets the "no shadow" token in their place."""
        tok = self.cond(partial)
        if self.cfg.cond_shadow <= 0:
            return tok
        b, n_tok = partial.shape[0], min(self.cfg.cond_tokens, self.cfg.cond_shadow) + 1
        null = self.shadow_null.expand(b, n_tok, -1)
        if shadow is None:
            return torch.cat([tok, null], 1)
        present = torch.isfinite(shadow).all(-1).all(-1)
        st = self.shadow(torch.where(present[:, None, None], shadow, 0.0)) + self.shadow_type
        return torch.cat([tok, torch.where(present[:, None, None], st, null)], 1)

    def cross_kv(self, cond: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Every block's cross-attention keys and values for condition tokens (B, T, D)."""
        return [blk.cross_kv(cond) for blk in self.blocks]

    def predict_x0(
        self,
        x_t: torch.Tensor,
        t: torch.Tensor,
        cond: torch.Tensor | None,
        kv: list[tuple[torch.Tensor, torch.Tensor]] | None = None,
    ) -> torch.Tensor:
        """Standardised x0 (B, latent_dim) from x_t, t (B,) and condition tokens (or ``kv``)."""
        out = self(x_t, t, cond, kv)
        if self.cfg.diff_prediction == "x0":
            return out
        ab = self.alpha_bar[t][:, None]
        return ab.sqrt() * x_t - (1 - ab).sqrt() * out

    def loss(
        self, z0: torch.Tensor, partial: torch.Tensor, shadow: torch.Tensor | None = None
    ) -> torch.Tensor:
        """MSE on the prediction target (x0 or v) for raw latents z0 (B, D), normalised
        partial clouds (B, N, 3) and shadow points (B, S, 3) (see ``condition``)."""
        x0 = (z0 - self.latent_mean) / self.latent_std
        t = torch.randint(0, self.cfg.timesteps, (x0.shape[0],), device=x0.device)
        ab = self.alpha_bar[t][:, None]
        eps = torch.randn_like(x0)
        x_t = ab.sqrt() * x0 + (1 - ab).sqrt() * eps
        target = x0 if self.cfg.diff_prediction == "x0" else ab.sqrt() * eps - (1 - ab).sqrt() * x0
        return F.mse_loss(self(x_t, t, self.condition(partial, shadow)), target)

    @torch.no_grad()
    def sample(
        self,
        partial: torch.Tensor,
        hypotheses: int,
        steps: int | None = None,
        generator: torch.Generator | None = None,
        shadow: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """DDIM (eta 0) samples: (B, N, 3) partial (and (B, S, 3) shadow points, see
        ``condition``) -> (B, hypotheses, latent_dim) raw latents."""
        b = partial.shape[0]
        cond = self.condition(partial, shadow).repeat_interleave(hypotheses, 0)
        x = torch.randn(
            b * hypotheses, self.cfg.latent_dim, generator=generator, device=partial.device
        )
        return self.ddim(cond, x, steps).view(b, hypotheses, -1)

    @torch.no_grad()
    def ddim(self, cond: torch.Tensor, x: torch.Tensor, steps: int | None = None) -> torch.Tensor:
        """DDIM (eta 0) from given start noise: condition tokens (M, T, cond_dim) (one row per
        sample, e.g. ``self.condition(partial)`` repeated per hypothesis) and noise x (M,
        latent_dim) -> (M, latent_dim) raw latents. ``sample`` is this with fresh noise."""
        steps = steps or self.cfg.ddim_steps
        ts = torch.linspace(self.cfg.timesteps - 1, 0, steps).round().long().tolist()
        kv = self.cross_kv(cond)  # the condition's keys and values, once for all steps
        for i, t in enumerate(ts):
            ab = self.alpha_bar[t]
            x0 = self.predict_x0(x, torch.full((x.shape[0],), t, dtype=torch.long), None, kv)
            if i + 1 == len(ts):
                x = x0
                break
            ab_prev = self.alpha_bar[ts[i + 1]]
            eps = (x - ab.sqrt() * x0) / (1 - ab).sqrt()
            x = ab_prev.sqrt() * x0 + (1 - ab_prev).sqrt() * eps
        return x * self.latent_std + self.latent_mean


# --------------------------------------------------------------------------- the whole model


class CompletionModel(nn.Module):
    """All three stages for one category. Inputs in metres (canonical frame)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = TriplaneEncoder(cfg)
        self.decoder = SDFDecoder(cfg)
        self.vae = TriplaneVAE(cfg)
        self.diffusion = LatentDiffusion(cfg)
        self.register_buffer("cube_center", torch.tensor(cfg.cube_center, dtype=torch.float32))

    def normalise(self, p: torch.Tensor) -> torch.Tensor:
        """Metres (canonical frame) -> cube coordinates in [-1, 1]."""
        return (p - self.cube_center) / self.cfg.cube_half

    def encode(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, N, 3) metres -> (triplane, global code)."""
        return self.encoder(self.normalise(points))

    def sdf(self, planes: torch.Tensor, g: torch.Tensor, query: torch.Tensor) -> torch.Tensor:
        """(B, M, 3) query metres -> (B, M) signed distance, metres."""
        return self.decoder(planes, g, self.normalise(query))

    @torch.no_grad()
    def complete(
        self,
        partial: torch.Tensor,
        hypotheses: int = 4,
        steps: int | None = None,
        generator: torch.Generator | None = None,
        shadow: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample completions of partial clouds and rank them.

        Args:
            partial: (B, N, 3) metres, canonical frame (use ``cond_points`` points).
            shadow: (B, S, 3) metres, canonical frame, ``data.shadow_points`` (a ``cond_shadow``
                model; a row with a NaN, or None: none).
        Returns:
            planes (B, H, 3, C, R, R), global codes (B, H, G) and the score (B, H): mean |SDF|
            at the observed points in metres (lower is better), hypotheses sorted best first.
        """
        b = partial.shape[0]
        sh = self.normalise(shadow) if shadow is not None else None
        z = self.diffusion.sample(self.normalise(partial), hypotheses, steps, generator, sh)
        planes, g = self.vae.decode(z.flatten(0, 1))
        rep = partial.repeat_interleave(hypotheses, 0)
        score = self.sdf(planes, g, rep).abs().mean(-1).view(b, hypotheses)
        order = score.argsort(1)
        planes = planes.view(b, hypotheses, *planes.shape[1:])
        g = g.view(b, hypotheses, -1)
        ar = torch.arange(b)[:, None]
        return planes[ar, order], g[ar, order], score[ar, order]


def parameter_counts(model: CompletionModel) -> dict[str, int]:
    """Trainable parameters per part and in total."""
    parts = {
        k: sum(p.numel() for p in getattr(model, k).parameters())
        for k in ("encoder", "decoder", "vae", "diffusion")
    }
    parts["total"] = sum(parts.values())
    return parts


# --------------------------------------------------------------------------- decoding a grid


@torch.no_grad()
def sdf_grid(
    model: CompletionModel,
    planes: torch.Tensor,
    g: torch.Tensor,
    resolution: int = 33,
    refine: int = 0,
    band: float = 1.5,
    chunk: int = 65536,
) -> tuple[np.ndarray, np.ndarray, float]:
    """SDF of one shape on a regular grid over the cube, optionally refined near the surface.

    Args:
        planes, g: one shape's triplane (1, 3, C, R, R) and code (1, G).
        resolution: coarse grid points per axis.
        refine: 0, or the factor (2) to subdivide cells within ``band`` coarse cells of the
            surface (the rest is trilinearly upsampled from the coarse grid).
    Returns:
        (grid (n, n, n) float32 SDF metres indexed [ix, iy, iz], origin (3,) metres of grid point
        [0, 0, 0] in the canonical frame, spacing metres).
    """
    c = model.cube_center.numpy()
    h = model.cfg.cube_half

    def run(pts: torch.Tensor) -> torch.Tensor:
        out = [model.sdf(planes, g, pts[None, i : i + chunk])[0] for i in range(0, len(pts), chunk)]
        return torch.cat(out) if out else pts.new_zeros(0)

    lin = torch.linspace(-h, h, resolution)
    grid_pts = torch.stack(torch.meshgrid(lin, lin, lin, indexing="ij"), -1) + model.cube_center
    coarse = run(grid_pts.reshape(-1, 3)).view(resolution, resolution, resolution)
    spacing = 2 * h / (resolution - 1)
    if not refine:
        return coarse.numpy(), c - h, spacing
    fine_n = (resolution - 1) * refine + 1
    fine = F.interpolate(
        coarse[None, None], size=(fine_n,) * 3, mode="trilinear", align_corners=True
    )[0, 0]
    near = fine.abs() < band * spacing
    lin_f = torch.linspace(-h, h, fine_n)
    idx = near.nonzero()
    pts = torch.stack([lin_f[idx[:, 0]], lin_f[idx[:, 1]], lin_f[idx[:, 2]]], -1)
    fine[near] = run(pts + model.cube_center)
    return fine.numpy(), c - h, spacing / refine


def extract_surface(
    grid: np.ndarray, origin: np.ndarray, spacing: float
) -> tuple[np.ndarray, np.ndarray]:
    """Marching cubes at level 0 -> (vertices (V, 3) metres canonical frame, faces (F, 3))."""
    from skimage.measure import marching_cubes

    if not (grid.min() < 0 < grid.max()):
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    # only the inside points' bounding box, one point wider, can hold a sign change: the same
    # surface from a smaller grid (a bowl fills a third of its cube's height: 129^3 -> ~1/6)
    inside = np.argwhere(grid < 0)
    lo = np.maximum(inside.min(0) - 1, 0)
    hi = np.minimum(inside.max(0) + 2, grid.shape)
    sub = grid[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
    v, f, _, _ = marching_cubes(sub, 0.0, spacing=(spacing,) * 3)
    return v + origin + spacing * lo, f


def chamfer_mm(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance in mm: 0.5 (mean NN distance a->b + b->a); inputs metres."""
    from scipy.spatial import cKDTree

    da = cKDTree(b).query(a)[0].mean()
    db = cKDTree(a).query(b)[0].mean()
    return float(500.0 * (da + db))


# --------------------------------------------------------------------------- checkpoints


def save_checkpoint(path: str | Path, model: CompletionModel, metadata: dict) -> int:
    """Write {"format", "state_dict", "config", "metadata"} atomically; returns the byte size."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(
        {
            "format": CHECKPOINT_FORMAT,
            "state_dict": model.state_dict(),
            "config": model.cfg.to_dict(),
            "metadata": metadata,
        },
        tmp,
    )
    tmp.replace(path)
    return path.stat().st_size


def load_checkpoint(path: str | Path) -> tuple[CompletionModel, dict]:
    """Read a checkpoint with ``weights_only=True`` -> (model in eval mode, metadata)."""
    ck = torch.load(path, map_location="cpu", weights_only=True)
    model = CompletionModel(ModelConfig.from_dict(ck["config"]))
    model.load_state_dict(ck["state_dict"])
    model.eval()
    return model, ck["metadata"]
