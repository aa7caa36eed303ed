"""Selects photo-like tuxpaint stamps of trackable things from /tmp/realsynth/stamp_stats.tsv.

Rule (documented in /work/data/real_objects/README.md):
  category: the stamp's folder is one of CATEGORIES (first matching prefix wins);
  not clip art by folder: no 'cartoon', 'toys' or 'symbols' path component;
  photo statistics: flat < 0.10 and noise >= 3 and top16 < 0.6 (see stamp_stats.py);
  size: longest side >= 96 px;
  not in EXCLUDE (looked at on the contact sheets: drawings or renders the statistics let through).
Prints "path<TAB>category<TAB>verdict" for every stamp in a category (verdict: keep or the failed test).
"""

import csv
import os
from pathlib import Path

SCRATCH = os.environ.get("REALSYNTH_TMP", "/tmp/realsynth")  # scratch tables between the steps

CATEGORIES = [
    ("vehicles/flight", "aircraft"),
    ("vehicles/ship", "boat"),
    ("vehicles/cycle", "bicycle"),
    ("vehicles", "vehicle"),
    ("military/vehicles", "vehicle"),
    ("military/paratrooper", "person"),
    ("military/fireman", "person"),
    ("people", "person"),
    ("animals/birds", "bird"),
    ("animals/mammals", "mammal"),
    ("animals/marsupials", "mammal"),
    ("animals/fish", "fish"),
    ("animals/insects", "insect"),
    ("animals", "animal"),
    ("town/roadsigns", "street_sign"),
    ("town", "street_object"),
    ("sports", "sports_object"),
]
EXCLUDE: set[str] = set()

rows = list(csv.DictReader(Path(f"{SCRATCH}/stamp_stats.tsv").read_text().splitlines(), delimiter="\t"))
for r in rows:
    p = r["path"]
    cat = next((c for prefix, c in CATEGORIES if p.startswith(prefix)), None)
    if cat is None:
        continue
    parts = p.split("/")
    if any(k in parts for k in ("cartoon", "toys", "symbols")):
        verdict = "folder"
    elif r["top16"] == "nan":
        verdict = "no_interior"
    elif max(int(r["w"]), int(r["h"])) < 96:
        verdict = "small"
    elif not (float(r["flat"]) < 0.10 and float(r["noise"]) >= 3 and float(r["top16"]) < 0.6):
        verdict = "stats"
    elif p in EXCLUDE:
        verdict = "looked"
    else:
        verdict = "keep"
    print(f"{p}\t{cat}\t{verdict}\tf{float(r['flat']):.2f} t{float(r['top16']):.2f} n{float(r['noise']):.0f}")
