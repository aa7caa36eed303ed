"""Builds /work/data/real_backgrounds/ from photo wallpapers (plasma-workspace-wallpapers, mate-backgrounds)
and two scikit-image ground textures.

bdtrack tiles a --backgrounds image from its top-left square only (ground.py texture_layer:
image[:side, :side], side = min(h, w)), untinted. So each wallpaper is cut here to one square of its
ground-like part (no sky, no horizon), chosen by eye on a gridded contact sheet, then written as JPEG
(quality 92) at most 1920 px a side. The first file in name order is also the road surface of every
road (ground.py: asphalt_src = textures[0] when no skimage:gravel), so scikit-image's gravel is named
00_ to sort first.
"""

import json
import os
from pathlib import Path

import cv2

OUT = Path(os.environ.get("REAL_BACKGROUNDS", "real_backgrounds"))
SK = Path(__import__("skimage").__file__).parent / "data"
PW = "/usr/share/wallpapers/{}/contents/images/2560x1600.jpg"
MB = "/usr/share/backgrounds/mate/nature/{}.jpg"
MATE_LIC = "GPL-2+ (/usr/share/doc/mate-backgrounds/copyright, Files: nature/{f}: {who})"
PLASMA_LIC = "GPL-2+ (/usr/share/doc/plasma-workspace-wallpapers/copyright); metadata.json: {lic}, {who}"

# name: (source path, (x, y, side) of the square in source pixels, what it shows, package)
CHOICES = {
    "00_skimage_gravel": (str(SK / "gravel.png"), None, "gravel (grey): also the road surface", "scikit-image"),
    "skimage_brick": (str(SK / "brick.png"), None, "brick wall (grey), as paving", "scikit-image"),
    "plasma_BytheWater": (PW.format("BytheWater"), (800, 720, 880), "wooden boardwalk planks", "plasma"),
    "plasma_ColdRipple": (PW.format("ColdRipple"), (920, 880, 720), "grey pier planks", "plasma"),
    "plasma_EveningGlow": (PW.format("EveningGlow"), (400, 720, 880), "rowing boats on a gravel shore", "plasma"),
    "plasma_FallenLeaf": (PW.format("FallenLeaf"), (1300, 700, 900), "leaf litter (shallow focus)", "plasma"),
    "plasma_OneStandsOut": (PW.format("OneStandsOut"), (480, 0, 1600), "moss seen from above", "plasma"),
    "plasma_Path": (PW.format("Path"), (300, 880, 720), "forest floor with a path", "plasma"),
    "mate_Dune": (MB.format("Dune"), (600, 600, 450), "dry dune grass", "mate"),
    "mate_GreenMeadow": (MB.format("GreenMeadow"), (128, 0, 1024), "grass close-up (a field)", "mate"),
    "mate_Wood": (MB.format("Wood"), (320, 0, 1920), "pale weathered wood (pavement-like)", "mate"),
    "mate_Blinds": (MB.format("Blinds"), (360, 0, 1200), "leaf veins (crop-row-like stripes)", "mate"),
}
MATE_WHO = {
    "Dune": "2007 Marco Cogoni, 2008 Hylke Bons",
    "GreenMeadow": "2005 Timothy Schellhase, 2008 Lapo Calamandrei",
    "Wood": "2008 Jean-Francois Fortin Tam",
    "Blinds": "2008 Lennart Poettering, Andrea Cimitan",
}
SK_LIC = "CC0 (scikit-image docstring; CC0Textures); a bdtrack package texture of both splits"


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for old in OUT.glob("*.jpg"):
        old.unlink()
    rows = []
    for name, (src, box, what, pkg) in CHOICES.items():
        img = cv2.imread(src, cv2.IMREAD_COLOR)
        if box is not None:
            x, y, s = box
            assert y + s <= img.shape[0] and x + s <= img.shape[1], (name, img.shape, box)
            img = img[y : y + s, x : x + s]
        if max(img.shape[:2]) > 1920:
            f = 1920 / max(img.shape[:2])
            img = cv2.resize(img, (round(img.shape[1] * f), round(img.shape[0] * f)), interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(OUT / f"{name}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 92])
        if pkg == "plasma":
            wall = Path(src).parents[2].name
            k = json.loads((Path(src).parents[2] / "metadata.json").read_text())["KPlugin"]
            lic = PLASMA_LIC.format(lic=k.get("License", "?"), who=k["Authors"][0]["Name"])
            source = f"plasma-workspace-wallpapers:{src}"
        elif pkg == "mate":
            wall = Path(src).stem
            lic = MATE_LIC.format(f=Path(src).name, who=MATE_WHO[wall])
            source = f"mate-backgrounds:{src}"
        else:
            lic, source = SK_LIC, f"scikit-image wheel:{src}"
        crop = "whole" if box is None else f"x={box[0]} y={box[1]} side={box[2]}"
        rows.append((f"{name}.jpg", source, crop, f"{img.shape[1]}x{img.shape[0]}", what, lic))
    with open(OUT / "manifest.tsv", "w") as f:
        f.write("file\tsource\tcrop_in_source\tsize\tshows\tlicence\n")
        for r in rows:
            f.write("\t".join(r) + "\n")
    print(len(rows), "backgrounds ->", OUT)


if __name__ == "__main__":
    main()
