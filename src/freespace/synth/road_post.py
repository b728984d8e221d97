"""The camera and the labels' last steps: hood, bloom, glare, rain, exposure, noise; object outlines as polygons.

Image steps work on linear RGB radiance (H, W, 3) float32 until :func:`develop` turns it into sRGB uint8.

Object outlines (:func:`mask_polygons`): each 8-connected component of an object's visible mask is traced
(Moore-neighbour tracing with Jacob's stopping rule) through the centres of its boundary pixels, and runs of
equal steps are merged into one edge. In BDD100K pixel coordinates (the top-left pixel's corner at (0, 0), so a
pixel (row r, column c) has its centre at (c + 0.5, r + 0.5)) the vertices are boundary-pixel centres. Filled
with its outline, as :func:`freespace.drive.labels.rasterize_obstacles` does, such a polygon covers exactly its
component, plus any holes inside it (a hole is not drawn as a separate polygon).
"""

from __future__ import annotations

import math

import numpy as np

from freespace.synth.road_scene import RoadScene

F32 = np.float32


# --- filters ---


def box_blur(img: np.ndarray, radius: int, axis: int) -> np.ndarray:
    """Mean over a window of 2 radius + 1 samples along ``axis`` (edges repeated); same shape, float32."""
    if radius <= 0:
        return img.astype(F32, copy=True)
    pad = [(0, 0)] * img.ndim
    pad[axis] = (radius + 1, radius)
    c = np.cumsum(np.pad(img.astype(F32), pad, mode="edge"), axis=axis, dtype=np.float64)
    n = img.shape[axis]
    hi = np.take(c, np.arange(2 * radius + 1, 2 * radius + 1 + n), axis=axis)
    lo = np.take(c, np.arange(0, n), axis=axis)
    return ((hi - lo) / (2 * radius + 1)).astype(F32)


def blur(img: np.ndarray, radius: float) -> np.ndarray:
    """About Gaussian blur of an (H, W[, C]) image: three box passes per axis, sigma ~ radius pixels."""
    r = max(round(radius * 0.58), 0)
    out = img.astype(F32)
    for _ in range(3):
        out = box_blur(box_blur(out, r, 0), r, 1)
    return out


def _downsample(img: np.ndarray, k: int) -> np.ndarray:
    h, w = img.shape[0] // k * k, img.shape[1] // k * k
    if h == 0 or w == 0:
        return img.astype(F32)
    v = img[:h, :w].reshape(h // k, k, w // k, k, -1).mean(axis=(1, 3))
    return v.astype(F32)


def _upsample(img: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Bilinear resize of (h, w, C) float32 to ``shape`` (H, W), per channel with Pillow."""
    from PIL import Image

    H, W = shape
    chans = [np.asarray(Image.fromarray(np.ascontiguousarray(img[..., c])).resize((W, H), Image.BILINEAR))
             for c in range(img.shape[2])]  # fmt: skip
    return np.stack(chans, axis=-1).astype(F32)


# --- hood ---


def hood_mask(scene: RoadScene) -> tuple[np.ndarray, np.ndarray]:
    """The car's hood: (H, W) bool mask of pixels whose centre is on it, and (H, W) float32 edge coverage 0..1."""
    cam = scene.camera
    H, W = cam.height, cam.width
    if scene.look.hood is None:
        return np.zeros((H, W), dtype=bool), np.zeros((H, W), dtype=F32)
    top, drop, asym, _ = scene.look.hood
    u = (np.arange(W, dtype=F32) - F32(W / 2.0 * (1.0 + 0.3 * asym))) / F32(W / 2.0)
    edge = F32(H * top) + F32(H * drop) * u * u  # (W,) rows of the hood's top edge
    v = np.arange(H, dtype=F32)[:, None]
    cover = np.clip(v - edge[None, :] + F32(0.5), 0.0, 1.0).astype(F32)
    return v > edge[None, :], cover


def draw_hood(scene: RoadScene, img: np.ndarray, cover: np.ndarray) -> np.ndarray:
    """Paint the hood over the linear image: dark paint lit by the sky plus a blurred mirror image of the scene."""
    look = scene.look
    if look.hood is None:
        return img
    H, W = img.shape[:2]
    top, drop, asym, shade = look.hood
    u = (np.arange(W, dtype=F32) - F32(W / 2.0 * (1.0 + 0.3 * asym))) / F32(W / 2.0)
    edge = F32(H * top) + F32(H * drop) * u * u  # (W,) rows of the hood's top edge
    h0 = max(int(np.floor(edge.min())), 0)  # rows h0.. hold the hood
    v = np.arange(h0, H, dtype=F32)[:, None]
    below = np.maximum(v - edge[None, :], 0.0)
    squash = F32(2.2)  # the curved hood shrinks its mirror image
    src = np.clip(np.rint(edge[None, :] - F32(1.0) - below * squash), 0, H - 1).astype(int)
    r0 = int(src.min())
    r1 = min(int(np.ceil(edge.max())) + 1, H)
    soft = np.zeros_like(img[: max(r1, 1)])
    # Only the rows the hood mirrors, blurred at half resolution (the mirror image is soft anyway).
    band = img[r0:r1]
    if band.shape[0] >= 4 and W >= 4:
        half = _downsample(band, 2)
        soft[r0:r1] = _upsample(blur(half, max(W / 320.0, 1.0)), band.shape[:2])
    else:
        soft[r0:r1] = blur(band, max(W / 160.0, 1.0))
    mirror = soft[np.minimum(src, r1 - 1), np.arange(W)[None, :]]
    depth = np.clip(below / F32(max(H * (1.0 - top), 1.0)), 0.0, 1.0)
    fres = (F32(0.55) * np.exp(-depth * F32(5.0)) + F32(0.06))[..., None] * F32(shade)
    light = np.asarray(look.ambient, dtype=F32) * F32(0.8) + F32(0.05) * np.asarray(look.sun_color, dtype=F32)
    paint = np.asarray(look.hood_color, dtype=F32) * light
    hood = paint[None, None, :] * (F32(1.0) - F32(0.5) * depth)[..., None] + fres * mirror
    # A thin bright rim where the hood's edge catches the sky.
    rim = np.exp(-below / F32(max(H / 300.0, 0.6)))[..., None] * F32(0.25)
    hood = hood + rim * soft[np.clip(np.rint(edge).astype(int) - 2, r0, r1 - 1), np.arange(W)][None, :, :]
    out = img.copy()
    c = cover[h0:, :, None]
    out[h0:] = img[h0:] * (1 - c) + hood * c
    return out


# --- camera response ---


def _sun_pixel(scene: RoadScene) -> tuple[float, float] | None:
    cam = scene.camera
    d = np.asarray(scene.look.sun_dir) @ cam.world_rotation  # camera frame
    if d[2] <= 0.05:
        return None
    return cam.fx * d[0] / d[2] + cam.cx, cam.fy * d[1] / d[2] + cam.cy


def glare(scene: RoadScene, img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A low sun ahead: veiling glare around it, lens flare ghosts, washed-out contrast (linear image)."""
    g = scene.look.glare
    sp = _sun_pixel(scene)
    if g <= 0 or sp is None:
        return img
    H, W = img.shape[:2]
    su, sv = sp
    sun_col = np.asarray(scene.look.sun_color, dtype=F32)
    uu = (np.arange(W, dtype=F32)[None, :] - F32(su)) / F32(W)
    vv = (np.arange(H, dtype=F32)[:, None] - F32(sv)) / F32(W)
    r2 = uu * uu + vv * vv
    veil = F32(g) * (F32(0.6) / (F32(1.0) + r2 / F32(0.002)) + F32(0.12) / (F32(1.0) + r2 / F32(0.03)))
    out = img + veil[..., None] * sun_col * F32(0.4)
    # Ghosts on the line from the sun through the image centre.
    cx, cy = (W - 1) / 2.0, (H - 1) / 2.0
    for k in rng.uniform(0.3, 1.8, int(rng.integers(2, 5))):
        gu, gv = cx + (cx - su) * k, cy + (cy - sv) * k
        rad = W * float(rng.uniform(0.015, 0.06))
        dist = np.sqrt((np.arange(W)[None, :] - gu) ** 2 + (np.arange(H)[:, None] - gv) ** 2)
        disc = np.clip((rad - dist) / 2.0, 0.0, 1.0).astype(F32)
        tint = np.asarray(rng.uniform(0.3, 1.0, 3), dtype=F32)
        out = out + disc[..., None] * tint * sun_col * F32(0.025 * g)
    mean = out.reshape(-1, 3).mean(axis=0)
    return (out * F32(1.0 - 0.12 * g) + mean * F32(0.12 * g)).astype(F32)


def bloom(img: np.ndarray, exposure: float, strength: float = 1.0) -> np.ndarray:
    """Light scattered around bright sources (lamps, head lights, the sun): blurred excess over white, added."""
    H, W = img.shape[:2]
    k = 4 if min(H, W) >= 64 else 1
    small = np.maximum(_downsample(img, k) * F32(exposure) - F32(0.9), 0.0)  # the excess of 4x4 block means
    if not small.any():
        return img
    scale = max(W / k / 160.0, 0.25)
    glow = (
        F32(0.5) * blur(small, 1.5 * scale) + F32(0.3) * blur(small, 5.0 * scale) + F32(0.2) * blur(small, 15.0 * scale)
    )
    return (img + F32(0.12 * strength / exposure) * _upsample(glow, (H, W))).astype(F32)


def wet_reflections(emissive: np.ndarray, wet: np.ndarray, strength: float) -> np.ndarray:
    """Streaks of light under lamps and car lights on a wet road: the emission smeared downwards (H, W, 3)."""
    if strength <= 0 or not emissive.any():
        return np.zeros_like(emissive)
    H = emissive.shape[0]
    src = blur(np.minimum(emissive, F32(50.0)), 1.5)
    acc = np.zeros_like(src)
    run = np.zeros(src.shape[1:], dtype=F32)
    decay = F32(math.exp(-1.0 / max(H / 12.0, 1.0)))
    for r in range(H):
        run = run * decay + src[r]
        acc[r] = run
    acc = box_blur(acc, max(int(H / 200), 1), 1)
    return (acc * F32(0.04 * strength) * wet[..., None]).astype(F32)


def auto_exposure(img: np.ndarray, night: bool, bias: float) -> float:
    """A scale that puts the image's log-average luminance at a key value, with the gain a dashcam can reach.

    By day the key is a mid grey; at night the gain is capped, so dark scenes stay dark, as dashcams show them.
    """
    lum = img[::2, ::2, 0] * F32(0.2126) + img[::2, ::2, 1] * F32(0.7152) + img[::2, ::2, 2] * F32(0.0722)
    key = float(np.exp(np.mean(np.log(np.clip(lum, 1e-5, 50.0)))))
    exposure = (0.024 if night else 0.095) / max(key, 1e-5)
    return min(exposure, 4.0) * 2.0**bias


def _aces_srgb(x: np.ndarray) -> np.ndarray:
    y = np.clip((x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0)
    return np.where(y <= 0.0031308, 12.92 * y, 1.055 * np.power(y, 1 / 2.4) - 0.055)


_LUT_N = 1 << 16
_LUT_MAX = 8.0  # sqrt of the largest exposed value tabulated (64; the curve is flat, 1.0, long before)
_TONE_LUT = _aces_srgb((np.arange(_LUT_N + 1, dtype=np.float64) * (_LUT_MAX / _LUT_N)) ** 2).astype(F32)


def tone_map(x: np.ndarray) -> np.ndarray:
    """ACES filmic curve (Narkowicz's fit) then the sRGB transfer function, 0..1.

    A 65537-entry table over sqrt(x): steps of 1.2e-4 in sqrt(x), fine near black where the eye is.
    """
    q = np.sqrt(np.maximum(x, F32(0.0))) * F32(_LUT_N / _LUT_MAX)
    return _TONE_LUT[np.minimum(q, F32(_LUT_N)).astype(np.int32)]


def rain_layer(scene: RoadScene, img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Rain on a display-referred image (0..1): falling streaks and drops on the windscreen."""
    from PIL import Image, ImageDraw

    amount = scene.look.rain
    if amount <= 0:
        return img
    H, W = img.shape[:2]
    layer = Image.new("L", (W, H), 0)
    draw = ImageDraw.Draw(layer)
    angle = float(rng.uniform(-0.25, 0.25))
    n = int(amount * W * H / 900)
    xs = rng.uniform(0, W, n)
    ys = rng.uniform(0, H, n)
    lengths = rng.uniform(0.02, 0.07, n) * H
    vals = rng.integers(40, 110, n)
    for x, y, ln, val in zip(xs, ys, lengths, vals, strict=True):
        draw.line([(x, y), (x + math.sin(angle) * ln, y + math.cos(angle) * ln)], fill=int(val), width=1)
    streak = blur(np.asarray(layer, dtype=F32) / F32(255.0), 0.7)
    out = img + streak[..., None] * F32(0.35) * (F32(1.0) - img)
    # Drops: discs through which the scene is seen blurred, with a darker rim.
    drops = Image.new("L", (W, H), 0)
    dd = ImageDraw.Draw(drops)
    for _ in range(int(rng.integers(5, 25) * amount)):
        x, y = rng.uniform(0, W), rng.uniform(0, H)
        r = float(rng.uniform(0.006, 0.025) * W)
        dd.ellipse([x - r, y - r * 0.9, x + r, y + r * 0.9], fill=255)
    mask = blur(np.asarray(drops, dtype=F32) / F32(255.0), 1.0)[..., None]
    soft = blur(out, max(W / 90.0, 1.0))
    out = out * (1 - mask) + (soft * F32(1.08) + F32(0.02)) * mask
    return np.clip(out, 0.0, 1.0).astype(F32)


def develop(scene: RoadScene, img: np.ndarray, emissive: np.ndarray, wet: np.ndarray) -> np.ndarray:
    """Linear radiance (H, W, 3) -> the camera's sRGB uint8 image (H, W, 3).

    Steps: wet-road light streaks, glare, vignetting, auto exposure with bloom, filmic tone curve, white
    balance and saturation, rain, a slight lens blur, signal-dependent sensor noise. Deterministic in the
    scene's seed.
    """
    look = scene.look
    rng = np.random.default_rng(np.random.SeedSequence(look.seed, spawn_key=(77,)))
    night = look.timeofday == "night"
    H, W = img.shape[:2]
    out = img + wet_reflections(emissive, wet, look.wet)
    out = glare(scene, out, rng)
    uu = (np.arange(W, dtype=F32)[None, :] - F32((W - 1) / 2)) / F32(W / 2)
    vv = (np.arange(H, dtype=F32)[:, None] - F32((H - 1) / 2)) / F32(W / 2)
    strength = float(rng.uniform(0.2, 0.4))
    out = out * (F32(1.0) - F32(strength) * (uu * uu + vv * vv) / F32(1.3))[..., None]
    exposure = auto_exposure(out, night, look.exposure_bias)
    out = bloom(out, exposure, 1.6 if night else 1.0)
    disp = tone_map(out * F32(exposure))
    wb = np.asarray(look.white_balance, dtype=F32)
    lum = (disp @ np.array([0.2126, 0.7152, 0.0722], dtype=F32))[..., None]
    sat = look.saturation * (0.6 if night else 1.0)  # night frames are nearly grey but for the lights
    disp = np.clip((lum + (disp - lum) * F32(sat)) * wb, 0.0, 1.0)
    disp = rain_layer(scene, disp, rng)
    sigma = F32(look.noise / 255.0)
    if sigma > 0:
        z = rng.standard_normal((H, W, 3), dtype=F32)
        noise = z * F32(0.45) + z.sum(axis=2, keepdims=True) * F32(0.46)  # mostly luminance, some chroma
        disp = disp + noise * sigma * (F32(1.0) + F32(2.5) * np.sqrt(disp))
    lens = float(rng.uniform(0.35, 0.7))
    disp = blur_small(disp, lens)
    return np.clip(np.rint(disp * F32(255.0)), 0, 255).astype(np.uint8)


def blur_small(img: np.ndarray, amount: float) -> np.ndarray:
    """Mix of the image and its [1, 2, 1] / 4 binomial blur (both axes): lens softness, 0..1."""
    p = np.pad(img, ((1, 1), (1, 1), (0, 0)), mode="edge")
    b = (p[:-2] + 2 * p[1:-1] + p[2:]) / 4
    b = (b[:, :-2] + 2 * b[:, 1:-1] + b[:, 2:]) / 4
    return (img * F32(1 - amount) + b * F32(amount)).astype(F32)


# --- polygons ---

_MOORE = ((0, -1), (-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1))  # clockwise from west


def _trace(mask: np.ndarray) -> list[tuple[int, int]]:
    """Boundary pixels (row, col) of the component of ``mask``'s first pixel in raster order, clockwise."""
    h, w = mask.shape
    pad = np.zeros((h + 2, w + 2), dtype=bool)
    pad[1:-1, 1:-1] = mask
    first = int(np.flatnonzero(pad)[0])
    start = divmod(first, w + 2)
    pts = [start]
    cur = start
    d = 0  # the west neighbour is background: the first pixel in raster order has none to its left
    second = None
    for _ in range(4 * pad.size):
        for j in range(8):
            k = (d + j) % 8
            nr, nc = cur[0] + _MOORE[k][0], cur[1] + _MOORE[k][1]
            if pad[nr, nc]:
                break
        else:
            break  # a single pixel
        nxt = (nr, nc)
        if second is None:
            second = nxt
        elif cur == start and nxt == second:
            break  # Jacob's criterion: back at the start, leaving it the same way
        pts.append(nxt)
        cur = nxt
        d = (k + 6) % 8 if k % 2 == 0 else (k + 5) % 8  # the background pixel checked just before, seen from nxt
    if len(pts) > 1 and pts[-1] == start:
        pts.pop()
    return [(r - 1, c - 1) for r, c in pts]


def _merge_runs(pts: list[tuple[int, int]]) -> list[tuple[int, int]]:
    n = len(pts)
    if n < 3:
        return pts
    out = []
    for i in range(n):
        a, b, c = pts[i - 1], pts[i], pts[(i + 1) % n]
        if (b[0] - a[0], b[1] - a[1]) != (c[0] - b[0], c[1] - b[1]):
            out.append(b)
    return out or pts[:1]


def _fill(shape: tuple[int, int], vertices: list[tuple[float, float]]) -> np.ndarray:
    """Rasterise a polygon given in pixel-centre coordinates (x = col, y = row) with Pillow, outline included."""
    from PIL import Image, ImageDraw

    canvas = Image.new("L", (shape[1], shape[0]), 0)
    ImageDraw.Draw(canvas).polygon(vertices, fill=1, outline=1)
    return np.asarray(canvas, dtype=np.uint8) > 0


def mask_polygons(mask: np.ndarray) -> list[list[list[float]]]:
    """Outline polygons of a mask, in BDD100K pixel coordinates (module notes), one per 8-connected component.

    Args:
        mask: (H, W) bool.

    Returns:
        A list of polygons, each a list of at least 3 ``[x, y]`` vertices (a one- or two-pixel component repeats
        its vertices).
    """
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return []
    cols = np.flatnonzero(mask.any(axis=0))
    r0, c0 = int(rows[0]), int(cols[0])
    crop = mask[r0 : int(rows[-1]) + 1, c0 : int(cols[-1]) + 1].copy()
    polys = []
    while crop.any():
        pts = _merge_runs(_trace(crop))
        verts = [(float(c), float(r)) for r, c in pts]
        while len(verts) < 3:
            verts.append(verts[-1])
        crop &= ~_fill(crop.shape, verts)
        polys.append([[x + c0 + 0.5, y + r0 + 0.5] for x, y in verts])
    return polys
