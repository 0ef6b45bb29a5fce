"""Save a labelled grid of texture-bank textures as one PNG, to eyeball the randomization.

    python examples/texture_bank.py --count 36 --out /tmp/texture_bank.png
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from PIL import Image, ImageDraw

from lamp_envs.randomization import TextureBank


def texture_grid(bank: TextureBank, count: int, columns: int = 6, pad: int = 4) -> Image.Image:
    """The first `count` textures of `bank` tiled row by row, each labelled with index and kind."""
    count = min(count, len(bank))
    rows = math.ceil(count / columns)
    cell = bank.size + pad
    grid = Image.new("RGB", (columns * cell + pad, rows * cell + pad), "white")
    draw = ImageDraw.Draw(grid)
    for i in range(count):
        x, y = pad + (i % columns) * cell, pad + (i // columns) * cell
        grid.paste(Image.fromarray(np.asarray(bank.image(i))), (x, y))
        label = f"{i} {bank.kind(i)}"
        draw.rectangle((x, y, x + 6 * len(label) + 3, y + 11), fill="black")
        draw.text((x + 2, y), label, fill="white")
    return grid


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=36)
    parser.add_argument("--columns", type=int, default=6)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--image-dir", default=None, help="optional folder of extra textures")
    parser.add_argument("--out", default="texture_bank.png")
    args = parser.parse_args()
    bank = TextureBank(max(args.count, 1), args.image_dir, args.size, args.seed)
    texture_grid(bank, args.count, args.columns).save(args.out)
    print(f"saved {min(args.count, len(bank))} of {len(bank)} textures to {args.out}")


if __name__ == "__main__":
    main()
