"""A small bank of procedural image textures (wood-like, marble-like), generated with numpy.

MuJoCo's builtin textures give gradient, checker, flat and noise; grain and veins need an image.
:func:`texture_path` returns the absolute path of bank image ``(family, variant)`` and writes it
first when it is missing: the images are a pure function of their key (their own seeded stream),
so a recorded model XML that names them compiles on any machine once the bank is regenerated
(:func:`localize`). Images are grey (luminance only, 0.55-1); the material ``rgba`` tints them.
"""
from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

import numpy as np

IMAGE_FAMILIES = ("wood", "marble")
VARIANTS = 4            # images per family
SIZE = 256              # pixels per side; every image tiles seamlessly
BANK_VERSION = 1        # part of every file name: bump when the generators change


def cache_dir() -> Path:
    """``$CLO_CACHE_DIR/textures`` or ``~/.cache/clo/textures``."""
    root = os.environ.get("CLO_CACHE_DIR")
    return (Path(root) if root else Path.home() / ".cache" / "clo") / "textures"


def _periodic_noise(rng: np.random.Generator, cells: tuple[int, int]) -> np.ndarray:
    """Value noise on a (cy, cx) lattice, bilinearly upsampled to SIZE x SIZE, wrapping at the edges."""
    cy, cx = cells
    grid = rng.random((cy, cx))
    ty, tx = np.arange(SIZE) * cy / SIZE, np.arange(SIZE) * cx / SIZE
    y0, x0 = ty.astype(int), tx.astype(int)
    fy, fx = (ty - y0)[:, None], (tx - x0)[None, :]
    fy, fx = fy * fy * (3 - 2 * fy), fx * fx * (3 - 2 * fx)   # smoothstep between lattice points
    y1, x1 = (y0 + 1) % cy, (x0 + 1) % cx
    top = grid[y0][:, x0] * (1 - fx) + grid[y0][:, x1] * fx
    bottom = grid[y1][:, x0] * (1 - fx) + grid[y1][:, x1] * fx
    return top * (1 - fy) + bottom * fy


def fbm(rng: np.random.Generator, cells: tuple[int, int], octaves: int = 4) -> np.ndarray:
    """Fractal sum of periodic value noise, scaled to [0, 1]."""
    total = np.zeros((SIZE, SIZE))
    for o in range(octaves):
        total += 0.5 ** o * _periodic_noise(rng, (cells[0] * 2 ** o, cells[1] * 2 ** o))
    return (total - total.min()) / max(np.ptp(total), 1e-9)


def wood_image(rng: np.random.Generator) -> np.ndarray:
    """Growth rings across the image (rows) distorted by noise, with fine streaks along the grain."""
    v = np.arange(SIZE)[:, None] / SIZE
    u = np.arange(SIZE)[None, :] / SIZE
    rings = int(rng.integers(5, 11))
    warp = fbm(rng, (2, 1), 3) * rng.uniform(1.0, 2.5) + 0.25 * np.sin(2 * np.pi * u * int(rng.integers(1, 3)))
    phase = (rings * v + warp) % 1.0
    ring = np.abs(2 * phase - 1) ** rng.uniform(2.0, 4.0)   # sharp dark late-wood lines
    streaks = fbm(rng, (64, 2), 3)
    return 1.0 - 0.28 * ring - 0.14 * streaks


def marble_image(rng: np.random.Generator) -> np.ndarray:
    """Thin dark veins along a turbulent diagonal, on a faintly clouded light ground."""
    v = np.arange(SIZE)[:, None] / SIZE
    u = np.arange(SIZE)[None, :] / SIZE
    k, m = int(rng.integers(1, 4)), int(rng.integers(1, 3))
    turbulence = fbm(rng, (4, 4), 5) * rng.uniform(3.0, 6.0)
    vein = np.abs(np.sin(np.pi * (k * u + m * v) + turbulence)) ** rng.uniform(0.15, 0.35)
    clouds = fbm(rng, (3, 3), 4)
    return 0.62 + 0.30 * vein + 0.08 * clouds


_GENERATORS = {"wood": wood_image, "marble": marble_image}


def bank_image(family: str, variant: int) -> np.ndarray:
    """The grey image (SIZE x SIZE, float in [0.55, 1]) of bank entry ``(family, variant)``."""
    rng = np.random.default_rng(np.random.SeedSequence([BANK_VERSION, IMAGE_FAMILIES.index(family), variant]))
    return np.clip(_GENERATORS[family](rng), 0.55, 1.0)


def file_name(family: str, variant: int) -> str:
    return f"clo_{family}{variant}_v{BANK_VERSION}.png"


def _write_png(path: Path, image: np.ndarray) -> None:
    """Write atomically: a temporary file in the same folder, then rename over the target."""
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    grey = (np.clip(image, 0.0, 1.0) * 255).round().astype(np.uint8)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".png.tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            Image.fromarray(np.stack([grey] * 3, axis=-1)).save(f, format="PNG")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def texture_path(family: str, variant: int) -> Path:
    """Absolute path of bank image ``(family, variant)``, written first if it is missing."""
    if family not in IMAGE_FAMILIES or not 0 <= variant < VARIANTS:
        raise ValueError(f"no bank texture {family}{variant}")
    path = cache_dir() / file_name(family, variant)
    if not path.is_file():
        _write_png(path, bank_image(family, variant))
    return path.resolve()


def localize(model_xml: str) -> str:
    """Point every bank texture named in ``model_xml`` at this machine's bank (regenerated if missing).

    A model XML recorded elsewhere (another cache directory) then compiles here.
    """
    def local(match: re.Match) -> str:
        family, variant, version = match.group(2), int(match.group(3)), int(match.group(4))
        if version != BANK_VERSION:
            raise ValueError(f"model XML names bank version {version}; this clo generates {BANK_VERSION}")
        return f'file="{texture_path(family, variant)}"'

    return re.sub(r'file="([^"]*?clo_(wood|marble)(\d+)_v(\d+)\.png)"', local, model_xml)
