"""Image-space additions to rendered frames: fire-coloured distractors, foreground occluders, degradations.

The renderer draws terrain, forest, sky, fire and smoke, and nothing else that is orange, red or grey
and billowing: a detector trained on it alone would learn "orange anywhere = fire". The distractors
here are the classic false positives of real wildfire cameras (red roofs, autumn crowns, sun glare, a
sunset sky, red vehicles or clothing, low cloud), drawn on fire-free and burning views alike so that
their presence says nothing about the label. Occluders (branches in front of the lens) and
degradations (blur, noise, exposure, haze, compression) stand in for what a real gimbal camera adds.

Every function takes a BGR uint8 frame and a numpy Generator and returns a new frame; ``protect`` is
the fire's box in pixels (x0, y0, x1, y1) or None, an area the distractors and occluders must leave
mostly visible so that a positive label stays true.
"""

from __future__ import annotations

import cv2
import numpy as np

Box = tuple[int, int, int, int]


def _overlap(a: Box, b: Box) -> float:
    """Share of box b covered by box a."""
    w = max(0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0, min(a[3], b[3]) - max(a[1], b[1]))
    area = max(1, (b[2] - b[0]) * (b[3] - b[1]))
    return w * h / area


def _place(rng, w: int, h: int, bw: int, bh: int, protect: Box | None, y_lo: float = 0.0,
           tries: int = 12) -> tuple[int, int] | None:
    """A top-left corner for a bw x bh patch that covers at most a third of ``protect``."""
    for _ in range(tries):
        x = int(rng.integers(-bw // 3, max(1, w - bw + bw // 3)))
        y = int(rng.integers(int(y_lo * h), max(int(y_lo * h) + 1, h - bh // 2)))
        if protect is None or _overlap((x, y, x + bw, y + bh), protect) < 0.34:
            return x, y
    return None


def _patch(img, rng, protect, w_share, h_share, y_lo):
    """A copy of ``img`` and a free spot (x, y, bw, bh) for a patch of the given size shares, or None."""
    h, w = img.shape[:2]
    bw = max(2, int(rng.uniform(*w_share) * w))
    bh = max(2, int(rng.uniform(*h_share) * h))
    at = _place(rng, w, h, bw, bh, protect, y_lo=y_lo)
    return None if at is None else (img.copy(), at[0], at[1], bw, bh)


def _blend(img: np.ndarray, layer: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    a = alpha[..., None].astype(np.float32)
    return (img.astype(np.float32) * (1 - a) + layer.astype(np.float32) * a).clip(0, 255).astype(np.uint8)


def red_roof(img, rng, protect=None):
    """A building with a red-orange tiled roof, seen from above or obliquely, on the ground part."""
    p = _patch(img, rng, protect, (0.05, 0.18), (0.05, 0.16), 0.35)
    if p is None:
        return img
    out, x, y, bw, bh = p
    roof = tuple(int(v) for v in (rng.uniform(10, 60), rng.uniform(30, 90), rng.uniform(150, 230)))
    pts = np.array([[x, y + bh], [x + bw // 6, y], [x + bw - bw // 6, y], [x + bw, y + bh]], np.int32)
    cv2.fillPoly(out, [pts], roof, cv2.LINE_AA)
    cv2.line(out, (x + bw // 6, y), (x + bw - bw // 6, y), tuple(int(0.6 * c) for c in roof), 1, cv2.LINE_AA)
    wall = tuple(int(v) for v in rng.uniform(150, 230, 3))
    cv2.rectangle(out, (x + bw // 10, y + bh), (x + bw - bw // 10, y + bh + bh // 2), wall, -1)
    return out


def autumn_crowns(img, rng, protect=None):
    """A clump of orange, red and yellow tree crowns: the colour of flames without their glow or smoke."""
    p = _patch(img, rng, protect, (0.08, 0.3), (0.08, 0.25), 0.25)
    if p is None:
        return img
    out, x, y, bw, bh = p
    for _ in range(int(rng.integers(3, 12))):
        cx, cy = x + int(rng.uniform(0, bw)), y + int(rng.uniform(0, bh))
        r = max(1, int(rng.uniform(0.1, 0.3) * min(bw, bh)))
        # Lit foliage, not a light source: darker and less yellow than the emissive flames.
        colour = tuple(int(v) for v in (rng.uniform(0, 45), rng.uniform(50, 150), rng.uniform(130, 225)))
        cv2.circle(out, (cx, cy), r, colour, -1, cv2.LINE_AA)
        cv2.circle(out, (cx - r // 3, cy - r // 3), max(1, r // 2),
                   tuple(min(255, int(c * 1.15)) for c in colour), -1, cv2.LINE_AA)
    return out


def sun_glare(img, rng, protect=None):
    """A low sun or its reflection: a bright white-yellow disc with an orange halo and a flare streak."""
    h, w = img.shape[:2]
    cx, cy = rng.uniform(0, w), rng.uniform(-0.1 * h, 0.55 * h)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    d = np.hypot(xx - cx, yy - cy) / max(w, h)
    radius = rng.uniform(0.05, 0.25)
    alpha = np.exp(-(d / radius) ** 2) * rng.uniform(0.6, 1.0)
    layer = np.empty_like(img)
    layer[:] = (rng.uniform(120, 210), rng.uniform(200, 245), 255)
    out = _blend(img, layer, alpha)
    if rng.random() < 0.5:
        streak = np.exp(-((yy - cy) / (0.01 * h + 1)) ** 2) * np.exp(-np.abs(xx - cx) / (0.4 * w)) * 0.5
        out = _blend(out, layer, streak)
    return out


def sunset_sky(img, rng, protect=None):
    """An orange-pink tint over the upper part of the frame, fading downwards."""
    h, w = img.shape[:2]
    depth = rng.uniform(0.3, 0.8)
    alpha = np.clip(1.0 - np.linspace(0, 1, h) / depth, 0, 1)[:, None] * np.ones((1, w)) * rng.uniform(0.3, 0.65)
    layer = np.empty_like(img)
    layer[:] = (rng.uniform(40, 120), rng.uniform(90, 160), rng.uniform(210, 255))
    return _blend(img, layer, alpha.astype(np.float32))


def red_vehicle(img, rng, protect=None):
    """A small saturated red or orange object: a vehicle, a tent, a hiker's jacket."""
    p = _patch(img, rng, protect, (0.015, 0.06), (0.015, 0.05), 0.4)
    if p is None:
        return img
    out, x, y, bw, bh = p
    colour = tuple(int(v) for v in (rng.uniform(0, 40), rng.uniform(0, 140), rng.uniform(180, 255)))
    cv2.rectangle(out, (x, y), (x + bw, y + bh), colour, -1)
    return out


def low_cloud(img, rng, protect=None):
    """Soft white-grey cloud or fog banks: what smoke is most often mistaken for."""
    h, w = img.shape[:2]
    alpha = np.zeros((h, w), np.float32)
    for _ in range(int(rng.integers(1, 5))):
        cx, cy = rng.uniform(0, w), rng.uniform(0, 0.6 * h)
        ax, ay = rng.uniform(0.08, 0.35) * w, rng.uniform(0.04, 0.15) * h
        cv2.ellipse(alpha, (int(cx), int(cy)), (int(ax), int(ay)), 0, 0, 360, float(rng.uniform(0.3, 0.8)), -1)
    k = int(max(3, 0.06 * w)) | 1
    alpha = cv2.GaussianBlur(alpha, (k, k), 0)
    layer = np.empty_like(img)
    layer[:] = rng.uniform(170, 240)
    return _blend(img, layer, alpha)


DISTRACTORS = (red_roof, autumn_crowns, sun_glare, sunset_sky, red_vehicle, low_cloud)


def distract(img, rng, protect=None, max_count: int = 3):
    for i in rng.choice(len(DISTRACTORS), size=int(rng.integers(1, max_count + 1)), replace=True):
        img = DISTRACTORS[i](img, rng, protect)
    return img


def branches(img, rng, protect=None):
    """Out-of-focus twigs and leaves in front of the lens, dark and blurred, entering from an edge."""
    h, w = img.shape[:2]
    layer = np.zeros((h, w), np.float32)
    for _ in range(int(rng.integers(1, 4))):
        side = rng.integers(4)
        start = [(rng.uniform(0, w), 0), (rng.uniform(0, w), h), (0, rng.uniform(0, h)), (w, rng.uniform(0, h))][side]
        angle = rng.uniform(0, 2 * np.pi)
        length = rng.uniform(0.2, 0.6) * w
        end = (start[0] + length * np.cos(angle), start[1] + length * np.sin(angle))
        cv2.line(layer, (int(start[0]), int(start[1])), (int(end[0]), int(end[1])), 1.0,
                 max(1, int(rng.uniform(0.01, 0.04) * w)), cv2.LINE_AA)
        for _ in range(int(rng.integers(2, 8))):
            f = rng.random()
            p = (int(start[0] + f * (end[0] - start[0])), int(start[1] + f * (end[1] - start[1])))
            cv2.ellipse(layer, p, (int(rng.uniform(0.02, 0.06) * w), int(rng.uniform(0.01, 0.03) * w)),
                        float(rng.uniform(0, 180)), 0, 360, 1.0, -1, cv2.LINE_AA)
    if protect is not None:
        x0, y0, x1, y1 = protect
        covered = layer[max(0, y0):max(0, y1), max(0, x0):max(0, x1)]
        if covered.size and covered.mean() > 0.34:
            return img
    k = int(max(3, 0.03 * w)) | 1
    layer = cv2.GaussianBlur(layer, (k, k), 0)
    colour = np.empty_like(img)
    colour[:] = (rng.uniform(10, 40), rng.uniform(25, 60), rng.uniform(20, 50))
    return _blend(img, colour, layer * rng.uniform(0.8, 1.0))


def degrade(img, rng):
    """A random mix of what a small gimbal camera adds: blur, noise, exposure, haze, colour cast,
    vignetting, down-sampling and heavy JPEG."""
    out = img.astype(np.float32)
    h, w = img.shape[:2]
    if rng.random() < 0.3:  # exposure and gamma
        out = 255.0 * (out / 255.0) ** rng.uniform(0.6, 1.6) * rng.uniform(0.6, 1.3)
    if rng.random() < 0.3:  # haze: blend towards a bright blue-grey, stronger far up the frame
        haze = np.array([rng.uniform(180, 230), rng.uniform(175, 215), rng.uniform(160, 200)], np.float32)
        a = rng.uniform(0.1, 0.5) * np.linspace(1.0, 0.4, h)[:, None, None]
        out = out * (1 - a) + haze * a
    if rng.random() < 0.25:  # colour cast (white balance)
        out = out * rng.uniform(0.85, 1.15, 3).astype(np.float32)
    if rng.random() < 0.15:  # washed-out colour; never fully grey, where flames would be a label no one could see
        grey = out.mean(axis=2, keepdims=True)
        s = rng.uniform(0.35, 0.8)
        out = grey + s * (out - grey)
    if rng.random() < 0.2:  # vignetting
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        r = np.hypot((xx - w / 2) / (w / 2), (yy - h / 2) / (h / 2))
        out = out * (1 - rng.uniform(0.1, 0.4) * np.clip(r - 0.5, 0, None))[..., None]
    out = out.clip(0, 255).astype(np.uint8)
    if rng.random() < 0.25:  # defocus
        k = int(rng.choice([3, 5]))
        out = cv2.GaussianBlur(out, (k, k), 0)
    elif rng.random() < 0.2:  # motion blur from gimbal jitter or yaw during exposure
        k = int(rng.integers(3, 8))
        kernel = np.zeros((k, k), np.float32)
        kernel[k // 2] = 1.0 / k
        rot = cv2.getRotationMatrix2D((k / 2 - 0.5, k / 2 - 0.5), float(rng.uniform(0, 180)), 1.0)
        kernel = cv2.warpAffine(kernel, rot, (k, k))
        out = cv2.filter2D(out, -1, kernel / max(kernel.sum(), 1e-6))
    if rng.random() < 0.25:  # sensor noise
        out = (out.astype(np.float32) + rng.normal(0, rng.uniform(3, 14), out.shape)).clip(0, 255).astype(np.uint8)
    if rng.random() < 0.15:  # a lower-resolution sensor or digital zoom
        f = rng.uniform(0.4, 0.8)
        small = cv2.resize(out, (max(8, int(w * f)), max(8, int(h * f))), interpolation=cv2.INTER_AREA)
        out = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    if rng.random() < 0.3:  # heavy compression, as on a congested video link
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(20, 70))])
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return out
