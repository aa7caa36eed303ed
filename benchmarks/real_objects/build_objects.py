"""Builds /work/data/real_objects/ from the stamps select_stamps.py keeps (tuxpaint-stamps-default).

Per stamp: crop to the alpha > 0 box plus a 2 px margin; turn a quarter (clockwise) when taller than wide
(bdtrack's generator sizes a whole-image BGRA target by its width, scene.py: sprite (sprite_long,
sprite_long / aspect), so a tall stamp would come out up to 1/aspect times too long; its heading is uniform,
so the turn changes no orientation statistics); fill the colour of fully transparent pixels with the nearest
visible colour (the generator interpolates straight, not premultiplied, colour, so black or white under
alpha 0 would fringe the edge); shrink so the longest side is at most 400 px (the generator's sprites are at
most 220 px long). Duplicates (the same picture in two folders, *_mirror variants) keep one copy.
Also writes manifest.tsv with the split bdtrack will give each file (sources.user_sources: the quarter of
file names with the smallest SHA-1 is test).
"""

import csv
import hashlib
import os
import re
import subprocess
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

SCRATCH = os.environ.get("REALSYNTH_TMP", "/tmp/realsynth")  # scratch tables between the steps

ROOT = Path("/usr/share/tuxpaint/stamps")
OUT = Path(os.environ.get("REAL_OBJECTS", "real_objects"))
MAX_SIDE = 400
EXCLUDE = {
    "vehicles/ship/chineseJunk.png": "a drawing, not a photo",
    "vehicles/ship/walnutBoat.png": "a toy (walnut-shell boat)",
}
LICENCE = (
    "GPL-2 per /usr/share/doc/tuxpaint-stamps-default/copyright (Files: *, (c) 2002-2022 Bill Kendrick; "
    "upstream CHANGES says 'various contributors; see CONTRIBUTORS.txt', not shipped)"
)
CREDIT_WORDS = re.compile(
    r"licen[cs]e:|creative commons|public domain|gfdl|cc-by|photographed by|photo by|^\s*(from|source:) http", re.I
)

changes = subprocess.run(
    ["zcat", "/usr/share/doc/tuxpaint-stamps-default/changelog.gz"], capture_output=True, text=True, check=True
).stdout.splitlines()


def credit_for(stem: str) -> str:
    """Heuristic pointer into CHANGES (changelog.gz): a line naming the stamp followed within 4 lines by a
    licence or photo-credit line (not a sound credit). Empty when none is found."""
    words = re.escape(stem).replace(r"_", r"[ _\-]").replace(r"\-", r"[ _\-]")
    pat = re.compile(rf"(^|[^a-z]){words}([^a-z]|$)", re.I)
    for i, line in enumerate(changes):
        if pat.search(line):
            for j in range(i, min(len(changes), i + 5)):
                if CREDIT_WORDS.search(changes[j]) and "sound" not in changes[j].lower():
                    return f"changelog.gz line {j + 1}: {changes[j].strip()[:120]}"
    return ""


def prepare(path: Path) -> tuple[np.ndarray, bool]:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    a = img[..., 3]
    ys, xs = np.nonzero(a > 0)
    y0, y1 = max(0, ys.min() - 2), min(img.shape[0], ys.max() + 3)
    x0, x1 = max(0, xs.min() - 2), min(img.shape[1], xs.max() + 3)
    img = np.ascontiguousarray(img[y0:y1, x0:x1])
    turned = img.shape[0] > img.shape[1]
    if turned:
        img = np.ascontiguousarray(np.rot90(img, k=-1))
    hidden = img[..., 3] == 0
    if hidden.any() and (~hidden).any():
        _, (iy, ix) = ndimage.distance_transform_edt(hidden, return_indices=True)
        img[..., :3] = img[iy, ix, :3]
    scale = MAX_SIDE / max(img.shape[:2])
    if scale < 1:
        size = (max(1, round(img.shape[1] * scale)), max(1, round(img.shape[0] * scale)))
        img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    return img, turned


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for old in OUT.glob("*.png"):
        old.unlink()
    sel = [line.split("\t") for line in Path(f"{SCRATCH}/sel.tsv").read_text().splitlines()]
    table = Path(f"{SCRATCH}/stamp_stats.tsv").read_text().splitlines()
    stats = {r["path"]: r for r in csv.DictReader(table, delimiter="\t")}
    rows, seen, skipped = [], {}, []
    for rel, cat, verdict, _ in sel:
        if verdict != "keep":
            continue
        if rel in EXCLUDE:
            skipped.append((rel, EXCLUDE[rel]))
            continue
        if "_mirror" in Path(rel).stem:
            skipped.append((rel, "mirrored copy of another stamp"))
            continue
        digest = hashlib.sha1((ROOT / rel).read_bytes()).hexdigest()
        if digest in seen:
            skipped.append((rel, f"same file as {seen[digest]}"))
            continue
        seen[digest] = rel
        img, turned = prepare(ROOT / rel)
        name = f"{cat}__{rel[:-4].replace('/', '-')}.png"
        cv2.imwrite(str(OUT / name), img)
        s = stats[rel]
        rows.append(
            {
                "file": name,
                "source": f"tuxpaint-stamps-default:/usr/share/tuxpaint/stamps/{rel}",
                "category": cat,
                "w": img.shape[1],
                "h": img.shape[0],
                "turned": int(turned),
                "flat": s["flat"],
                "top16": s["top16"],
                "noise": s["noise"],
                "licence": LICENCE,
                "credit_hint": credit_for(Path(rel).stem),
            }
        )
    ranked = sorted(rows, key=lambda r: hashlib.sha1(r["file"].encode()).hexdigest())
    n_test = max(1, len(ranked) // 4)
    for k, r in enumerate(ranked):
        r["bdtrack_split"] = "test" if k < n_test else "train"
    fields = [
        "file",
        "category",
        "bdtrack_split",
        "w",
        "h",
        "turned",
        "flat",
        "top16",
        "noise",
        "source",
        "licence",
        "credit_hint",
    ]
    with open(OUT / "manifest.tsv", "w", newline="") as f:
        w = csv.DictWriter(f, fields, delimiter="\t", lineterminator="\n")
        w.writeheader()
        for r in sorted(rows, key=lambda r: r["file"]):
            w.writerow(r)
    with open(f"{SCRATCH}/objects_skipped.tsv", "w") as f:
        for rel, why in skipped:
            f.write(f"{rel}\t{why}\n")
    print(
        len(rows),
        "objects;",
        len(skipped),
        "skipped;",
        sum(r["turned"] for r in rows),
        "turned;",
        sum(bool(r["credit_hint"]) for r in rows),
        "with a credit hint",
    )


if __name__ == "__main__":
    main()
