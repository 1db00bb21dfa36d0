"""Draws the shipped poster images (our own work, free to use: CC0).

Run with the venv's Python (Pillow): `.venv/bin/python scenes/assets/make_posters.py`. The
PNGs are committed; this records how they were made. Deterministic: fixed seeds, Pillow's
bundled font.
"""

import os
import random

from PIL import Image, ImageDraw, ImageFont

HERE = os.path.dirname(os.path.abspath(__file__))


def font(size):
    try:
        return ImageFont.load_default(size)
    except TypeError:  # Pillow without FreeType: the fixed bitmap font
        return ImageFont.load_default()


def floor_plan():
    """A building's evacuation plan: rooms, corridors, arrows, a legend and a title."""
    rnd = random.Random(7)
    w, h = 768, 512
    im = Image.new("RGB", (w, h), (246, 244, 236))
    d = ImageDraw.Draw(im)
    d.rectangle([0, 0, w - 1, 60], fill=(28, 120, 64))
    d.text((24, 12), "FLOOR 2  EVACUATION PLAN", fill=(255, 255, 255), font=font(30))
    # Rooms on a grid with a corridor through the middle.
    x0, y0, x1, y1 = 24, 84, 560, 488
    d.rectangle([x0, y0, x1, y1], outline=(40, 40, 40), width=5)
    cy = (y0 + y1) // 2
    d.rectangle([x0, cy - 22, x1, cy + 22], fill=(255, 236, 160))
    xs = [x0]
    while xs[-1] < x1 - 60:
        xs.append(min(x1, xs[-1] + rnd.randint(70, 140)))
    xs[-1] = x1
    for a, b in zip(xs, xs[1:]):
        for top, bot in [(y0, cy - 22), (cy + 22, y1)]:
            d.rectangle([a, top, b, bot], outline=(40, 40, 40), width=3)
            door = rnd.randint(a + 12, max(a + 13, b - 30))
            edge = bot if top == y0 else top
            d.line([door, edge, door + 18, edge], fill=(246, 244, 236), width=5)
            tint = tuple(rnd.randint(185, 235) for _ in range(3))
            d.rectangle([a + 6, top + 6, b - 6, top + 26], fill=tint)
            d.text((a + 10, top + 8), f"{rnd.randint(201, 248)}", fill=(30, 30, 30), font=font(16))
    # Escape route: arrows along the corridor to the exits.
    for x in range(x0 + 40, x1 - 30, 64):
        d.polygon([(x, cy - 8), (x + 26, cy - 8), (x + 26, cy - 16), (x + 42, cy),
                   (x + 26, cy + 16), (x + 26, cy + 8), (x, cy + 8)], fill=(28, 140, 70))
    d.rectangle([x1 - 8, cy - 30, x1 + 8, cy + 30], fill=(28, 140, 70))
    d.ellipse([300, cy - 70, 330, cy - 40], fill=(220, 40, 40))
    d.text((340, cy - 66), "YOU ARE HERE", fill=(200, 30, 30), font=font(18))
    # Legend.
    lx = 590
    d.text((lx, 92), "LEGEND", fill=(30, 30, 30), font=font(24))
    items = [((28, 140, 70), "escape route"), ((220, 40, 40), "you are here"),
             ((255, 236, 160), "corridor"), ((200, 60, 30), "extinguisher"),
             ((40, 90, 200), "first aid"), ((90, 90, 90), "stairs")]
    for k, (c, label) in enumerate(items):
        y = 136 + 50 * k
        d.rectangle([lx, y, lx + 30, y + 30], fill=c, outline=(30, 30, 30), width=2)
        d.text((lx + 40, y + 5), label, fill=(30, 30, 30), font=font(17))
    d.rectangle([lx, 446, w - 24, 488], outline=(30, 30, 30), width=2)
    d.text((lx + 8, 456), "in case of fire: 112", fill=(30, 30, 30), font=font(17))
    im.save(os.path.join(HERE, "poster_floor_plan.png"), optimize=True)


def bar_chart():
    """A quarterly-results chart: title, axes, grid, bars, labels and a pie."""
    rnd = random.Random(11)
    w, h = 512, 768
    im = Image.new("RGB", (w, h), (252, 252, 250))
    d = ImageDraw.Draw(im)
    d.text((32, 24), "Q3 RESULTS", fill=(20, 40, 90), font=font(44))
    d.text((32, 82), "units shipped per week, by site", fill=(80, 80, 80), font=font(20))
    ox, oy, top, right = 72, 470, 140, 480
    for k in range(6):
        y = oy - k * (oy - top) // 5
        d.line([ox, y, right, y], fill=(210, 210, 210), width=1)
        d.text((24, y - 9), f"{k * 20}", fill=(60, 60, 60), font=font(16))
    d.line([ox, top, ox, oy], fill=(30, 30, 30), width=3)
    d.line([ox, oy, right, oy], fill=(30, 30, 30), width=3)
    colors = [(214, 80, 40), (40, 110, 190), (60, 160, 90), (230, 170, 30)]
    n = 12
    bw = (right - ox - 16) // n
    for i in range(n):
        v = rnd.uniform(0.15, 0.95)
        x = ox + 10 + i * bw
        d.rectangle([x, oy - int(v * (oy - top)), x + bw - 8, oy - 2], fill=colors[i % 4])
        d.text((x + 2, oy + 8), f"W{i + 1}", fill=(60, 60, 60), font=font(14))
    # A pie of the four sites with a legend.
    cx, cy, r = 150, 620, 92
    start = 0.0
    shares = [rnd.uniform(1, 3) for _ in colors]
    for c, s in zip(colors, shares):
        ext = 360.0 * s / sum(shares)
        d.pieslice([cx - r, cy - r, cx + r, cy + r], start, start + ext, fill=c, outline=(255, 255, 255), width=3)
        start += ext
    for k, (c, name) in enumerate(zip(colors, ["Leeds", "Porto", "Graz", "Lyon"])):
        y = 548 + 38 * k
        d.rectangle([290, y, 314, y + 24], fill=c)
        d.text((324, y + 2), name, fill=(30, 30, 30), font=font(20))
    d.rectangle([0, h - 28, w - 1, h - 1], fill=(20, 40, 90))
    im.save(os.path.join(HERE, "poster_bar_chart.png"), optimize=True)


if __name__ == "__main__":
    floor_plan()
    bar_chart()
