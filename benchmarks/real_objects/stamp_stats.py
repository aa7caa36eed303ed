"""Per-stamp statistics that separate photographs from flat clip art (tuxpaint-stamps-default PNGs).

Writes /tmp/realsynth/stamp_stats.tsv: one row per PNG with
  w, h, has_alpha, opaque (share of pixels with alpha >= 128),
  top16   share of interior pixels covered by the 16 most common exact RGB colours (clip art: high),
  flat    share of interior pixels whose 3x3 neighbourhood is exactly one colour (clip art: high),
  uniq    distinct exact RGB colours per 1000 interior pixels (photos: high),
  noise   median |Laplacian| over interior pixels (photos: > 0 from sensor noise and texture).
"Interior" = alpha >= 240 after a 2 px erosion, so anti-aliased edges do not count.
"""

import os
import sys
from pathlib import Path

import cv2
import numpy as np

SCRATCH = os.environ.get("REALSYNTH_TMP", "/tmp/realsynth")  # scratch tables between the steps

ROOT = Path("/usr/share/tuxpaint/stamps")
rows = []
for path in sorted(ROOT.rglob("*.png")):
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        print("cannot read", path, file=sys.stderr)
        continue
    if img.dtype != np.uint8:
        img = (img / 257).astype(np.uint8)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGRA)
    has_alpha = img.shape[2] == 4
    if not has_alpha:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2BGRA)
    h, w = img.shape[:2]
    a = img[..., 3]
    interior = cv2.erode((a >= 240).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    n = int(interior.sum())
    bgr = img[..., :3]
    if n < 100:
        rows.append((path, w, h, has_alpha, float((a >= 128).mean()), np.nan, np.nan, np.nan, np.nan))
        continue
    codes = (bgr[..., 0].astype(np.int64) << 16) | (bgr[..., 1].astype(np.int64) << 8) | bgr[..., 2]
    vals, counts = np.unique(codes[interior], return_counts=True)
    top16 = np.sort(counts)[::-1][:16].sum() / n
    uniq = 1000.0 * len(vals) / n
    mx = cv2.dilate(bgr, np.ones((3, 3), np.uint8))
    mn = cv2.erode(bgr, np.ones((3, 3), np.uint8))
    flat = ((mx.astype(int) - mn).max(axis=2) == 0)[interior].mean()
    gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.float32)
    noise = float(np.median(np.abs(cv2.Laplacian(gray, cv2.CV_32F))[interior]))
    rows.append((path, w, h, has_alpha, float((a >= 128).mean()), top16, flat, uniq, noise))

out = Path(f"{SCRATCH}/stamp_stats.tsv")
with out.open("w") as f:
    f.write("path\tw\th\thas_alpha\topaque\ttop16\tflat\tuniq\tnoise\n")
    for p, *v in rows:
        f.write(
            str(p.relative_to(ROOT))
            + "\t"
            + "\t".join(f"{x:.4f}" if isinstance(x, float) else str(x) for x in v)
            + "\n"
        )
print(len(rows), "rows ->", out)
