"""Session 35's last probe: the bench's normal scenes of a category completed from the observed
points as taken ("none"), with the mask's rim filled from the nearest depth within 2 px
("nearest2", ``scgrasp.geometry.fill_mask_depth``), and with a plane fitted to the inverse depths
of the 7 x 7 pixels around the nearest pixel, used only within 5 mm of the nearest depth, within
4 px ("plane_guard5mm"). Output: ``../fill_variants.txt``.

    PYTHONPATH=. python benchmarks/results/hammer_s35/scripts/fill_variants_probe.py box 10
"""

import sys

import numpy as np
from scipy import ndimage

from scgrasp.geometry import fill_mask_depth

sys.path.insert(0, "benchmarks/results/hammer_s35/scripts")
from fill_ab import compare


def plane_fill(depth, mask, max_px, window=7, guard=None):
    out = depth.copy()
    valid = np.isfinite(depth) & (depth > 0)
    have = mask & valid
    dist, (iy, ix) = ndimage.distance_transform_edt(~have, return_indices=True)
    hy, hx = np.nonzero(mask & ~valid & (dist <= max_px))
    ny, nx = iy[hy, hx], ix[hy, hx]
    z = depth[ny, nx].astype(np.float64)
    d = np.where(have, depth, 1.0).astype(np.float64)
    w = np.where(have, 1.0 / d, 0.0)
    h = have.astype(np.float64)
    off = np.arange(window, dtype=np.float64) - window // 2
    k = np.ones((window, window))
    ku = np.broadcast_to(off, k.shape)
    kv = np.broadcast_to(off[:, None], k.shape)

    def at(x, kk):
        return ndimage.correlate(x, kk, mode="constant")[ny, nx]

    n = at(h, k)
    su, sv = at(h, ku), at(h, kv)
    suu, svv, suv = at(h, ku * ku), at(h, kv * kv), at(h, ku * kv)
    sw, suw, svw = at(w, k), at(w, ku), at(w, kv)
    with np.errstate(all="ignore"):
        mu, mv, mw = su / n, sv / n, sw / n
        cuu, cvv, cuv = suu / n - mu * mu, svv / n - mv * mv, suv / n - mu * mv
        cuw, cvw = suw / n - mu * mw, svw / n - mv * mw
        det = cuu * cvv - cuv * cuv
        b = (cuw * cvv - cvw * cuv) / det
        c = (cvw * cuu - cuw * cuv) / det
        wh = mw + b * (hx - nx - mu) + c * (hy - ny - mv)
        zp = 1.0 / wh
        ok = (n >= 6) & (det > 0.25) & (wh > 0)
        if guard is not None:
            ok &= np.abs(zp - z) <= guard
        z = np.where(ok, zp, z)
    out[hy, hx] = z
    return out


def main() -> None:
    fills = {
        "none": None,
        "nearest2": lambda d, m: fill_mask_depth(d, m, 2),
        "plane_guard5mm": lambda d, m: plane_fill(d, m, 4, guard=0.005),
    }
    compare(sys.argv[1], int(sys.argv[2]), fills)


if __name__ == "__main__":
    main()
